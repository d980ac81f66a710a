"""Every learning scheme on small machines with a known optimum, context keying where pooling
misleads, the scheme specs, and same seed -> same numbers.

The statistical checks use fixed seeds and margins that a broken update fails: each scheme is also
run with its update mutated (successes read as failures), and that run must fail the same check.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

from im_drake import ExperimentSettings, Schedule, run_experiment
from im_drake.compare import CompareSettings, compare
from im_drake.design import conditional_reliabilities, optimal_design
from im_drake.learner import Learner
from im_drake.machine import load_machine, parse_machine
from im_drake.schemes import (
    KLUCB,
    SCHEMES,
    ChangeDetectionThompson,
    DiscountedKLUCB,
    DiscountedThompson,
    Fu,
    Observation,
    Pursuit,
    Scheme,
    Thompson,
    kl_upper,
    parse_scheme,
)

TOY = (Path(__file__).parent / "data" / "toy-context.toml").read_text()

# One event, three algorithms of equal cost: the optimum is A (R = 0.9).
BANDIT = """
[machine]
name = "bandit"
rho = 0.5
[events.e.algorithms.A]
cost = 0.1
reliability = [0.9]
[events.e.algorithms.B]
cost = 0.1
reliability = [0.6]
[events.e.algorithms.C]
cost = 0.1
reliability = [0.3]
[grammar]
start = "S"
productions = [ { lhs = "S", rhs = ["e"], p = 1.0 } ]
"""

# Two tasks through the hierarchy: S -> x T | y T, T -> e; the optimum is y with e(A).
HIERARCHY = """
[machine]
name = "two-tasks"
rho = 1.0
[events.x.algorithms.X]
cost = 0.0
reliability = [0.7]
[events.y.algorithms.Y]
cost = 0.1
reliability = [1.0]
[events.e.algorithms.A]
cost = 0.0
reliability = [0.9]
[events.e.algorithms.B]
cost = 0.0
reliability = [0.5]
[grammar]
start = "S"
productions = [
  { lhs = "S", rhs = ["x", "T"], p = 0.5 },
  { lhs = "S", rhs = ["y", "T"], p = 0.5 },
  { lhs = "T", rhs = ["e"], p = 1.0 },
]
"""

ALL = (
    "fu",
    "pursuit",
    "thompson",
    "klucb",
    "discounted-thompson",
    "discounted-klucb",
    "cd-thompson",
)


def inverted(cls: type[Scheme]) -> type[Scheme]:
    """The scheme with its update mutated: every success is observed as a failure and back."""

    @dataclass
    class Mutated(cls):  # type: ignore[valid-type, misc]
        name: ClassVar[str] = cls.name + "-mutated"

        def observe(self, seen: Observation) -> None:
            super().observe(replace(seen, success=1.0 - seen.success))

    return Mutated


def fraction_at_optimum(machine_text: str, scheme: Scheme, runs: int, iterations: int) -> float:
    """Fraction of runs whose recommended design is the optimum after ``iterations``."""
    machine = parse_machine(machine_text)
    learner = Learner(machine, runs, scheme=scheme)
    h = learner.hierarchy
    truth = h.truth(conditional_reliabilities(machine, 0))
    rng = np.random.default_rng(1)
    environment = np.random.default_rng(2)
    for _ in range(iterations):
        learner.step_table(0, truth, rng, environment.random((h.length, runs)))
    j_star = optimal_design(machine, 0).objective
    _, j = h.true_cost(truth, *learner.recommended(0))
    return float(np.mean(j <= j_star + 1e-9))


@pytest.mark.parametrize("name", ALL)
def test_each_scheme_finds_the_best_arm_and_a_mutated_update_does_not(name: str) -> None:
    scheme = parse_scheme(name)
    assert fraction_at_optimum(BANDIT, scheme, runs=100, iterations=150) >= 0.8
    mutated = inverted(type(scheme))()
    assert fraction_at_optimum(BANDIT, mutated, runs=100, iterations=150) <= 0.3


@pytest.mark.parametrize("name", ALL)
def test_each_scheme_finds_the_optimal_task_through_the_hierarchy(name: str) -> None:
    # y e(A): J = 1 - 0.9 + 0.1 = 0.2; x e(A): 1 - 0.63 = 0.37.
    assert fraction_at_optimum(HIERARCHY, parse_scheme(name), runs=100, iterations=300) >= 0.85


def test_context_keying_finds_the_optimum_where_pooling_misleads() -> None:
    machine = parse_machine(TOY)
    assert optimal_design(machine, 0).label == "a g(G1)"
    settings = CompareSettings(
        schemes=("thompson@context", "thompson@event"), runs=200, iterations=300, seed=3
    )
    result = compare(machine, settings)
    keyed, pooled = (c.within[-1].mean() for c in result.curves)
    assert keyed >= 0.85
    assert pooled <= 0.3


def test_fu_keeps_the_papers_gain_and_pursuit_its_constant_gain() -> None:
    updates = np.array([0.0, 1.0, 8.0])
    assert Fu().step(updates) == pytest.approx([1 / 2, 1 / 3, 1 / 10])
    assert Pursuit(gain=0.2).step(updates) == pytest.approx([0.2, 0.2, 0.2])


def test_fu_in_the_general_learner_matches_the_compiled_hlsa_in_distribution() -> None:
    """The paper's Fu scheme in both engines, on Table 1 (different random streams): the mean
    final probability and estimated J of every alternative agree within 4 standard errors."""
    machine = load_machine()
    settings = ExperimentSettings(runs=400, iterations=200, forgetting=0.95, seed=5)
    paper = run_experiment(machine, settings)
    general = run_experiment(machine, ExperimentSettings(**{**settings.__dict__, "scheme": "fu"}))
    assert settings.uses_paper_engine(machine)
    machine_with_prior_engine = ExperimentSettings(
        runs=400, iterations=200, forgetting=0.95, seed=5, scheme="pursuit:gain=1.0"
    )
    assert not machine_with_prior_engine.uses_paper_engine(machine)
    learner = Learner(machine, 400, scheme=Fu(), forgetting=0.95)
    h = learner.hierarchy
    truth = h.truth(conditional_reliabilities(machine, 0))
    rng, environment = np.random.default_rng(11), np.random.default_rng(12)
    for _ in range(200):
        learner.step_table(0, truth, rng, environment.random((h.length, 400)))
    final = learner.snapshot()  # [quantity, set, alternative, run]
    mean = final.mean(axis=-1)[:, 0]
    se = final.std(axis=-1, ddof=1)[:, 0] / np.sqrt(400)
    reference = paper.final.mean(axis=-1)[:, 0]
    reference_se = paper.final.std(axis=-1, ddof=1)[:, 0] / np.sqrt(400)
    assert np.all(np.abs(mean - reference) <= 4 * np.hypot(se, reference_se) + 1e-3)
    assert np.array_equal(general.final, paper.final)


@pytest.mark.parametrize("name", ALL)
def test_same_seed_same_numbers_for_every_scheme_and_worker_count(
    name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    import im_drake.experiment as experiment

    monkeypatch.setattr(experiment, "TABLE_CHUNK_RUNS", 3)
    machine = load_machine("grab-strut-drake-table")
    settings = ExperimentSettings(
        runs=7,
        iterations=30,
        schedule=Schedule.switch(0, 1, at=15),
        observed=True,
        scheme=name,
        seed=4,
    )
    one = run_experiment(machine, settings, workers=1)
    two = run_experiment(machine, settings, workers=2)
    np.testing.assert_array_equal(one.mean, two.mean)
    np.testing.assert_array_equal(one.final, two.final)
    other = run_experiment(machine, ExperimentSettings(**{**settings.__dict__, "seed": 5}))
    assert not np.array_equal(one.final, other.final)


def test_scheme_specs_name_their_errors() -> None:
    assert isinstance(parse_scheme("thompson"), Thompson)
    assert parse_scheme("pursuit:gain=0.1").gain == 0.1
    assert parse_scheme(" cd-thompson:warmup=5, threshold=2 ").warmup == 5
    assert isinstance(parse_scheme("klucb:plus=0"), KLUCB)
    assert parse_scheme("discounted-thompson:discount=0.9").discount == 0.9
    assert set(SCHEMES) == set(ALL)
    with pytest.raises(ValueError, match=r"unknown scheme 'ts': choose one of fu, pursuit"):
        parse_scheme("ts")
    with pytest.raises(
        ValueError,
        match=r"unknown parameter .gamma. \(parameters: base, trust, optimistic, discount, per_a",
    ):
        parse_scheme("discounted-thompson:gamma=0.9")
    with pytest.raises(ValueError, match=r"parameter gain must be a number, got 'fast'"):
        parse_scheme("pursuit:gain=fast")
    with pytest.raises(ValueError, match=r"gain must be in \(0, 1\]"):
        parse_scheme("pursuit:gain=2")
    with pytest.raises(ValueError, match=r"discount must be in \(0, 1\]"):
        parse_scheme("discounted-thompson:discount=0")
    with pytest.raises(ValueError, match=r"discounted-klucb: discount must be in \(0, 1\]"):
        parse_scheme("discounted-klucb:discount=1.5")
    assert parse_scheme("discounted-klucb:discount=0.996,base=0.75").spec == (
        "discounted-klucb:base=0.75,discount=0.996"
    )
    with pytest.raises(ValueError, match=r"must be finite"):
        parse_scheme("klucb:c=nan")
    with pytest.raises(ValueError, match=r"warmup must be >= 1"):
        parse_scheme("cd-thompson:warmup=0")
    assert parse_scheme("pursuit:gain=0.1").spec == "pursuit:gain=0.1"


def test_kl_upper_confidence_bound_solves_its_equation() -> None:
    mean = np.array([0.2, 0.5, 0.9, 1.0])
    count = np.array([10.0, 40.0, 5.0, 3.0])
    level = np.full(4, np.log(50.0))
    upper = kl_upper(mean, count, level)
    assert np.all(upper >= mean)
    inside = upper[:3]
    p = mean[:3]
    kl = p * np.log(p / inside) + (1 - p) * np.log((1 - p) / (1 - inside))
    np.testing.assert_allclose(count[:3] * kl, level[:3], rtol=1e-4)
    assert upper[3] >= 1.0 - 1e-9


def test_change_detection_restarts_an_algorithm_whose_reliability_falls() -> None:
    machine = parse_machine(BANDIT)
    scheme = ChangeDetectionThompson(warmup=20, drift=0.05, threshold=4.0)
    learner = Learner(machine, 50, scheme=scheme)
    h = learner.hierarchy
    good = h.truth(conditional_reliabilities(machine, 0))
    bad = good.copy()
    bad[0, 0, 0] = 0.2  # A falls from 0.9 to 0.2
    rng, environment = np.random.default_rng(7), np.random.default_rng(8)
    for t in range(400):
        truth = good if t < 200 else bad
        learner.step_table(0, truth, rng, environment.random((h.length, 50)))
    assert scheme.restarts[0, 0, 0].mean() >= 1.0
    assert np.mean(learner.recommended(0)[1][0] == 1) >= 0.8  # now B (0.6)


def test_an_unobserved_switch_is_tracked_by_discounting_and_not_without() -> None:
    machine = parse_machine(BANDIT)
    results = {}
    for scheme in (
        Thompson(),
        DiscountedThompson(discount=0.97),
        KLUCB(),
        DiscountedKLUCB(discount=0.97),
    ):
        learner = Learner(machine, 100, scheme=scheme)
        h = learner.hierarchy
        good = h.truth(conditional_reliabilities(machine, 0))
        bad = good.copy()
        bad[0, 0, 0] = 0.2
        rng, environment = np.random.default_rng(9), np.random.default_rng(10)
        for t in range(500):
            truth = good if t < 300 else bad
            learner.step_table(0, truth, rng, environment.random((h.length, 100)))
        results[scheme.name] = np.mean(learner.recommended(0)[1][0] == 1)
    assert results["discounted-thompson"] >= 0.8
    assert results["discounted-klucb"] >= 0.8
    assert results["thompson"] <= 0.5
    assert results["klucb"] <= 0.5


def test_discounted_klucb_discounts_the_outcomes_and_the_iteration_count() -> None:
    machine = parse_machine(BANDIT)
    scheme = DiscountedKLUCB(discount=0.9)
    learner = Learner(machine, 3, scheme=scheme)
    h = learner.hierarchy
    truth = h.truth(conditional_reliabilities(machine, 0))
    rng, environment = np.random.default_rng(0), np.random.default_rng(1)
    for _ in range(200):
        learner.step_table(0, truth, rng, environment.random((h.length, 3)))
    # t -> 1 / (1 - 0.9) = 10, and the observations (one a run per iteration) to the same sum.
    np.testing.assert_allclose(scheme._iterations[0], 10.0, rtol=1e-6)
    outcomes = scheme._successes[0] + scheme._failures[0] - 2.0 * scheme.base
    np.testing.assert_allclose(outcomes[h.valid].reshape(-1, 3).sum(axis=0), 10.0, rtol=1e-6)

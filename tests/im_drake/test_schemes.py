"""Every learning scheme on small machines with a known optimum, context keying where pooling
misleads, the scheme specs, and same seed -> same numbers.

The statistical checks use fixed seeds and margins that a broken update fails: each scheme is also
run with its update mutated (successes read as failures), and that run must fail the same check.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

from im_drake import ExperimentSettings, Schedule, run_experiment
from im_drake.compare import CompareSettings, compare
from im_drake.design import conditional_reliabilities, optimal_design
from im_drake.learner import Learner, PriorBelief
from im_drake.machine import Machine
from im_drake.machine_file import load_machine, parse_machine
from im_drake.schemes import (
    ESCB,
    KLUCB,
    SCHEMES,
    ChangeDetectionThompson,
    DiscountedKLUCB,
    DiscountedThompson,
    Fu,
    Observation,
    Pursuit,
    Scheme,
    SlidingKLUCB,
    Thompson,
    parse_scheme,
)
from tests.reference import reference_product_bound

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
    "escb",
    "discounted-thompson",
    "discounted-klucb",
    "sliding-klucb",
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


def learn_stationary(
    machine: Machine, scheme: Scheme, runs: int, iterations: int, seed: int, forgetting: float = 1.0
) -> tuple[Learner, np.ndarray, np.random.Generator]:
    """A learner after ``iterations`` in state 0 of ``machine``'s own table (the policy's stream
    from ``seed``, the environment's from ``seed + 1``), the truth table and the policy's
    generator."""
    learner = Learner(machine, runs, scheme=scheme, forgetting=forgetting)
    h = learner.hierarchy
    truth = h.truth(conditional_reliabilities(machine, 0))
    rng, environment = np.random.default_rng(seed), np.random.default_rng(seed + 1)
    for _ in range(iterations):
        learner.step_table(0, truth, rng, environment.random((h.length, runs)))
    return learner, truth, rng


def fraction_at_optimum(machine_text: str, scheme: Scheme, runs: int, iterations: int) -> float:
    """Fraction of runs whose recommended design is the optimum after ``iterations``."""
    machine = parse_machine(machine_text)
    learner, truth, _ = learn_stationary(machine, scheme, runs, iterations, seed=1)
    h = learner.hierarchy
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


def test_fu_learns_alike_on_the_experiments_draws_and_on_a_comparisons_streams() -> None:
    """Fu's scheme on Table 1 through the experiments' protocol (one block of draws per
    iteration, the compiled kernel) and through a comparison's (the scheme's generator, shared
    environment uniforms): two random streams of one process, so the mean final probability and
    estimated J of every alternative agree within 4 standard errors."""
    machine = load_machine()
    settings = ExperimentSettings(runs=400, iterations=200, forgetting=0.95, seed=5)
    paper = run_experiment(machine, settings)
    learner, _, _ = learn_stationary(machine, Fu(), 400, 200, seed=11, forgetting=0.95)
    final = learner.snapshot()  # [quantity, set, alternative, run]
    mean = final.mean(axis=-1)[:, 0]
    se = final.std(axis=-1, ddof=1)[:, 0] / np.sqrt(400)
    reference = paper.final.mean(axis=-1)[:, 0]
    reference_se = paper.final.std(axis=-1, ddof=1)[:, 0] / np.sqrt(400)
    assert np.all(np.abs(mean - reference) <= 4 * np.hypot(se, reference_se) + 1e-3)
    assert not np.array_equal(final, paper.final)  # two streams indeed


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


def test_scheme_parameters_are_read_as_their_declared_types() -> None:
    """Every parameter is declared bool, int or float, read as that type from a spec, written back
    the same way (a flag as 1 or 0), and checked on the Python side too."""
    for cls in SCHEMES.values():
        hints = typing.get_type_hints(cls)
        assert all(hints[f.name] in (bool, int, float) for f in dataclasses.fields(cls)), cls
    klucb = parse_scheme("klucb:local=1,plus=false")
    assert klucb.local is True and klucb.plus is False
    assert klucb.spec == "klucb:local=1,plus=0"
    assert parse_scheme(klucb.spec) == klucb
    window = parse_scheme("sliding-klucb:window=350").window
    assert window == 350 and isinstance(window, int)
    gain = parse_scheme("pursuit:gain=1").gain
    assert gain == 1.0 and isinstance(gain, float)
    with pytest.raises(ValueError, match=r"parameter window must be a whole number, got '300.5'"):
        parse_scheme("sliding-klucb:window=300.5")
    with pytest.raises(ValueError, match=r"parameter local is a flag: 0 or 1, got 'yes'"):
        parse_scheme("klucb:local=yes")
    with pytest.raises(ValueError, match=r"^klucb: local must be 0 or 1, got 2"):
        KLUCB(local=2)  # type: ignore[arg-type]
    for cls in SCHEMES.values():
        assert parse_scheme(cls().spec) == cls()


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
        match=r"unknown parameter .gamma. \(parameters: base, trust, local, optimistic, discount",
    ):
        parse_scheme("discounted-thompson:gamma=0.9")
    with pytest.raises(ValueError, match=r"parameter gain has no value; write pursuit:gain=VALUE"):
        parse_scheme("pursuit:gain")
    with pytest.raises(ValueError, match=r"parameter base is given twice; give it once"):
        parse_scheme("thompson:base=1,base=2")
    # Every parameter is checked when the spec is read, before any run, naming its own scheme.
    for spec, message in (
        ("thompson:base=0", r"^thompson: base must be in \(0, 100\]"),
        ("cd-thompson:trust=2", r"^cd-thompson: trust must be in \(0, 1\]"),
        ("sliding-klucb:base=0", r"^sliding-klucb: base must be"),
        ("escb:c=-1", r"^escb: c must be in \[0, 10\]"),
        ("escb:plus=2", r"^scheme 'escb': parameter plus is a flag: 0 or 1, got '2'"),
        ("thompson:optimistic=-1", r"^scheme 'thompson': parameter optimistic is a flag"),
        ("discounted-thompson:optimistic=2", r"'discounted-thompson': parameter optimistic is"),
    ):
        with pytest.raises(ValueError, match=message):
            parse_scheme(spec)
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


# A task of two uncertain primitives (a then b) against one of a single one (c), and a task that
# executes its primitive twice (d d).
PRODUCT = """
[machine]
name = "product"
rho = 1.0
[events.a.algorithms.A1]
cost = 0.0
reliability = [0.9]
[events.a.algorithms.A2]
cost = 0.0
reliability = [0.6]
[events.b.algorithms.B]
cost = 0.05
reliability = [0.9]
[events.c.algorithms.C]
cost = 0.1
reliability = [0.8]
[events.d.algorithms.D]
cost = 0.0
reliability = [0.85]
[grammar]
start = "S"
productions = [
  { lhs = "S", rhs = ["a", "b"], p = 0.4 },
  { lhs = "S", rhs = ["c"], p = 0.3 },
  { lhs = "S", rhs = ["d", "d"], p = 0.3 },
]
"""


def test_escb_rates_each_task_by_one_bound_on_the_design_it_would_execute() -> None:
    machine = parse_machine(PRODUCT)
    learner, _, rng = learn_stationary(machine, ESCB(), 5, 40, seed=0)
    h, scheme = learner.hierarchy, learner.scheme
    scheme.plan(0, rng)
    decisions = scheme.rate(0, scheme._decide(0, scheme.index(0, rng)))
    task_cost = decisions.task_cost
    mean, count = scheme.mean_count(0)
    t = scheme._iterations[0]
    labels = [a.label for a in h.automata]
    for run in range(5):
        for task, events in enumerate(list(t.events) for t in machine.grammar.tasks()):
            factors = sorted(set(events), key=events.index)
            slots = [int(decisions.best[labels.index(e), run]) for e in factors]
            k = [labels.index(e) for e in factors]
            p = np.array([mean[a, s, run] for a, s in zip(k, slots, strict=True)])
            n = np.array([count[a, s, run] for a, s in zip(k, slots, strict=True)])
            times = np.array([events.count(e) for e in factors], dtype=float)
            level = np.log(max(t / n.min(), 1.0))
            # Each repeated primitive as that many factors sharing its observations equally.
            log_r = reference_product_bound(
                np.repeat(p, times.astype(int)), np.repeat(n / times, times.astype(int)), level
            )
            cost = sum(times[i] * h.weighted_cost[k[i], slots[i]] for i in range(len(k)))
            assert task_cost[task, run] <= 1 - np.exp(log_r) + cost + 1e-9
            assert task_cost[task, run] >= 1 - np.exp(log_r) + cost - 1e-4


def test_every_design_row_is_served_by_the_automata_its_slots_select() -> None:
    machine = load_machine("grab-strut-drake-table")  # contexts: e2's automaton follows e3
    h = Learner(machine, 50, scheme=ESCB()).hierarchy
    decisions = h.decide(np.random.default_rng(0).random((*h.valid.shape, 50)))
    slots = decisions.row_slots()  # [row, position, run]
    rows = len(h.row_task)
    tasks = np.repeat(h.row_task[:, None], 50, axis=1).ravel()
    for position in range(h.length):
        _, alive, automaton, _ = h.occurrence(
            tasks, position, slots.transpose(1, 0, 2).reshape(h.length, -1)
        )
        expected = np.where(alive, automaton, -1).reshape(rows, 50)
        np.testing.assert_array_equal(
            np.broadcast_to(h.row_automaton[:, position, None], (rows, 50)), expected
        )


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


def test_an_unobserved_switch_is_tracked_by_forgetting_and_not_without() -> None:
    machine = parse_machine(BANDIT)
    results = {}
    for scheme in (
        Thompson(),
        DiscountedThompson(discount=0.97),
        KLUCB(),
        DiscountedKLUCB(discount=0.97),
        SlidingKLUCB(window=100),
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
    assert results["sliding-klucb"] >= 0.8
    assert results["thompson"] <= 0.5
    assert results["klucb"] <= 0.5


def test_sliding_klucb_holds_exactly_the_outcomes_of_its_last_window_iterations() -> None:
    """On a machine with tasks of one and two positions and a primitive executed twice in a task,
    after 120 iterations the posteriors are the prior plus the outcomes of iterations 91-120, and
    the bound's iteration count is 30."""
    log: list[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    @dataclass
    class Logged(SlidingKLUCB):
        name: ClassVar[str] = "logged"

        def observe(self, seen: Observation) -> None:
            q, k, j, z, runs = seen.executed()
            log.append((int(self._iterations[q]), k, j, z, runs))
            super().observe(seen)

    machine = parse_machine(PRODUCT)
    scheme = Logged(window=30)
    learn_stationary(machine, scheme, 6, 120, seed=3)
    successes = np.zeros(scheme._successes.shape[1:])
    failures = np.zeros_like(successes)
    for iteration, k, j, z, runs in log:
        if iteration > 90:
            np.add.at(successes, (k, j, runs), z)
            np.add.at(failures, (k, j, runs), 1.0 - z)
    assert successes.sum() > 100 and failures.sum() > 10
    np.testing.assert_allclose(scheme._successes[0] - scheme.base, successes)
    np.testing.assert_allclose(scheme._failures[0] - scheme.base, failures)
    assert scheme.elapsed(0) == 30.0
    with pytest.raises(ValueError, match=r"sliding-klucb: window must be in \[1, 1000000\]"):
        parse_scheme("sliding-klucb:window=0")


def test_discounted_klucb_discounts_the_outcomes_and_the_iteration_count() -> None:
    """The posteriors move back toward a prior of 2.5 pseudo-outcomes each (not 1, where
    multiplying and dividing by it are alike)."""
    machine = parse_machine(BANDIT)
    scheme = DiscountedKLUCB(discount=0.9, base=2.5)
    learner, _, _ = learn_stationary(machine, scheme, 3, 200, seed=0)
    h = learner.hierarchy
    # t -> 1 / (1 - 0.9) = 10, and the observations (one a run per iteration) to the same sum.
    np.testing.assert_allclose(scheme._iterations[0], 10.0, rtol=1e-6)
    outcomes = scheme._successes[0] + scheme._failures[0] - 2.0 * scheme.base
    np.testing.assert_allclose(outcomes[h.valid].reshape(-1, 3).sum(axis=0), 10.0, rtol=1e-6)


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("pursuit:gain=0", "pursuit: gain must be in (0, 1], got 0.0"),
        ("thompson:base=101", "thompson: base must be in (0, 100], got 101.0"),
        ("klucb:trust=0", "klucb: trust must be in (0, 1], got 0.0"),
        ("thompson:trust=1.5", "thompson: trust must be in (0, 1], got 1.5"),
        ("escb:local=2", "scheme 'escb': parameter local is a flag: 0 or 1, got '2'"),
        (
            "thompson:optimistic=3",
            "scheme 'thompson': parameter optimistic is a flag: 0 or 1, got '3'",
        ),
        ("klucb:c=11", "klucb: c must be in [0, 10], got 11.0"),
        ("klucb:plus=3", "scheme 'klucb': parameter plus is a flag: 0 or 1, got '3'"),
        (
            "discounted-thompson:discount=1.5",
            "discounted-thompson: discount must be in (0, 1], got 1.5",
        ),
        (
            "discounted-thompson:per_arm=2",
            "scheme 'discounted-thompson': parameter per_arm is a flag: 0 or 1, got '2'",
        ),
        ("discounted-klucb:discount=0", "discounted-klucb: discount must be in (0, 1], got 0.0"),
        ("sliding-klucb:window=0", "sliding-klucb: window must be in [1, 1000000], got 0"),
        (
            "sliding-klucb:window=1000001",
            "sliding-klucb: window must be in [1, 1000000], got 1000001",
        ),
        ("cd-thompson:warmup=0", "cd-thompson: warmup must be >= 1, got 0"),
        ("cd-thompson:drift=1", "cd-thompson: drift must be in [0, 1), got 1.0"),
        ("cd-thompson:drift=-0.1", "cd-thompson: drift must be in [0, 1), got -0.1"),
        ("cd-thompson:threshold=0", "cd-thompson: threshold must be > 0, got 0.0"),
    ],
)
def test_every_scheme_parameter_is_refused_outside_its_rule_naming_it(
    spec: str, message: str
) -> None:
    with pytest.raises(ValueError) as refused:
        parse_scheme(spec)
    assert str(refused.value) == message


@pytest.mark.parametrize(
    "spec",
    [
        "pursuit:gain=1",
        "thompson:base=100,trust=1,local=1,optimistic=1",
        "klucb:c=0,plus=1",
        "klucb:c=10,plus=0",
        "discounted-thompson:discount=1,per_arm=1",
        "discounted-klucb:discount=1",
        "sliding-klucb:window=1",
        "sliding-klucb:window=1000000",
        "cd-thompson:warmup=1,drift=0,threshold=0.001",
    ],
)
def test_every_scheme_parameter_is_accepted_at_the_edges_of_its_rule(spec: str) -> None:
    assert parse_scheme(spec).name == spec.split(":")[0]


def _one_event_learner(spec: str, prior: PriorBelief | None = None) -> Learner:
    """A learner of one run on the paper's machine with the scheme ``spec``."""
    return Learner(load_machine(), 1, scheme=parse_scheme(spec), prior=prior)


def _observe(learner: Learner, event: str, slot: int, outcomes: list[float]) -> int:
    h = learner.hierarchy
    k = next(i for i, a in enumerate(h.automata) if a.label == event)
    for z in outcomes:
        learner.observations[0, k, slot, 0] += 1.0
        learner.scheme.observe(
            Observation(
                0,
                np.array([k]),
                np.array([slot]),
                np.array([z]),
                np.array([True]),
                learner.observations[0],
            )
        )
    return k


def test_klucb_confidence_level_adds_c_log_log_h() -> None:
    """``log h + c log log h`` with ``h = t / n`` (KL-UCB+, floored at 1) or ``h = t``."""
    for plus in (1, 0):
        learner = _one_event_learner(f"klucb:c=3,plus={plus}")
        scheme = learner.scheme
        scheme._iterations[0] = 50.0
        count = np.array([1.0, 5.0, 100.0])
        h = np.maximum(50.0 / count, 1.0) if plus else np.full(3, 50.0)
        expected = np.log(h) + 3.0 * np.log(np.maximum(np.log(h), 1.0))
        np.testing.assert_allclose(scheme.confidence_level(0, count), expected, atol=1e-12)


def test_a_robust_prior_mixes_its_parts_by_their_posterior_weights() -> None:
    """KL-UCB's mean and count (and the point estimate) under ``trust Beta(model) + (1 - trust)
    Beta(base, base)``: the parts' posterior means and counts weighted by the posterior weight of
    the model part, computed here from the Beta marginal likelihoods."""
    from scipy.special import betaln, expit

    key = ("e2", "MSD4", 0, "")
    belief = PriorBelief(reliability={key: 0.8}, strength={key: 10.0})
    learner = _one_event_learner("klucb:trust=0.6,base=1", belief)
    k = _observe(learner, "e2", 3, [1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
    mean, count = learner.scheme.mean_count(0)
    a, b = 1.0 + 8.0 + 2.0, 1.0 + 2.0 + 4.0  # model part: Beta(1 + 8, 1 + 2) and the outcomes
    a0, b0 = 1.0 + 2.0, 1.0 + 4.0  # uninformed part
    log_ratio = betaln(a, b) - betaln(a0, b0) - (betaln(9.0, 3.0) - betaln(1.0, 1.0))
    weight = expit(np.log(0.6 / 0.4) + log_ratio)
    assert 0.05 < weight < 0.95
    assert mean[k, 3, 0] == pytest.approx(weight * a / (a + b) + (1 - weight) * a0 / (a0 + b0))
    assert count[k, 3, 0] == pytest.approx(weight * (a + b) + (1 - weight) * (a0 + b0))
    assert learner.scheme.estimate(0)[k, 3, 0] == pytest.approx(mean[k, 3, 0])
    assert mean[k, 0, 0] == pytest.approx(0.5) and count[k, 0, 0] == pytest.approx(2.0)


def test_the_alternative_cost_has_one_row_per_deciding_automaton() -> None:
    paper = _one_event_learner("fu")
    assert paper.scheme.alternative_cost().shape == (1, 0, paper.hierarchy.slots, 1)
    coupled = Learner(load_machine("sense-filter-control"), 2, scheme=parse_scheme("thompson"))
    assert coupled.scheme.alternative_cost().shape == (1, 1, coupled.hierarchy.slots, 2)

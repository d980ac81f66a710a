"""The decision rule: every alternative rated by the best design through it, against the
brute-force reference of tests/decision_reference.py."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from im_drake.design import conditional_reliabilities, enumerate_designs, optimal_design
from im_drake.hierarchy import Hierarchy
from im_drake.kl_bounds import escb_upper
from im_drake.learner import Learner
from im_drake.machine import Machine
from im_drake.machine_file import parse_machine
from im_drake.schemes import ESCB, SCHEMES, Fu, Observation, Pursuit, parse_scheme
from tests.decision_reference import local_rule_choice, reference_choice
from tests.strategies import context_machines, machines

# A sensor, then a filter keyed by the sensor: sensor A is 0.01 better on its own, but only after
# sensor B does the free filter work (after A it fails half the time).
COUPLED = """
[machine]
name = "coupled"
rho = 1.0
states = ["s"]

[events.sense]
description = "read the sensor"
[events.sense.algorithms.A]
cost = 0.0
reliability = [0.95]
[events.sense.algorithms.B]
cost = 0.0
reliability = [0.94]

[events.filter]
description = "filter the reading"
[events.filter.context]
values = { afterA = ["sense:A"], afterB = ["sense:B"] }
[events.filter.algorithms.free]
cost = 0.0
reliability = { afterA = [0.5], afterB = [0.99] }
[events.filter.algorithms.paid]
cost = 0.3
reliability = { afterA = [0.99], afterB = [0.99] }

[grammar]
start = "S"
productions = [{ lhs = "S", rhs = ["sense", "filter"], p = 1.0 }]
"""


def values_of(hierarchy: Hierarchy, values: np.ndarray, run: int):
    """The reference's view of ``values[automaton, slot, run]``: (event, key), algorithm -> v."""
    machine = hierarchy.machine
    index = {(machine.events[a.event].id, a.key): i for i, a in enumerate(hierarchy.automata)}

    def value(automaton: tuple[str, str], name: str) -> float:
        event = machine.event(automaton[0])
        return float(values[index[automaton], event.algorithm_index(name), run])

    return value


def assert_engine_is_the_reference(hierarchy: Hierarchy, values: np.ndarray) -> None:
    """The engine's task J, recommended design and deciding alternatives' J on ``values`` are the
    reference's, run by run."""
    machine = hierarchy.machine
    decisions = hierarchy.decide(values)
    tasks, slots = decisions.recommended()
    through = decisions.alternative_cost()
    for run in range(values.shape[-1]):
        value = values_of(hierarchy, values, run)
        choice = reference_choice(machine, hierarchy.keying, value, hierarchy.rho)
        np.testing.assert_allclose(decisions.task_cost[:, run], choice.task_objective, atol=1e-12)
        assert tasks[run] == choice.task
        task = hierarchy.tasks[choice.task]
        chosen = tuple(
            machine.event(e).algorithms[slots[p, run]].name for p, e in enumerate(task.events)
        )
        assert chosen == choice.algorithms
        for i, k in enumerate(hierarchy.deciding_automata):
            automaton = hierarchy.automata[k]
            event = machine.events[automaton.event]
            for j, algorithm in enumerate(event.algorithms):
                key = ((event.id, automaton.key), algorithm.name)
                if key in choice.through:
                    assert through[i, j, run] == pytest.approx(choice.through[key], abs=1e-12)


def random_values(hierarchy: Hierarchy, runs: int, seed: int) -> np.ndarray:
    """Values with ties: a few levels, so that the tie rule is exercised too."""
    rng = np.random.default_rng(seed)
    return rng.choice([0.0, 0.3, 0.5, 0.9, 1.0], size=(*hierarchy.valid.shape, runs)) * (
        rng.random((*hierarchy.valid.shape, runs)) < 0.7
    ) + rng.random((*hierarchy.valid.shape, runs)) * (rng.random() < 0.5)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(machine=context_machines(), keying=st.sampled_from(["context", "event", "task", "value"]))
def test_the_engine_decides_as_the_reference_on_random_machines_with_contexts(
    machine: Machine, keying: str
) -> None:
    hierarchy = Hierarchy(machine, keying)  # type: ignore[arg-type]
    assert_engine_is_the_reference(hierarchy, random_values(hierarchy, 6, seed=len(keying)))


def test_the_random_machines_have_deciding_positions() -> None:
    """The strategy does produce machines whose sources decide (so the test above tests rows).

    Which machines a derandomised Hypothesis draws depends on the project's modules imported so
    far (it mixes their literal constants into its draws), hence on the tests run before: of 60
    draws, 4 to 22 decided by test order; of 200, 42 whatever was imported (measured)."""
    found = 0

    @settings(max_examples=200, deadline=None, database=None, derandomize=True)
    @given(machine=context_machines())
    def count(machine: Machine) -> None:
        nonlocal found
        found += bool(Hierarchy(machine, "value").decides.any())

    count()
    assert found >= 10


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(machine=machines(max_nonterminals=4), data=st.data())
def test_without_contexts_the_rule_is_the_local_one(machine: Machine, data: st.DataObject) -> None:
    """No position decides: each task has one row, every algorithm keeps its own J, and the
    design chosen is the previous rule's (every automaton at its own least J)."""
    hierarchy = Hierarchy(machine, data.draw(st.sampled_from(["context", "event", "task"])))
    assert not hierarchy.decides.any() and len(hierarchy.row_task) == len(hierarchy.tasks)
    values = random_values(hierarchy, 4, seed=1)
    tasks, slots = hierarchy.decide(values).recommended()
    for run in range(4):
        task, names = local_rule_choice(
            machine, hierarchy.keying, values_of(hierarchy, values, run)
        )
        assert tasks[run] == task
        events = hierarchy.tasks[task].events
        assert tuple(
            machine.event(e).algorithms[slots[p, run]].name for p, e in enumerate(events)
        ) == (names)


def test_the_locally_better_source_is_the_wrong_one_and_the_rule_finds_it() -> None:
    machine = parse_machine(COUPLED)
    hierarchy = Hierarchy(machine, "context")
    truth = np.array(
        [[[0.95], [0.94]], [[0.5], [0.99]], [[0.99], [0.99]]]
    )  # sense; filter after A; filter after B
    assert [a.label for a in hierarchy.automata] == ["sense", "filter [afterA]", "filter [afterB]"]
    assert_engine_is_the_reference(hierarchy, truth)
    tasks, slots = hierarchy.decide(truth).recommended()
    assert slots[:, 0].tolist() == [1, 0]  # B, then the free filter: J = 1 - 0.94 * 0.99
    # The previous rule takes A (its own J is 0.01 less) and pays for the filter: J 0.3595.
    _, local = local_rule_choice(machine, "context", values_of(hierarchy, truth, 0))
    assert local == ("A", "paid")
    with pytest.raises(AssertionError):
        assert (
            local == reference_choice(machine, "context", values_of(hierarchy, truth, 0)).algorithms
        )
    best = optimal_design(machine, 0)
    assert best.label == "sense(B) filter(free)"
    assert best.objective == pytest.approx(1 - 0.94 * 0.99)
    # The alternative J of the sensor: each algorithm by the best design through it.
    through = hierarchy.decide(truth).alternative_cost()
    assert through[0, :, 0] == pytest.approx([1 - 0.95 * 0.99 + 0.3, 1 - 0.94 * 0.99])


def test_the_off_line_optimum_is_the_rule_on_the_truth_and_enumeration_ranks_all() -> None:
    """The rule rates an event outside the sources by its own J: where another of its algorithms
    gives the task a lower J, the enumeration (every design) finds that design."""
    machine = parse_machine(
        """
[machine]
name = "trade"
rho = 1.0
states = ["s"]
[events.a]
[events.a.algorithms.sure]
cost = 0.05
reliability = [1.0]
[events.a.algorithms.cheap]
cost = 0.0
reliability = [0.9]
[events.b]
[events.b.algorithms.only]
cost = 0.0
reliability = [0.4]
[grammar]
start = "S"
productions = [{ lhs = "S", rhs = ["a", "b"], p = 1.0 }]
"""
    )
    rule = optimal_design(machine, 0)
    assert rule.label == "a(sure) b"  # own J 0.05 against 0.1
    assert rule.objective == pytest.approx(0.65)
    assert enumerate_designs(machine, 0)[0].label == "a(cheap) b"  # J 0.64
    assert optimal_design(machine, 0, per="occurrence").label == "a(cheap) b"


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(machine=context_machines())
def test_the_off_line_optimum_is_the_reference_on_the_truth(machine: Machine) -> None:
    for state in range(len(machine.states)):
        truth = conditional_reliabilities(machine, state)

        def value(automaton: tuple[str, str], name: str, truth: dict = truth) -> float:
            return truth[(automaton[0], name, automaton[1])]

        choice = reference_choice(machine, "value", value)
        best = optimal_design(machine, state)
        assert best.objective == pytest.approx(choice.objective, abs=1e-12)
        tied = best.task == machine.grammar.tasks()[choice.task]
        assert tied or best.objective <= choice.objective + 1e-12


# -- every scheme, on its own values ----------------------------------------------------------

SCHEME_NAMES = sorted(SCHEMES)


def _step_checked(learner: Learner, truth: np.ndarray, rng, uniforms: np.ndarray) -> None:
    """One table iteration of ``learner`` (as Learner.step_table), checking every decision
    against the reference: the plan on the scheme's own values, the alternative Fu and pursuit
    reinforce, the recommendation on the point estimates."""
    h, scheme = learner.hierarchy, learner.scheme
    machine = h.machine
    captured: dict[str, np.ndarray] = {}
    if not scheme.probabilistic:
        original = scheme.index

        def spy(q, generator):
            captured["index"] = values = original(q, generator)
            return values

        scheme.index = spy  # type: ignore[method-assign]
        if isinstance(scheme, ESCB):
            captured["multiplier"] = scheme._multiplier[0].copy()
            captured["mean_count"] = scheme.mean_count(0)
    tasks = scheme.plan(0, rng)
    if not scheme.probabilistic:
        scheme.index = original  # type: ignore[method-assign]
        values = captured["index"]
        objective = None
        for run in range(learner.runs):
            if isinstance(scheme, ESCB):
                objective = _escb_objective(learner, captured, run)
            choice = reference_choice(machine, h.keying, values_of(h, values, run), None, objective)
            assert tasks[run] == choice.task
            planned = tuple(
                machine.event(e).algorithms[scheme._planned[p, run]].name
                for p, e in enumerate(h.tasks[tasks[run]].events)
            )
            assert planned == choice.algorithms
    slots = np.full((h.length, learner.runs), -1)
    for position in range(h.length):
        event, alive, automaton, context = h.occurrence(tasks, position, slots)
        if not alive.any():
            break
        slot = scheme.choose(0, position, automaton, alive, rng)
        success = uniforms[position] < truth[np.maximum(event, 0), context, slot]
        slots[position] = np.where(alive, slot, -1)
        counts = learner.observations[0]
        counts[automaton[alive], slot[alive], np.flatnonzero(alive)] += 1.0
        before = scheme.probability()[0].copy() if scheme.probabilistic else None
        updates = scheme._updates[0].copy() if scheme.probabilistic else None
        scheme.observe(Observation(0, automaton, slot, success.astype(float), alive, counts))
        if scheme.probabilistic:
            _check_reinforcement(learner, automaton, alive, before, updates)
    scheme.finish(0, tasks)
    recommended_tasks, recommended_slots = learner.recommended(0)
    estimate = scheme.estimate()[0]
    for run in range(learner.runs):
        choice = reference_choice(machine, h.keying, values_of(h, estimate, run))
        assert recommended_tasks[run] == choice.task
        names = tuple(
            machine.event(e).algorithms[recommended_slots[p, run]].name
            for p, e in enumerate(h.tasks[choice.task].events)
        )
        assert names == choice.algorithms


def _check_reinforcement(learner, automaton, alive, before, updates) -> None:
    """Fu's and pursuit's lambda: 1 on the alternatives of least J (the reference's designs
    through them for a deciding automaton), read back from the probability update."""
    h, scheme = learner.hierarchy, learner.scheme
    after = scheme.probability()[0]
    estimate = scheme.estimate()[0]
    for run in np.flatnonzero(alive):
        k = int(automaton[run])
        size = int(h.sizes[k])
        step = float(scheme.step(np.array([updates[k, run]]))[0])
        lam = before[k, :size, run] + (after[k, :size, run] - before[k, :size, run]) / step
        a = h.automata[k]
        event = h.machine.events[a.event]
        if h.deciding[k]:
            through = reference_choice(h.machine, h.keying, values_of(h, estimate, run)).through
            cost = np.array(
                [through.get(((event.id, a.key), x.name), np.inf) for x in event.algorithms]
            )
        else:
            cost = 1.0 - estimate[k, :size, run] + h.weighted_cost[k, :size]
        least = (cost <= cost.min()).astype(float)
        np.testing.assert_allclose(lam, least / least.sum(), atol=1e-9)


def _escb_objective(learner: Learner, captured: dict, run: int):
    """ESCB's rating of a design, from the state the plan saw: one bound on its product over its
    distinct automata (at their first occurrences), solved from the multiplier the engine's row
    of that design started from (the numeric solver is the engine's; the choice is tested)."""
    h, scheme = learner.hierarchy, learner.scheme
    machine = h.machine
    mean, count = captured["mean_count"]
    index = {(machine.events[a.event].id, a.key): i for i, a in enumerate(h.automata)}

    def row_of(task: int, ks: list[int], js: list[int]) -> int:
        for row in np.flatnonzero(h.row_task == task):
            fixed = h.row_fixed[row, : len(ks)]
            if h.row_automaton[row, : len(ks)].tolist() == ks and all(
                f < 0 or f == j for f, j in zip(fixed, js, strict=True)
            ):
                return int(row)
        raise AssertionError("no engine row for the reference's design")

    def objective(task: int, automata, names) -> float:
        ks = [index[a] for a in automata]
        js = [machine.event(a[0]).algorithm_index(n) for a, n in zip(automata, names, strict=True)]
        order = list(dict.fromkeys(ks))  # distinct automata, by first occurrence
        slot = dict(zip(ks, js, strict=True))
        p = [mean[k, slot[k], run] for k in order]
        n = [count[k, slot[k], run] for k in order]
        w = [float(ks.count(k)) for k in order]
        pad = h.length - len(order)
        level = scheme.confidence_level(0, np.array([min(n)]))
        log_r, _ = escb_upper(
            np.array([p + [0.5] * pad]),
            np.array([n + [0.0] * pad]),
            level,
            captured["multiplier"][row_of(task, ks, js), run : run + 1],
            np.array([w + [1.0] * pad]),
        )
        cost = sum(w[i] * h.weighted_cost[k, slot[k]] for i, k in enumerate(order))
        return float(1.0 - np.exp(log_r[0]) + cost)

    return objective


@pytest.mark.parametrize("name", SCHEME_NAMES)
@pytest.mark.parametrize("text", [COUPLED, None], ids=["coupled", "random"])
def test_every_scheme_decides_as_the_reference(name: str, text: str | None) -> None:
    machine = parse_machine(text) if text else _random_context_machine()
    scheme = parse_scheme(name)
    learner = Learner(machine, 4, scheme=scheme)
    h = learner.hierarchy
    truth = h.truth(conditional_reliabilities(machine, 0))
    rng, environment = np.random.default_rng(3), np.random.default_rng(4)
    for _ in range(30):
        _step_checked(learner, truth, rng, environment.random((h.length, 4)))


@functools.cache
def _random_context_machine() -> Machine:
    """A fixed machine drawn once from the strategy whose sources decide in two tasks (searched
    for once per session: the search is derandomized, so it always finds the same machine)."""

    found: list[Machine] = []

    @settings(max_examples=200, deadline=None, database=None, derandomize=True)
    @given(machine=context_machines())
    def pick(machine: Machine) -> None:
        h = Hierarchy(machine, "context")
        if not found and h.decides.any() and len(h.tasks) >= 2 and h.valid.sum() >= 5:
            found.append(machine)

    pick()
    assert found
    return found[0]


@pytest.mark.parametrize("name", ["thompson", "klucb"])
def test_the_previous_rule_fails_the_reference_test(name: str) -> None:
    """The previous, local rule (``local=1``: every automaton at its own least J) fails the test
    above on the coupled machine: the test can fail."""
    with pytest.raises(AssertionError):
        test_every_scheme_decides_as_the_reference(f"{name}:local=1", COUPLED)


def test_fu_and_pursuit_reinforce_the_sensor_whose_designs_are_best() -> None:
    """With the true reliabilities as estimates, the sensor's lambda goes to B."""
    machine = parse_machine(COUPLED)
    for scheme in (Fu(), Pursuit()):
        learner = Learner(machine, 1, scheme=scheme)
        h = learner.hierarchy
        scheme._estimate[0, :, :, 0] = h.truth(conditional_reliabilities(machine, 0))[
            [0, 1, 1], [0, 0, 1]
        ]
        scheme._stale[0] = True  # the estimates were written by hand
        through = scheme.estimated(0).alternative_cost()
        assert np.argmin(through[0, :, 0]) == 1


def test_learns_summary_records_the_designs_the_runs_recommend() -> None:
    """summary.json's "recommended": the rule on each run's final estimates; with the local rule
    the runs recommend the locally better sensor instead."""
    from im_drake.experiment import ExperimentSettings, run_experiment
    from im_drake.results import recommended_designs, summary

    machine = parse_machine(COUPLED)
    counts = {}
    for spec in ("klucb", "klucb:local=1"):
        result = run_experiment(
            machine, ExperimentSettings(runs=20, iterations=300, scheme=spec, seed=1)
        )
        counts[spec] = recommended_designs(result)["shared"]
        assert sum(counts[spec].values()) == 20
        assert summary(result)["recommended"] == {"shared": counts[spec]}
    assert next(iter(counts["klucb"])) == "sense(B) filter(free)"
    assert next(iter(counts["klucb:local=1"])) == "sense(A) filter(paid)"


def test_optimal_design_names_an_unknown_reading() -> None:
    with pytest.raises(ValueError, match="per must be 'event' or 'occurrence'"):
        optimal_design(parse_machine(COUPLED), 0, per="task")  # type: ignore[arg-type]

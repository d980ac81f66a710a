"""The learner (im_drake.learner): convergence on the paper's machine, task keying, the records'
footprint, deciding sources, each occurrence learned by its key's automaton, the propagation rule,
priors, and executions through an environment."""

from __future__ import annotations

import numpy as np
import pytest

from im_drake.design import conditional_reliabilities, optimal_design
from im_drake.environment import TableEnvironment
from im_drake.experiment import ExperimentSettings, Schedule, alternatives, run_experiment
from im_drake.learner import Footprint, Learner, PriorBelief
from im_drake.machine_file import load_machine, parse_machine
from im_drake.schemes import Fu, parse_scheme

MACHINE = load_machine()
ALTERNATIVES = alternatives(MACHINE)


def true_cost(event_id: str, algorithm: str, state: int) -> float:
    event = MACHINE.event(event_id)
    spec = event.algorithms[event.algorithm_index(algorithm)]
    return MACHINE.cost_function(spec.reliability[state], spec.cost)


@pytest.mark.parametrize("state", [0, 1])
def test_observed_stationary_machine_learns_the_optimum(state: int) -> None:
    """50 runs x 3000 iterations in one state: at every automaton that learns, the optimal
    alternative has the largest mean probability, above 0.55, and its estimated J is right."""
    settings = ExperimentSettings(
        runs=50, iterations=3000, schedule=Schedule.constant(state), observed=True, seed=11
    )
    result = run_experiment(MACHINE, settings, keep_trajectories=True)
    optimum = optimal_design(MACHINE, state)
    final = result.trajectories[-1][:, state]  # [quantity, alternative, run]
    mean_probability = final[0].mean(axis=-1)
    # The median over runs: Fu's scheme with R(0) = 0 never tries again an algorithm whose
    # probability has decayed, so some runs end without ever executing the optimal one (its
    # estimate is still R(0) = 0); the median run has converged.
    median_cost = np.median(final[1], axis=-1)

    optimal: dict[str, tuple[str, float]] = {
        event: (algorithm, true_cost(event, algorithm, state))
        for event, algorithm in optimum.algorithm_per_event.items()
    }
    grammar = MACHINE.grammar
    for index in optimum.task.productions:
        production = grammar.productions[index]
        optimal[production.lhs] = (str(production), optimum.objective)

    for decision, (best, cost) in optimal.items():
        members = [i for i, a in enumerate(ALTERNATIVES) if a.decision == decision]
        if len(members) == 1:
            continue
        best_index = next(i for i in members if ALTERNATIVES[i].name == best)
        others = [mean_probability[i] for i in members if i != best_index]
        assert mean_probability[best_index] > max(others), decision
        assert mean_probability[best_index] > 0.55, decision
        assert median_cost[best_index] == pytest.approx(cost, abs=0.05), decision


def test_task_keyed_coordination_learns_each_task_apart() -> None:
    """Keyed by task, e2 after stereo and e2 after the prior are two automata, each learning its
    own reliabilities; in the stationary observed case both settle on the optimal MSD4."""
    settings = ExperimentSettings(
        runs=40,
        iterations=1500,
        schedule=Schedule.constant(0),
        observed=True,
        coordination="task",
        seed=12,
    )
    result = run_experiment(MACHINE, settings)
    names = [(a.decision, a.name) for a in result.alternatives]
    stereo_e2 = [d for d, _ in names if d.startswith("e2 @ e3")]
    prior_e2 = [d for d, _ in names if d.startswith("e2 @ e0")]
    assert stereo_e2 and prior_e2
    final = result.mean[-1, 0, 0]
    for decision in (stereo_e2[0], prior_e2[0]):
        members = {n: final[i] for i, (d, n) in enumerate(names) if d == decision}
        assert max(members, key=members.get) == "MSD4", decision
    counts = result.observations[0].mean(axis=-1)
    assert len(counts) == sum(a.level == "coordination" for a in result.alternatives)


@pytest.mark.parametrize("spec", ["fu", "pursuit", "thompson", "klucb", "klucb:local=1", "escb"])
@pytest.mark.parametrize("observed", [False, True])
@pytest.mark.parametrize("name", ["grab-strut", "sense-filter-control"])
def test_footprint_is_the_size_of_a_learners_records(spec: str, observed: bool, name: str) -> None:
    """The sizes the memory checks use, computed without building a learner, are those of a
    built learner's state arrays and snapshot (a deciding automaton's alternative costs counted
    only under the rule that has them)."""
    machine = load_machine(name)
    scheme = parse_scheme(spec)
    footprint = Footprint.of(machine, scheme, "context", observed)
    runs = 3
    learner = Learner(machine, runs, scheme=scheme.fresh(), observed=observed)
    assert footprint.state_bytes_per_run * runs == sum(a.nbytes for a in learner.state_arrays())
    assert footprint.snapshot_shape == learner.snapshot().shape[:3]


# -- what each iteration executes and where it is learned ----------------------------------------

# A sensor, then a filter keyed by the sensor's algorithm: after A every filter fails, after B
# every filter succeeds, so that each outcome says which automaton learned it.
DECIDING = """
[machine]
name = "deciding"
rho = 1.0
states = ["s"]

[events.sense]
description = "read the sensor"
[events.sense.algorithms.A]
cost = 0.0
reliability = [1.0]
[events.sense.algorithms.B]
cost = 0.1
reliability = [1.0]

[events.filter]
description = "filter the reading"
[events.filter.context]
values = { afterA = ["sense:A"], afterB = ["sense:B"] }
[events.filter.algorithms.free]
cost = 0.0
reliability = { afterA = [0.0], afterB = [1.0] }
[events.filter.algorithms.paid]
cost = 0.3
reliability = { afterA = [0.0], afterB = [1.0] }

[grammar]
start = "S"
productions = [{ lhs = "S", rhs = ["sense", "filter"], p = 1.0 }]
"""

# Tasks of three events and of one (padding after the short task's end), an event twice in one
# task, and a rho that is not 1.
UNEVEN = """
[machine]
name = "uneven"
rho = 0.5
states = ["s"]

[events.a]
description = "twice in the long task"
[events.a.algorithms.a1]
cost = 0.4
reliability = [0.9]
[events.a.algorithms.a2]
cost = 0.1
reliability = [0.6]

[events.b]
description = "the short task"
[events.b.algorithms.b1]
cost = 0.2
reliability = [0.7]
[events.b.algorithms.b2]
cost = 0.0
reliability = [0.5]
[events.b.algorithms.b3]
cost = 0.3
reliability = [0.8]

[events.c]
description = "between the two a"
[events.c.algorithms.c1]
cost = 0.0
reliability = [0.95]

[grammar]
start = "S"
productions = [
  { lhs = "S", rhs = ["a", "T"], p = 0.5 },
  { lhs = "S", rhs = ["b"], p = 0.5 },
  { lhs = "T", rhs = ["c", "a"], p = 1.0 },
]
"""


def _protocols(learner: Learner, truth: np.ndarray, iterations: int, seed: int, shared: bool):
    """``iterations`` table iterations of ``learner``: on the experiments' draws, or (``shared``)
    on a comparison's environment uniforms; each iteration's tasks, slots and new counts."""
    rng, environment = np.random.default_rng(seed), np.random.default_rng(seed + 1)
    h = learner.hierarchy
    for _ in range(iterations):
        before = learner.observations.copy()
        uniforms = environment.random((h.length, learner.runs)) if shared else None
        tasks, slots = learner.step_table(0, truth, rng, uniforms)
        yield tasks, slots, learner.observations - before


@pytest.mark.parametrize("shared", [False, True], ids=["draws", "uniforms"])
@pytest.mark.parametrize("scheme", ["fu", "pursuit", "thompson", "klucb", "escb"])
def test_after_a_deciding_source_the_choice_selects_the_automaton_that_learns(
    scheme: str, shared: bool
) -> None:
    """An occurrence whose automaton depends on an earlier choice, through the learner: the
    filter after sensor A is learned by ``filter [afterA]`` only, after B by ``filter [afterB]``,
    each from the outcomes of its own context (all failures, all successes)."""
    machine = parse_machine(DECIDING)
    learner = Learner(machine, 30, scheme=parse_scheme(scheme))
    h = learner.hierarchy
    assert h.deciding.any()  # the sensor decides which filter automaton serves position 1
    index = {a.label: i for i, a in enumerate(h.automata)}
    after = {0: index["filter [afterA]"], 1: index["filter [afterB]"]}
    truth = h.truth(conditional_reliabilities(machine, 0))
    expected = np.zeros_like(learner.observations)
    for tasks, slots, new in _protocols(learner, truth, 40, 5, shared):
        assert (tasks == 0).all() and (slots >= 0).all()
        runs = np.arange(learner.runs)
        expected[0, index["sense"], slots[0], runs] += 1
        expected[0, [after[s] for s in slots[0]], slots[1], runs] += 1
        assert new.sum(axis=(0, 1, 2)).tolist() == [2.0] * learner.runs
    np.testing.assert_array_equal(learner.observations, expected)
    estimate = learner.scheme.estimate()[0]
    for automaton, value in ((after[0], 0.0), (after[1], 1.0)):
        seen = learner.observations[0, automaton] > 0
        assert seen.any()
        learned = estimate[automaton][seen]
        if scheme in ("fu", "pursuit"):
            assert (learned == value).all()  # the recursive mean of all-equal outcomes
        else:
            assert ((learned < 0.5) if value == 0.0 else (learned > 0.5)).all()


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "numpy"])
@pytest.mark.parametrize("keying", ["event", "task", "context"])
def test_each_occurrence_is_learned_by_its_keys_automaton_and_nothing_after_the_end(
    keying: str, compiled: bool
) -> None:
    """Task keying (and the others) beyond the labels: every iteration, each position of the
    run's task adds one observation to the automaton of its key (the event's, or the (task,
    event) pair's), nothing past the task's end (slots -1 there, the short task padded), and a
    run of the short task never touches the long task's automata."""
    if compiled:
        pytest.importorskip("numba")
    machine = parse_machine(UNEVEN)
    learner = Learner(machine, 25, scheme=Fu(), keying=keying, compiled=compiled)
    assert (learner._kernel is not None) == compiled
    h = learner.hierarchy
    index = {a.label: i for i, a in enumerate(h.automata)}
    strings = [str(t) for t in h.tasks]
    assert sorted(strings) == ["a c a", "b"] and h.length == 3
    truth = h.truth(conditional_reliabilities(machine, 0))
    lengths = set()
    for tasks, slots, new in _protocols(learner, truth, 60, 9, shared=False):
        for run, task in enumerate(tasks):
            events = h.tasks[task].events
            lengths.add(len(events))
            assert (slots[len(events) :, run] == -1).all() and (
                slots[: len(events), run] >= 0
            ).all()
            expected = np.zeros(new.shape[1:3])
            for position, event in enumerate(events):
                label = f"{event} @ {strings[task]}" if keying == "task" else event
                expected[index[label], slots[position, run]] += 1
            np.testing.assert_array_equal(new[0, :, :, run], expected)
    assert lengths == {1, 3}
    if keying == "task":
        assert sorted(index) == ["a @ a c a", "b @ b", "c @ a c a"]


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "numpy"])
@pytest.mark.parametrize("propagation", ["best", "expected"])
def test_the_learned_costs_follow_the_propagation_rule_and_rho(
    propagation: str, compiled: bool
) -> None:
    """After learning, each production's estimated J is its best task's ``1 - R + rho C`` with
    each occurrence's R and C its automaton's least-J algorithm's ("best") or the probability-
    weighted means ("expected"), rho = 0.5; each algorithm's recorded J is ``1 - R + rho C``."""
    if compiled:
        pytest.importorskip("numba")
    machine = parse_machine(UNEVEN)
    learner = Learner(machine, 20, propagation=propagation, compiled=compiled)
    h = learner.hierarchy
    truth = h.truth(conditional_reliabilities(machine, 0))
    for _ in _protocols(learner, truth, 30, 2, shared=False):
        pass
    scheme = learner.scheme
    p, r = scheme.probability()[0], scheme.estimate()[0]
    index = {a.label: i for i, a in enumerate(h.automata)}
    for run in range(learner.runs):
        occurrence = {}
        for event in ("a", "b", "c"):
            k = index[event]
            size = h.sizes[k]
            costs = 0.5 * h.cost[k, :size]
            values = r[k, :size, run]
            if propagation == "expected":
                weight = p[k, :size, run]
                occurrence[event] = (weight @ values, weight @ costs)
            else:
                best = int(np.argmin(1.0 - values + costs))
                occurrence[event] = (values[best], costs[best])
        (ra, ca), (rb, cb), (rc, cc) = occurrence["a"], occurrence["b"], occurrence["c"]
        long_task = 1.0 - ra * rc * ra + (2 * ca + cc)
        short_task = 1.0 - rb + cb
        production = scheme.production_cost()[0, h.production_set, h.production_slot, run]
        np.testing.assert_allclose(production, [long_task, short_task, long_task], atol=1e-12)
    recorded = learner.snapshot()[1, 0]  # J [alternative, run]
    automaton, slot = h.flat_index()
    np.testing.assert_allclose(
        recorded[: len(automaton)],
        1.0 - r[automaton, slot] + 0.5 * h.cost[automaton, slot][:, None],
        atol=1e-12,
    )


@pytest.mark.parametrize("observed", [False, True])
def test_a_prior_starts_each_automaton_at_the_mean_of_the_values_it_pools(observed: bool) -> None:
    """e2 [stereo] pools the context values M0 and M1: its prior is the mean of their
    reliabilities and of their strengths, per state (the set of each state when observed, the
    ``prior_state``'s otherwise); keys the belief leaves out get none."""
    machine = load_machine("grab-strut-drake-table")
    belief = PriorBelief(
        reliability={
            ("e2", "MSD4", 0, "M0"): 0.9,
            ("e2", "MSD4", 0, "M1"): 0.5,
            ("e2", "MSD4", 1, "M0"): 0.3,
            ("e2", "MSD4", 0, "prior"): 0.2,
            ("e1", "PI", 1, ""): 0.6,
        },
        strength={
            ("e2", "MSD4", 0, "M0"): 10.0,
            ("e2", "MSD4", 0, "M1"): 30.0,
            ("e2", "MSD4", 1, "M0"): 4.0,
            ("e2", "MSD4", 0, "prior"): 7.0,
            ("e1", "PI", 1, ""): 5.0,
        },
    )
    learner = Learner(machine, 3, observed=observed, prior=belief, prior_state=1)
    h, scheme = learner.hierarchy, learner.scheme
    index = {a.label: i for i, a in enumerate(h.automata)}
    msd4 = machine.event("e2").algorithm_index("MSD4")
    pi = machine.event("e1").algorithm_index("PI")
    estimate, weight = scheme.estimate(), scheme._weight
    expected = {  # set -> (e2 [stereo] MSD4, e2 [prior] MSD4, e1 PI): (mean, strength)
        0: ((0.7, 20.0), (0.2, 7.0), (0.0, 0.0)),
        1: ((0.3, 4.0), (0.0, 0.0), (0.6, 5.0)),
    }
    sets = {0: 0, 1: 1} if observed else {0: 1}
    for q, state in sets.items():
        for (k, j), (mean, strength) in zip(
            [(index["e2 [stereo]"], msd4), (index["e2 [prior]"], msd4), (index["e1"], pi)],
            expected[state],
            strict=True,
        ):
            np.testing.assert_allclose(estimate[q, k, j], mean, atol=1e-12)
            np.testing.assert_allclose(weight[q, k, j], strength, atol=1e-12)
    others = np.ones(estimate.shape, dtype=bool)
    others[:, [index["e2 [stereo]"], index["e2 [prior]"]], msd4] = False
    others[:, index["e1"], pi] = False
    assert (estimate[others] == 0.0).all() and (weight[others] == 0.0).all()


@pytest.mark.parametrize("scheme", ["fu", "thompson", "klucb"])
def test_an_environment_executes_each_runs_task_in_order_and_nothing_after_its_end(
    scheme: str,
) -> None:
    """Through ``step_environment``: every run executes its task's events in order with the slots
    returned (-1 after the end), a posterior scheme the algorithms its plan chose, the scheme is
    told at each position which runs' tasks go on, and each execution is observed once by the
    automaton of its event. One generator a run: one too many or too few is refused."""
    machine = parse_machine(UNEVEN)
    learner = Learner(machine, 6, scheme=parse_scheme(scheme))
    h, chosen = learner.hierarchy, learner.scheme
    planned: list[np.ndarray] = []
    if not chosen.probabilistic:
        plan = chosen.plan

        def spy(q, rng, uniform=None):
            tasks = plan(q, rng, uniform)
            planned.append(chosen._planned.copy())
            return tasks

        chosen.plan = spy  # type: ignore[method-assign]
    told: list[np.ndarray] = []
    choose = chosen.choose

    def listen(q, position, automaton, alive, rng, uniform=None):
        told.append(np.array(alive))
        return choose(q, position, automaton, alive, rng, uniform)

    chosen.choose = listen  # type: ignore[method-assign]
    environment = TableEnvironment(machine)
    rngs = [np.random.default_rng(s) for s in range(learner.runs)]
    index = {a.label: i for i, a in enumerate(h.automata)}
    for _ in range(15):
        before = learner.observations.copy()
        told.clear()
        tasks, slots, executions = learner.step_environment(0, environment, rngs)
        lengths = np.array([len(h.tasks[task].events) for task in tasks])
        assert len(told) == lengths.max()
        for position, alive in enumerate(told):
            np.testing.assert_array_equal(alive, position < lengths)
        new = learner.observations - before
        assert len(executions) == int(new.sum())
        for run, task in enumerate(tasks):
            events = h.tasks[task].events
            assert (slots[len(events) :, run] == -1).all()
            mine = [(x.event, x.algorithm) for x in executions if x.run == run]
            names = [machine.event(e).algorithms[slots[p, run]].name for p, e in enumerate(events)]
            assert mine == list(zip(events, names, strict=True))
            if planned:
                assert (slots[: len(events), run] == planned[-1][: len(events), run]).all()
            expected = np.zeros(new.shape[1:3])
            for position, event in enumerate(events):
                expected[index[event], slots[position, run]] += 1
            np.testing.assert_array_equal(new[0, :, :, run], expected)
    for wrong in ([*rngs, np.random.default_rng(99)], rngs[:-1]):
        with pytest.raises(ValueError, match="zip"):
            learner.step_environment(0, environment, wrong)


def test_the_recorded_j_of_a_deciding_algorithm_is_the_best_design_through_it() -> None:
    """The snapshot's J of the sensor's algorithms (a deciding automaton) is the least estimated
    J of the designs through each (the scheme's alternative cost); of the filter's, their own."""
    machine = parse_machine(DECIDING)
    learner = Learner(machine, 8, scheme=Fu())
    h = learner.hierarchy
    truth = h.truth(conditional_reliabilities(machine, 0))
    for _ in _protocols(learner, truth, 20, 4, shared=False):
        pass
    recorded = learner.snapshot()[1, 0]  # [alternative, run]
    through = learner.scheme.alternative_cost()[0, 0]  # the sensor: [slot, run]
    np.testing.assert_array_equal(recorded[:2], through[:2])
    r = learner.scheme.estimate()[0]
    automaton, slot = h.flat_index()
    own = 1.0 + h.weighted_cost[automaton, slot][:, None] - r[automaton, slot]
    np.testing.assert_allclose(recorded[2 : len(automaton)], own[2:], atol=1e-12)
    assert np.isfinite(recorded).all()

"""The learner: convergence on the paper's machine, agreement with the plain reference loop, the
compiled iteration equal to the numpy one."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from im_drake.design import conditional_reliabilities, optimal_design
from im_drake.environment import Outcome, TableEnvironment
from im_drake.experiment import ExperimentSettings, Schedule, alternatives, run_experiment
from im_drake.learner import Footprint, Learner, PriorBelief
from im_drake.machine import Machine
from im_drake.machine_file import load_machine, parse_machine
from im_drake.schemes import Fu, parse_scheme
from tests.reference import ReferenceHLSA
from tests.strategies import context_machines, machines

MACHINE = load_machine()
ALTERNATIVES = alternatives(MACHINE)
PINNED = {
    "e3/M0": 0.7348332759192954,
    "e2/MSD4": 0.3063934305086658,
    "S/S -> e0 A": 0.507765293383271,
}
"""Final mean probabilities of the paper's experiment at seed 0 (``im-drake reproduce``: its
curves.csv, md5 25a2e65c9f46448419a209c743f1946e, was the same before and after the engines
became one)."""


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


def reference_curves(settings: ExperimentSettings, seed: int) -> np.ndarray:
    """Mean probabilities ``[iteration, alternative]`` of the plain loop, over its runs."""
    totals = np.zeros((settings.iterations, len(ALTERNATIVES)))
    squares = np.zeros_like(totals)
    grammar = MACHINE.grammar
    for run in range(settings.runs):
        machine = ReferenceHLSA(MACHINE, settings, seed + run)
        for t in range(settings.iterations):
            machine.step(settings.schedule.state_at(t + 1))
            automata = machine.sets[0]
            values = [p for e in MACHINE.events for p in automata.events[e.id].probabilities]
            for production in grammar.productions:
                members = grammar.conflict_set(production.lhs)
                index = members.index(grammar.productions.index(production))
                values.append(automata.conflict_sets[production.lhs].probabilities[index])
            totals[t] += values
            squares[t] += np.square(values)
    mean = totals / settings.runs
    se = np.sqrt(np.maximum(squares / settings.runs - mean**2, 0) / (settings.runs - 1))
    return np.stack([mean, se])


@pytest.mark.slow
def test_vectorised_engine_agrees_with_the_plain_reference_loop() -> None:
    settings = ExperimentSettings(
        runs=150, iterations=160, schedule=Schedule.switch(0, 1, at=80), forgetting=0.9, seed=5
    )
    vectorised = run_experiment(MACHINE, settings)
    reference_mean, reference_se = reference_curves(settings, seed=1000)
    for t in (40, 80, 159):
        mean, se = vectorised.mean[t, 0, 0], vectorised.se[t, 0, 0]
        tolerance = 4.5 * np.sqrt(se**2 + reference_se[t] ** 2) + 1e-9
        assert np.all(np.abs(mean - reference_mean[t]) <= tolerance), t


class FlakyTable(TableEnvironment):
    """The table environment whose M1 raises (a simulation fault) every time."""

    def execute(self, state, event, algorithm, context):
        if algorithm == "M1":
            raise RuntimeError("solver failed")
        return super().execute(state, event, algorithm, context)


@pytest.mark.slow
def test_episode_path_agrees_with_the_vectorised_path() -> None:
    settings = ExperimentSettings(runs=120, iterations=100, forgetting=0.95, seed=8)
    vectorised = run_experiment(MACHINE, settings)
    episodes = run_experiment(MACHINE, settings, TableEnvironment)
    mean_a, se_a = vectorised.mean[-1], vectorised.se[-1]
    mean_b, se_b = episodes.mean[-1], episodes.se[-1]
    tolerance = 4.5 * np.sqrt(se_a**2 + se_b**2) + 1e-9
    assert np.all(np.abs(mean_a - mean_b) <= tolerance)
    assert len(episodes.executions) == sum(
        int(n) for n in episodes.observations.sum(axis=1).ravel()
    )


def test_a_fault_inside_a_primitive_is_its_failure_and_the_run_goes_on() -> None:
    settings = ExperimentSettings(runs=2, iterations=60, seed=2)
    result = run_experiment(MACHINE, settings, FlakyTable)
    faults = [e for _, _, _, e in result.executions if e.outcome.fault]
    assert faults and all(e.algorithm == "M1" and not e.outcome.success for e in faults)
    assert all("solver failed" in e.outcome.fault for e in faults)
    m1 = next(i for i, a in enumerate(ALTERNATIVES) if a.name == "M1")
    assert (result.reliability[0, m1] == 0).all()
    assert result.mean.shape[0] == 60


def test_same_seed_same_numbers_other_seed_other_numbers() -> None:
    settings = ExperimentSettings(runs=20, iterations=50, seed=3)
    first = run_experiment(MACHINE, settings)
    again = run_experiment(MACHINE, settings)
    other = run_experiment(MACHINE, ExperimentSettings(runs=20, iterations=50, seed=4))
    np.testing.assert_array_equal(first.mean, again.mean)
    assert not np.array_equal(first.mean, other.mean)


def test_episode_runs_do_not_depend_on_the_number_of_workers() -> None:
    settings = ExperimentSettings(runs=4, iterations=30, seed=6)
    serial = run_experiment(MACHINE, settings, TableEnvironment, workers=1)
    parallel = run_experiment(MACHINE, settings, TableEnvironment, workers=2)
    np.testing.assert_array_equal(serial.mean, parallel.mean)
    np.testing.assert_array_equal(serial.reliability, parallel.reliability)


def test_a_custom_environment_gets_each_episode_in_task_order() -> None:
    seen: list[list[str]] = []

    class Recording(TableEnvironment):
        def start_episode(self, state, task, rng):
            seen.append([])
            return super().start_episode(state, task, rng)

        def execute(self, state, event, algorithm, context):
            seen[-1].append(event)
            return Outcome(success=True)

    run_experiment(MACHINE, ExperimentSettings(runs=1, iterations=5), Recording)
    tasks = {tuple(t.events) for t in MACHINE.grammar.tasks()}
    assert len(seen) == 5 and all(tuple(events) in tasks for events in seen)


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


def learned_pair(
    machine: Machine, runs: int, iterations: int, scheme: str, **options
) -> tuple[Learner, Learner, list, list]:
    """The same learner compiled and not, stepped on the same generator seeds (the experiments'
    draws), states alternating; their tasks and slots per iteration."""
    compiled = Learner(machine, runs, scheme=parse_scheme(scheme), **options)
    plain = Learner(machine, runs, scheme=parse_scheme(scheme), compiled=False, **options)
    states = len(machine.states)
    truth = np.stack(
        [compiled.hierarchy.truth(conditional_reliabilities(machine, s)) for s in range(states)]
    )
    records = []
    for learner in (compiled, plain):
        rng = np.random.default_rng(7)
        steps = []
        for t in range(iterations):
            state = (t * states) // iterations
            steps.append(learner.step_table(state, truth[state], rng))
        records.append(steps)
    return compiled, plain, records[0], records[1]


def assert_same_machines(compiled: Learner, plain: Learner, first: list, second: list) -> None:
    assert compiled._kernel is not None and plain._kernel is None
    for (tasks_a, slots_a), (tasks_b, slots_b) in zip(first, second, strict=True):
        np.testing.assert_array_equal(tasks_a, tasks_b)
        np.testing.assert_array_equal(slots_a, slots_b)
    np.testing.assert_array_equal(compiled.observations, plain.observations)
    a, b = compiled.scheme, plain.scheme
    np.testing.assert_array_equal(a._updates, b._updates)
    np.testing.assert_array_equal(a._conflict_updates, b._conflict_updates)
    for x, y in zip(compiled.state_arrays(), plain.state_arrays(), strict=True):
        np.testing.assert_array_equal(x, y)  # the same expressions in the same order


@pytest.mark.parametrize(
    ("scheme", "observed", "propagation", "keying", "forgetting"),
    [
        ("fu", False, "best", "event", 0.95),
        ("fu", True, "best", "event", 1.0),
        ("fu", True, "expected", "event", 0.9),
        ("fu", False, "best", "task", 1.0),
        ("fu", True, "expected", "task", 0.95),
        ("pursuit:gain=0.1", False, "best", "event", 0.9),
    ],
)
def test_compiled_iteration_is_the_numpy_iteration(
    scheme: str, observed: bool, propagation: str, keying: str, forgetting: float
) -> None:
    """The numba kernel and the numpy iteration, on the same draws, give the same machines."""
    pytest.importorskip("numba")
    assert_same_machines(
        *learned_pair(
            MACHINE,
            40,
            300,
            scheme,
            observed=observed,
            propagation=propagation,
            keying=keying,
            forgetting=forgetting,
        )
    )


def test_without_numba_the_numpy_iteration_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    """im_drake needs only numpy: with numba absent the learner runs its numpy iteration, and the
    experiment's numbers are the same."""
    import im_drake.accelerated

    settings = ExperimentSettings(runs=5, iterations=50, seed=3)
    with_numba = run_experiment(MACHINE, settings).mean
    monkeypatch.setattr(im_drake.accelerated, "numba", None)
    assert settings.make_learner(MACHINE, 5)._kernel is None
    np.testing.assert_array_equal(run_experiment(MACHINE, settings).mean, with_numba)


def test_the_paper_experiment_keeps_its_numbers() -> None:
    """The paper's experiment at seed 0: these mean probabilities are the ones the engine gave
    before Fu became one scheme of the one learner (a pin of the reproduction)."""
    result = run_experiment(MACHINE, ExperimentSettings.paper(seed=0))
    names = [f"{a.decision}/{a.name}" for a in result.alternatives]
    final = dict(zip(names, result.mean[-1, 0, 0], strict=True))
    assert final["e3/M0"] == pytest.approx(PINNED["e3/M0"], abs=1e-12)
    assert final["e2/MSD4"] == pytest.approx(PINNED["e2/MSD4"], abs=1e-12)
    assert final["S/S -> e0 A"] == pytest.approx(PINNED["S/S -> e0 A"], abs=1e-12)


@settings(
    max_examples=15, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(
    machine=machines() | context_machines(),
    observed=st.booleans(),
    propagation=st.sampled_from(["best", "expected"]),
    keying=st.sampled_from(["event", "task", "context"]),
    scheme=st.sampled_from(["fu", "pursuit"]),
)
def test_compiled_iteration_is_the_numpy_iteration_on_random_machines(
    machine, observed: bool, propagation: str, keying: str, scheme: str
) -> None:
    """Any grammar and event layout (repeated events, one-algorithm events, one state, any rho,
    contexts that change only the truth, and contexts whose source decides a later automaton)."""
    pytest.importorskip("numba")
    assert_same_machines(
        *learned_pair(
            machine,
            6,
            40,
            scheme,
            observed=observed,
            propagation=propagation,
            keying=keying,
            forgetting=0.9,
        )
    )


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
    returned (-1 after the end), a posterior scheme the algorithms its plan chose, and each
    execution is observed once by the automaton of its event."""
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
    environment = TableEnvironment(machine)
    rngs = [np.random.default_rng(s) for s in range(learner.runs)]
    index = {a.label: i for i, a in enumerate(h.automata)}
    for _ in range(15):
        before = learner.observations.copy()
        tasks, slots, executions = learner.step_environment(0, environment, rngs)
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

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
from im_drake.learner import Footprint, Learner
from im_drake.machine import Machine
from im_drake.machine_file import load_machine
from im_drake.schemes import parse_scheme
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

"""Experiments (im_drake.experiment): the settings refuse what the CLI refuses, schedules, the same
numbers for the same seed and for any number of workers, the episode path against the vectorised one
and the plain reference loop, a fault inside a primitive, the standard errors, and the paper's
experiment pinned."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from im_drake.environment import Outcome, TableEnvironment
from im_drake.experiment import ExperimentSettings, Schedule, alternatives, run_experiment
from im_drake.machine import MachineError
from im_drake.machine_file import load_machine, parse_machine
from tests.im_drake.commands import machine_text
from tests.reference import ReferenceHLSA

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


def test_a_schedule_state_beyond_the_machine_is_refused_before_learning() -> None:

    machine = parse_machine(machine_text())
    settings = ExperimentSettings(runs=1, iterations=4, schedule=Schedule.switch(0, 2, at=2))
    with pytest.raises(MachineError, match="unknown environment state 2"):
        run_experiment(machine, settings)


def test_experiment_standard_errors_match_the_runs_they_summarise() -> None:
    """result.se, from sums and sums of squares over runs, equals the sample standard deviation
    (ddof 1) over root n of the kept trajectories; one run has none (nan)."""
    machine = load_machine()
    settings = ExperimentSettings(runs=7, iterations=5, seed=3)
    result = run_experiment(machine, settings, keep_trajectories=True)
    runs = result.trajectories
    np.testing.assert_allclose(result.mean, runs.mean(axis=-1), atol=1e-12)
    expected = runs.std(axis=-1, ddof=1) / math.sqrt(7)
    np.testing.assert_allclose(result.se, expected, atol=1e-9)
    assert result.se.max() > 0.0
    one = run_experiment(machine, ExperimentSettings(runs=1, iterations=2))
    assert np.isnan(one.se).all()


@pytest.mark.parametrize(
    ("arguments", "fragment"),
    [
        ({"runs": 2.5}, "runs must be a whole number >= 1, got 2.5"),
        ({"runs": True}, "runs must be a whole number >= 1, got True"),
        ({"iterations": 0}, "iterations must be a whole number >= 1, got 0"),
        ({"iterations": "10"}, "iterations must be a whole number >= 1, got '10'"),
        ({"seed": -1}, "seed must be a whole number >= 0, got -1"),
        ({"seed": 1.5}, "seed must be a whole number >= 0, got 1.5"),
        ({"forgetting": math.nan}, "forgetting factor must be in (0, 1], got nan"),
        ({"forgetting": 0.0}, "forgetting factor must be in (0, 1], got 0.0"),
        (
            {"iterations": 10, "schedule": Schedule.switch(0, 1, at=20)},
            "schedule: the state changes at iteration 21, after the last of 10 iterations",
        ),
        (
            {"iterations": 10, "schedule": Schedule.switch(0, 1, at=10)},
            "schedule: the state changes at iteration 11, after the last of 10 iterations",
        ),
    ],
)
def test_experiment_settings_refuse_what_the_cli_refuses(arguments: dict, fragment: str) -> None:
    with pytest.raises(ValueError) as raised:
        ExperimentSettings(**arguments)
    assert fragment in str(raised.value)


def test_experiment_settings_accept_what_the_cli_accepts() -> None:
    settings = ExperimentSettings(runs=1, iterations=10, schedule=Schedule.switch(0, 1, at=9))
    assert settings.schedule.states(10).tolist() == [0] * 9 + [1]
    assert ExperimentSettings.paper(runs=1, iterations=2).iterations == 2


@pytest.mark.parametrize(
    ("arguments", "fragment"),
    [((0, 1, 0), "the switch iteration must be >= 1, got 0"), ((0, 1, 2.5), "got 2.5")],
)
def test_a_switch_at_a_non_iteration_is_refused(arguments: tuple, fragment: str) -> None:
    with pytest.raises(ValueError, match=re.escape(fragment)):
        Schedule.switch(*arguments)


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


def test_the_paper_experiment_keeps_its_numbers() -> None:
    """The paper's experiment at seed 0: these mean probabilities are the ones the engine gave
    before Fu became one scheme of the one learner (a pin of the reproduction)."""
    result = run_experiment(MACHINE, ExperimentSettings.paper(seed=0))
    names = [f"{a.decision}/{a.name}" for a in result.alternatives]
    final = dict(zip(names, result.mean[-1, 0, 0], strict=True))
    assert final["e3/M0"] == pytest.approx(PINNED["e3/M0"], abs=1e-12)
    assert final["e2/MSD4"] == pytest.approx(PINNED["e2/MSD4"], abs=1e-12)
    assert final["S/S -> e0 A"] == pytest.approx(PINNED["S/S -> e0 A"], abs=1e-12)

"""Convergence (analysis.convergence): the learned argmin against the off-line optimum, run by
run."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.convergence import Convergence, convergence, near_optimal
from im_drake.design import enumerate_designs, optimal_design
from im_drake.experiment import ExperimentSettings, Schedule, run_experiment
from im_drake.machine_file import load_machine

MACHINE = load_machine()


@pytest.mark.parametrize("coordination", ["event", "task"])
def test_most_runs_settle_on_the_optimum_in_a_stationary_state(coordination: str) -> None:
    settings = ExperimentSettings(
        runs=30,
        iterations=1500,
        schedule=Schedule.constant(0),
        observed=True,
        coordination=coordination,
        seed=21,
    )
    result = run_experiment(MACHINE, settings, keep_trajectories=True)
    report = convergence(result, 0, optimal_design(MACHINE, 0))
    assert report.fraction[0] <= 0.2  # after one task few runs have seen every optimal choice
    assert report.final_fraction >= 0.5
    assert report.fraction[-200:].mean() > report.fraction[:100].mean()
    assert report.settled_fraction() >= 0.4
    assert (report.fraction == report.matches.mean(axis=1)).all()
    for run, settled in enumerate(report.settled_from):
        matches = report.matches[:, run]
        if settled is None:  # not at the optimum at the end
            assert not matches[-1]
        else:  # at the optimum from iteration `settled` on, and not just before it
            assert matches[settled - 1 :].all()
            assert settled == 1 or not matches[settled - 2]
    assert report.settled_fraction() == report.final_fraction


def test_needs_trajectories() -> None:
    result = run_experiment(MACHINE, ExperimentSettings(runs=2, iterations=5))
    with pytest.raises(ValueError, match="keep_trajectories"):
        convergence(result, 0, optimal_design(MACHINE, 0))


def test_a_set_of_designs_matches_where_any_of_them_does() -> None:
    settings = ExperimentSettings(
        runs=12, iterations=600, schedule=Schedule.constant(0), observed=True, seed=4
    )
    result = run_experiment(MACHINE, settings, keep_trajectories=True)
    designs = sorted(enumerate_designs(MACHINE, 0), key=lambda d: d.objective)
    best, second = designs[0], designs[1]
    alone = [convergence(result, 0, design).fraction for design in (best, second)]
    both = convergence(result, 0, [best, second]).fraction
    assert (both >= alone[0]).all() and (both >= alone[1]).all()
    assert (both <= alone[0] + alone[1] + 1e-12).all()
    assert (convergence(result, 0, best).fraction == alone[0]).all()
    assert near_optimal(designs, 0.0) == [best]
    assert near_optimal(designs, second.objective - best.objective) == [best, second]
    with pytest.raises(ValueError, match="tolerance"):
        near_optimal(designs, -0.1)


def test_settling_is_said_in_words() -> None:
    matches = np.array([[False, False, False], [False, True, False], [False, True, True]])
    settled = Convergence(matches, matches.mean(axis=1), (None, 2, 3))
    assert settled.settling() == "0.67 settled, from iteration 2.5 (median)"
    none = Convergence(np.zeros((2, 2), bool), np.zeros(2), (None, None))
    assert none.settling() == "no run settled"

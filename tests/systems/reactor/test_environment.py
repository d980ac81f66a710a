"""The reactor's environment (systems.reactor.environment): a solver failure is the primitive's
failure and the run goes on, a machine's unknown algorithm is refused, and learn runs the reactor
through the Drake plugin."""

from __future__ import annotations

import json

import cvxpy as cp
import numpy as np
import pytest

from im_drake.machine import MachineError
from im_drake.machine_file import load_machine, shipped_machine_path
from systems.environment import make_drake_environment
from systems.reactor.environment import ReactorEnvironment
from systems.reactor.primitive_specs import CLEAN, trial_setup

pytestmark = pytest.mark.drake


def test_a_solver_failure_is_the_controller_s_failure_and_the_run_goes_on(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    environment = ReactorEnvironment(load_machine("reactor-drake"))

    def fail(*args, **kwargs):
        raise cp.SolverError("the solver gave up")

    context = environment.start_episode(CLEAN, None, np.random.default_rng(0))
    for event, algorithm in trial_setup("regulate", "KF"):
        environment.execute(CLEAN, event, algorithm, context)
    station = context.station
    monkeypatch.setattr(station.mpc.qp, "solve", fail)
    outcome = environment.execute(CLEAN, "regulate", "MPC", context)
    assert not outcome.success and "QP solver failed" in outcome.fault
    later = environment.execute(CLEAN, "regulate", "LQR", context)
    assert not later.success and later.fault.startswith("the episode's world is broken")
    monkeypatch.undo()
    fresh = environment.start_episode(CLEAN, None, np.random.default_rng(0))
    for event, algorithm in trial_setup("regulate", "KF"):
        environment.execute(CLEAN, event, algorithm, fresh)
    assert environment.execute(CLEAN, "regulate", "LQR", fresh).fault is None


def test_a_machine_with_an_unknown_reactor_algorithm_is_refused(tmp_path) -> None:
    source = shipped_machine_path("reactor-drake").read_text(encoding="utf-8")
    path = tmp_path / "m.toml"
    path.write_text(source.replace("algorithms.LQR]", "algorithms.H-infinity]"))
    with pytest.raises(MachineError, match=r"\[events.regulate.algorithms.H-infinity\] has no"):
        make_drake_environment(load_machine(path))


def test_learn_runs_the_reactor_through_the_drake_plugin(tmp_path, capsys) -> None:
    """``im-drake learn reactor-drake --env drake`` (and with a reactor scenario file): the same
    entry point as Grab-Strut's, the reactor's station picked by the machine."""
    from im_drake.cli import main

    scenario = tmp_path / "loose.toml"
    scenario.write_text("[regulate]\ntolerance = 2.0\n")
    for extra in ([], ["--scenario", str(scenario)]):
        out = tmp_path / f"learn{len(extra)}"
        argv = ["learn", "reactor-drake", "--env", "drake", "--runs", "1", "--iterations", "3"]
        assert main([*argv, "--out", str(out), "--no-progress", *extra]) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert {row["event"] for row in summary["learned_reliability"]["shared"]} >= {"estimate"}
    assert "against the drake environment" in capsys.readouterr().out

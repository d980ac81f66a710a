"""The Drake environment (systems.grab_strut.environment): machine checks, world state flowing
through an episode, IK failure as e4's failure, and a short Drake-in-the-loop learning run end to
end."""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from im_drake.checkpoint import Checkpoint
from im_drake.cli import main
from im_drake.machine import MachineError
from im_drake.machine_file import load_machine, parse_machine
from systems.grab_strut.environment import DrakeEnvironment
from systems.grab_strut.scene import StrutPose
from tests.im_drake.commands import assert_one_line_error, learn, run, strict_loads

pytestmark = pytest.mark.drake

MACHINE = load_machine("grab-strut-drake")
TASKS = {str(t): t for t in MACHINE.grammar.tasks()}


@pytest.fixture(scope="module")
def environment() -> DrakeEnvironment:
    return DrakeEnvironment(MACHINE)


def test_machines_without_a_drake_primitive_are_rejected() -> None:
    text = (
        '[machine]\nname = "x"\nrho = 1.0\nstates = ["on", "off"]\n'
        "[events.e9.algorithms.A]\ncost = 0.1\n"
        '[grammar]\nstart = "S"\nproductions = [{ lhs = "S", rhs = ["e9"], p = 1.0 }]\n'
    )
    with pytest.raises(MachineError, match="event 'e9' has no Drake primitive"):
        DrakeEnvironment(parse_machine(text))
    renamed = text.replace("e9", "e1").replace("algorithms.A", "algorithms.PID")
    with pytest.raises(MachineError, match=r"\[events\.e1\.algorithms\.PID\] has no Drake"):
        DrakeEnvironment(parse_machine(renamed))


def test_the_grasp_acts_on_the_pose_the_localisation_produced(environment) -> None:
    rng = np.random.default_rng(4)
    task = TASKS["e3 e4 e1 e2 e4 e1"]
    context = environment.start_episode(0, task, rng)
    assert context.believed == context.prior
    located = environment.execute(0, "e3", "M1", context)
    assert context.source == "M1" and context.believed != context.prior
    assert located.error is not None
    planned = environment.execute(0, "e4", "Paul", context)
    moved = environment.execute(0, "e1", "PI", context)
    assert planned.success and moved.success and moved.error < 0.019
    grasped = environment.execute(0, "e2", "MSD4", context)
    truth = context.episode.strut_pose
    believed_error = np.hypot(context.believed.x - truth.x, context.believed.y - truth.y)
    assert grasped.details["source"] == "M1"
    assert grasped.details["pose_error"] == pytest.approx(believed_error)
    assert grasped.details["pose_error"] < 0.003  # stereo: millimetres, not the prior's 5 mm
    lifted = environment.execute(0, "e4", "Paul", context)
    assert lifted.success
    assert context.plan.goal[2, 3] > context.plan.palm_samples[0][2, 3] + 0.09
    assert [event for event, _, _ in context.trace] == ["e3", "e4", "e1", "e2", "e4"]


def test_an_unreachable_target_is_e4s_failure_and_e1_then_fails(environment) -> None:
    rng = np.random.default_rng(5)
    context = environment.start_episode(0, TASKS["e0 e4 e1 e2 e4 e1"], rng)
    environment.execute(0, "e0", "rough-prior", context)
    context.believed = replace(context.believed, x=3.0)  # 3 m away: out of the arm's reach
    planned = environment.execute(0, "e4", "Paul", context)
    assert not planned.success and planned.fault.startswith("IK")
    moved = environment.execute(0, "e1", "PI", context)
    assert not moved.success and moved.fault.startswith("no plan")


def test_e1_without_a_plan_fails(environment) -> None:
    context = environment.start_episode(0, TASKS["e0 e4 e1 e5 e4 e1"], np.random.default_rng(6))
    outcome = environment.execute(0, "e1", "PD", context)
    assert not outcome.success and "no plan" in outcome.fault
    assert isinstance(context.prior, StrutPose)


def test_drake_in_the_loop_learning_end_to_end(tmp_path, capsys) -> None:
    out = tmp_path / "drake"
    code = main(
        [
            "learn",
            "grab-strut-drake",
            "--env",
            "drake",
            "--runs",
            "2",
            "--iterations",
            "3",
            "--workers",
            "2",
            "--observed",
            "--seed",
            "7",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["environment"] == "drake" and summary["optimum"] is None
    rows = list(csv.DictReader((out / "curves.csv").open()))
    assert {r["iteration"] for r in rows} == {"1", "2", "3"}
    counts = {
        r["algorithm"]: r["observations"] for r in summary["learned_reliability"]["lights-on"]
    }
    assert counts["Paul"] == 6.0  # two e4 per task, three tasks per run


STIFF = "[station.contact]\nstiffness_range = [1e12, 1e12]\n"
"""A pad stiffness so high that the grasp's error-controlled integrator fails (step below its
minimum): a Drake fault inside e2 and e5."""


def test_a_drake_fault_from_a_scenario_is_the_primitives_failure_and_the_run_goes_on(
    tmp_path: Path, capsys
) -> None:
    scenario = tmp_path / "stiff.toml"
    scenario.write_text(STIFF)
    argv = ["primitive", "e2", "MSD4", "--episodes", "2", "--no-progress"]
    code, stdout, _ = run([*argv, "--scenario", str(scenario)], capsys)
    assert code == 0 and "(0/2 episodes)" in stdout and "faults: 2" in stdout
    code, stdout, _ = run(argv, capsys)
    assert code == 0 and "faults: 0" in stdout  # the default scenario: no fault

    out = tmp_path / "learn"
    argv = learn(Path("grab-strut-drake"), out, "--env", "drake", "--scenario", str(scenario))
    code, _, stderr = run([*argv, "--runs", "1", "--iterations", "2", "--observed"], capsys)
    assert code == 0, stderr
    summary = strict_loads((out / "summary.json").read_text())
    rows = [row for rows in summary["learned_reliability"].values() for row in rows]
    grasps = [r for r in rows if r["event"] in ("e2", "e5") and r["observations"] > 0]
    assert grasps and all(r["estimate"] == 0.0 for r in grasps)
    moves = [r for r in rows if r["event"] == "e4" and r["observations"] > 0]
    assert moves and any(r["estimate"] > 0.0 for r in moves)  # the rest of the task still ran


def test_a_drake_run_is_not_resumed_with_another_scenario(
    tmp_path: Path, capsys, monkeypatch
) -> None:
    scenario = tmp_path / "stiff.toml"
    scenario.write_text(STIFF)
    out = tmp_path / "learn"
    argv = learn(Path("grab-strut-drake"), out, "--env", "drake", "--runs", "1")
    argv += ["--iterations", "1"]
    with monkeypatch.context() as keep:
        keep.setattr(Checkpoint, "remove", lambda self: None)  # as if interrupted at the end
        code, _, stderr = run([*argv, "--scenario", str(scenario)], capsys)
    assert code == 0, stderr
    looser = tmp_path / "looser.toml"
    looser.write_text("[grasp]\neps2 = 1.0\n")
    for other in ([], ["--scenario", str(looser)]):
        code, _, stderr = run([*argv, *other], capsys)
        assert_one_line_error(code, stderr, "holds the checkpoint of another run")
        assert "scenario" in stderr
    code, stdout, _ = run([*argv, "--scenario", str(scenario)], capsys)
    assert code == 0 and "resumed: 1 finished unit(s)" in stdout

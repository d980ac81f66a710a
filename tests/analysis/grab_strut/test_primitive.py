"""Grab-Strut's primitive command (analysis.grab_strut.primitive): the reliability printed with its
interval, bad input refused in one line, a grasp's pose source M0 unless given, the printed
lines."""

from __future__ import annotations

import argparse

import pytest

from analysis.grab_strut.primitive import primitive_case, print_primitive
from analysis.monte_carlo import Proportion
from im_drake.cli import main
from systems.grab_strut.primitives import PrimitiveCase
from tests.im_drake.commands import assert_one_line_error, run

pytestmark = pytest.mark.drake


def test_primitive_prints_the_reliability_with_its_interval(capsys) -> None:
    code = main(["primitive", "e4", "Paul", "--episodes", "3", "--no-progress"])
    out = capsys.readouterr().out
    assert code == 0
    first = out.splitlines()[0]
    assert first.startswith("e4 Paul (lights-on): R = ")
    assert "95% Wilson [" in first and "/3 episodes)" in first


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["e1", "PI", "--pose-source", "M0"], "--pose-source applies to grasps (e2, e5), not e1"),
        (["e1", "PI", "--state", "dusk"], "--state: unknown lights state 'dusk'"),
        (["e2", "MSD4", "--pose-source", "M9"], "--pose-source: unknown pose source 'M9' (prior"),
    ],
)
def test_primitive_rejects_bad_input_in_one_line(arguments: list[str], message: str, capsys):
    code, _, err = run(["primitive", *arguments, "--episodes", "1", "--no-progress"], capsys)
    assert_one_line_error(code, err, message)


def _arguments(event: str, algorithm: str, **given) -> argparse.Namespace:
    """``primitive``'s arguments for ``event algorithm``, the options not given at their default."""
    return argparse.Namespace(
        event=event,
        algorithm=algorithm,
        **{"state": "0", "pose_source": None, "condition": None, **given},
    )


def test_a_grasp_s_pose_source_is_m0_unless_given() -> None:
    assert primitive_case(_arguments("e2", "MSD4")) == PrimitiveCase("e2", "MSD4", 0, "M0")
    assert primitive_case(_arguments("e5", "PI", state="off", pose_source="prior")) == (
        PrimitiveCase("e5", "PI", 1, "prior")
    )
    assert primitive_case(_arguments("e4", "Paul", state="lights-off")) == (
        PrimitiveCase("e4", "Paul", 1, "")
    )
    with pytest.raises(ValueError, match=r"^--condition applies to the reactor"):
        primitive_case(_arguments("e1", "PI", condition="KF"))


def test_the_printed_lines_give_the_estimate_its_interval_and_the_faults(capsys) -> None:
    print_primitive(PrimitiveCase("e2", "MSD4", 1, "M1"), Proportion(7, 10, 0.01234567, faults=2))
    first, second = capsys.readouterr().out.splitlines()
    assert first == (
        "e2 MSD4 (lights-off, pose from M1): R = 0.700  95% Wilson [0.397, 0.892]  (7/10 episodes)"
    )
    assert second == "mean measured error: 0.01235; faults: 2"
    print_primitive(PrimitiveCase("e4", "Paul", 0), Proportion(0, 3))
    assert capsys.readouterr().out.splitlines()[0].startswith("e4 Paul (lights-on): R = 0.000")

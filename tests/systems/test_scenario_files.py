"""Scenario files (systems.scenario_files): a bad file is one line naming the file and the field,
before any simulation, in every command that takes one."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.im_drake.commands import assert_one_line_error, learn, run


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        (
            "[station.contact]\nstifness_range = [1.0, 2.0]\n",
            "unknown field 'station.contact.stifness_range' of ContactStiffnessRange: did you mean "
            "'stiffness_range'?",
        ),  # fmt: skip
        ("[grasp]\neps2 = nan\n", "'grasp.eps2' must be a finite number, got nan"),
        ("[station.contact]\nstiffness_range = [1.0]\n", "must be a list of 2 values"),
        ("station = 3\n", "'station' is a table of StationParameters fields"),
        ("[station.planner]\nmax_iterations = 2.5\n", "must be a whole number, got 2.5"),
        ("[grasp", "not valid TOML"),
    ],
)
@pytest.mark.drake
def test_a_bad_scenario_file_is_one_line_before_any_simulation(
    tmp_path: Path, capsys, text: str, fragment: str
) -> None:
    pytest.importorskip("pydrake")
    scenario = tmp_path / "scenario.toml"
    scenario.write_text(text)
    out = tmp_path / "out"
    for argv in (
        learn(Path("grab-strut-drake"), out, "--env", "drake", "--scenario", str(scenario)),
        ["primitive", "e2", "MSD4", "--scenario", str(scenario), "--no-progress"],
        ["replay", "--scenario", str(scenario), "--out", str(out)],
    ):
        code, stdout, stderr = run(argv, capsys)
        assert_one_line_error(code, stderr, f"{scenario}: ", fragment)
        assert not out.exists()
    code, _, stderr = run(learn(Path("grab-strut"), out, "--scenario", str(scenario)), capsys)
    assert_one_line_error(code, stderr, "--scenario: the table environment takes no scenario")

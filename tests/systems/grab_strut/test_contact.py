"""The pads' contact (systems.grab_strut.contact): parameters the physics cannot have are refused,
naming the scenario's key."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.im_drake.commands import assert_one_line_error, learn, run


@pytest.mark.drake
@pytest.mark.parametrize(
    ("table", "fragment"),
    [
        ("stiffness_range = [-1e9, -1.0]", "stiffness_range"),
        ("stiffness_range = [6000.0, 5000.0]", "stiffness_range"),
        ("damping = -1.0", "damping"),
    ],
)
def test_a_contact_the_physics_cannot_have_is_refused_naming_the_key(
    tmp_path: Path, capsys, table: str, fragment: str
) -> None:
    pytest.importorskip("pydrake")
    scenario = tmp_path / "scenario.toml"
    scenario.write_text(f"[station.contact]\n{table}\n")
    out = tmp_path / "out"
    argv = learn(Path("grab-strut-drake"), out, "--env", "drake", "--scenario", str(scenario))
    code, _, stderr = run([str(a) for a in argv], capsys)
    assert_one_line_error(code, stderr, str(scenario), "station.contact", fragment)
    assert not out.exists()

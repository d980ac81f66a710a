"""The shape of every case study's analyze (analysis.analyze_command): the analysis runs into the
output folder's scratch space with a checkpoint, its files are published with optimum.json last,
the finishing write comes before the checkpoint goes, and an interrupted run resumes."""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from analysis.analyze_command import analyze_into_out
from im_drake.checkpoint import Checkpoint
from im_drake.execution import Interrupted
from im_drake.options import CHECKPOINT_FOLDER

UNITS = 3
"""Units of the small analysis below."""


@dataclass
class Counted:
    """A small analysis: which of its units ran here, and where it ran."""

    ran: list[int]
    scratch: Path
    files: dict[str, str] = field(
        default_factory=lambda: {"optimum.json": "{}\n", "table.csv": "a,b\n"}
    )

    def write(self, folder: Path) -> list[str]:
        for name, text in self.files.items():
            (folder / name).write_text(text)
        return list(self.files)  # optimum.json first: the publisher puts it last


def counting(fail_after: int | None = None, error: type[BaseException] = RuntimeError):
    """A run of :data:`UNITS` units kept in the checkpoint; it raises ``error`` after unit
    ``fail_after``."""

    def run(scratch: Path, kept: Checkpoint) -> Counted:
        finished = kept.open({"analysis": "counted"}, UNITS)
        ran = []
        for unit in range(UNITS):
            if unit in finished:
                continue
            kept.save(unit, {"value": np.array([unit])})
            ran.append(unit)
            if unit == fail_after:
                raise error("killed")
        return Counted(ran, scratch)

    return run


def arguments(out: Path) -> argparse.Namespace:
    return argparse.Namespace(out=out, restart=False)


def test_the_files_are_published_and_the_checkpoint_goes_after_the_finishing_write(
    tmp_path: Path, capsys
) -> None:
    out = tmp_path / "out"
    seen = []

    def finish(analysis: Counted) -> None:
        seen.append(((out / "optimum.json").is_file(), (out / CHECKPOINT_FOLDER).is_dir()))

    analysis, written = analyze_into_out(arguments(out), counting(), finish)
    assert analysis.ran == [0, 1, 2] and written == ["optimum.json", "table.csv"]
    assert analysis.scratch.is_relative_to(out / CHECKPOINT_FOLDER)  # never --out itself
    assert seen == [(True, True)]  # published; the checkpoint still there
    assert sorted(p.name for p in out.iterdir()) == ["optimum.json", "table.csv"]
    assert (out / "table.csv").read_text() == "a,b\n"
    assert capsys.readouterr().out == ""  # nothing resumed


def test_optimum_json_is_published_last(tmp_path: Path, monkeypatch) -> None:
    out = tmp_path / "out"
    moved = []
    replace = os.replace

    def recorded(source, target) -> None:
        if Path(target).parent == out:
            moved.append(Path(target).name)
        replace(source, target)

    monkeypatch.setattr(os, "replace", recorded)
    analyze_into_out(arguments(out), counting())
    assert moved == ["table.csv", "optimum.json"]


def test_an_interrupted_analysis_publishes_nothing_and_resumes(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="killed"):
        analyze_into_out(arguments(out), counting(fail_after=1))
    assert not (out / "optimum.json").exists() and not (out / "table.csv").exists()
    analysis, _ = analyze_into_out(arguments(out), counting())
    assert analysis.ran == [2]  # units 0 and 1 were kept
    assert capsys.readouterr().out == (
        f"resumed: 2 finished unit(s) re-used from {out / CHECKPOINT_FOLDER}\n"
    )
    assert not (out / CHECKPOINT_FOLDER).exists()


def test_an_interrupt_names_the_units_kept_for_the_resume(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with pytest.raises((Interrupted, KeyboardInterrupt)) as raised:  # a bare one: not named
        analyze_into_out(arguments(out), counting(fail_after=1, error=KeyboardInterrupt))
    assert str(raised.value) == (
        f"interrupted; 2 unit(s) are kept in {out / CHECKPOINT_FOLDER}: run the same command "
        "again to resume"
    )

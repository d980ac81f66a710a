"""The commands' library calls: what ``learn``, ``reproduce`` and ``compare`` do, called from
Python, gives the command's files and a report object holding what the command prints."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from im_drake.cli import main
from im_drake.compare import CompareSettings
from im_drake.experiment import ExperimentSettings, Schedule
from im_drake.jobs import check_keep_runs, compare_into, learn_into, reproduce_into
from im_drake.machine_file import load_machine
from im_drake.options import UsageError
from im_drake.schemes import parse_scheme

MACHINE = load_machine()


def test_reproduce_into_writes_what_the_command_writes(tmp_path: Path) -> None:
    report = reproduce_into(tmp_path / "library", runs=3, iterations=20, seed=4)
    assert main(["reproduce", "--runs", "3", "--iterations", "20", "--seed", "4", "--out",
                 str(tmp_path / "command"), "--no-progress"]) == 0  # fmt: skip
    assert [p.name for p in report.written][-1] == "summary.json"
    library, command = tmp_path / "library", tmp_path / "command"
    assert (library / "curves.csv").read_bytes() == (command / "curves.csv").read_bytes()
    summaries = [json.loads((folder / "summary.json").read_text()) for folder in (library, command)]
    for summary in summaries:
        del summary["learning_seconds"]  # the one field a run's clock sets
    assert summaries[0] == summaries[1]
    assert report.resumed == 0
    assert report.result.settings.runs == 3
    assert not report.checkpoint.exists()  # removed once the files are in


def test_learn_into_reports_the_run_and_its_files(tmp_path: Path) -> None:
    machine = load_machine("sense-filter-control")
    settings = ExperimentSettings(
        runs=4, iterations=30, schedule=Schedule.constant(1), scheme=parse_scheme("klucb")
    )
    report = learn_into(tmp_path, machine, settings, machine_file="sense-filter-control")
    names = [p.name for p in report.written]
    assert names[-1] == "summary.json" and "curves.csv" in names
    assert all(p.parent == tmp_path and p.exists() for p in report.written)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["settings"]["scheme"] == "klucb"
    assert report.result.machine is machine


def test_learn_into_checks_the_folder_before_any_work(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(UsageError, match="exists and is not a folder"):
        learn_into(blocker, load_machine(), ExperimentSettings(runs=1, iterations=2))


def test_compare_into_reports_the_comparison_and_its_files(tmp_path: Path) -> None:
    machine = load_machine()
    settings = CompareSettings(schemes=("fu", "thompson"), runs=5, iterations=12, seed=2)
    report = compare_into(tmp_path, machine, settings)
    assert [p.name for p in report.written] == ["compare.csv", "compare.png", "compare.json"]
    summary = json.loads((tmp_path / "compare.json").read_text())
    assert set(summary["seconds"]) == {"fu", "thompson"}
    assert [c.scheme for c in report.result.curves] == ["fu", "thompson"]
    assert summary["final designs"]["fu"] == report.result.curves[0].final_counts()


def test_a_run_replaces_exactly_its_own_files(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    small = ["--runs", "4", "--iterations", "20", "--no-progress", "--out", str(out)]
    assert main(["learn", "grab-strut", *small, "--observed", "--keep-runs"]) == 0
    assert {"runs.npz", "curves-lights-on.png", "curves-lights-off.png"} <= {
        p.name for p in out.iterdir()
    }
    (out / "notes.txt").write_text("mine")
    assert main(["learn", "grab-strut", *small]) == 0
    capsys.readouterr()
    assert sorted(p.name for p in out.iterdir()) == [
        "curves-shared.png",
        "curves.csv",
        "notes.txt",
        "summary.json",
    ]
    assert not json.loads((out / "summary.json").read_text())["settings"]["observed"]


def test_keep_runs_at_a_huge_size_is_sized_before_work(tmp_path: Path, capsys) -> None:
    check_keep_runs(MACHINE, ExperimentSettings(runs=10_000, iterations=800))
    warning = capsys.readouterr().err
    assert warning.startswith("im-drake: warning: --keep-runs: the trajectories of 10000 runs")
    assert "2.2 GB" in warning and "4.4 GB of memory" in warning and warning.count("\n") == 1
    out = tmp_path / "out"
    argv = ["learn", "grab-strut", "--runs", "10000000", "--iterations", "800", "--keep-runs"]
    assert main([*argv, "--out", str(out), "--no-progress"]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "of memory and" in error and "is available" in error
    assert not out.exists()
    check_keep_runs(MACHINE, ExperimentSettings(runs=50, iterations=800))
    assert capsys.readouterr().err == ""

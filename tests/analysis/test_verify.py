"""``im-drake verify`` (analysis.verify, registered by analysis.cli) end to end."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import stormpy

from im_drake.cli import main
from im_drake.design import optimal_design
from im_drake.learned import Learned
from im_drake.machine_file import load_machine
from tests.analysis.learned_machines import context_learned, learned_by_enumeration
from tests.summaries import summary_of

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def learned_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A `learn` output folder: the paper's machine, 5 runs x 50 iterations."""
    out = tmp_path_factory.mktemp("learned") / "grab-strut"
    environment = {**os.environ, "PYTHONPATH": str(REPO)}
    subprocess.run(
        [sys.executable, "-m", "im_drake.cli", "learn", "grab-strut", "--runs", "5"]
        + ["--iterations", "50", "--out", str(out), "--no-progress"],
        check=True,
        capture_output=True,
        env=environment,
        timeout=600,
    )
    return out


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_verify_the_paper_machine_with_a_learned_folder(
    learned_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "verify"
    code, printed, _ = _run(
        ["verify", "grab-strut", "--learned", str(learned_folder), "--out", str(out)], capsys
    )
    assert code == 0
    machine = load_machine("grab-strut")
    report = json.loads((out / "verify.json").read_text())
    assert list(report["states"]) == ["lights-on", "lights-off"]
    summary = json.loads((learned_folder / "summary.json").read_text())
    rows = summary["final"]["shared"]  # not observed: one set for both states
    learned = Learned(
        {r["alternative"]: r["probability"] for r in rows if r["level"] == "organization"},
        {
            (r["decision"], "", r["alternative"]): r["probability"]
            for r in rows
            if r["level"] == "coordination"
        },
        "event",
    )
    for index, (state, record) in enumerate(report["states"].items()):
        optimum = optimal_design(machine, index)
        assert record["enumeration"]["design"] == optimum.label
        assert record["storm"]["same_design"] and record["storm"]["agrees"]
        assert record["storm"]["J"] == pytest.approx(optimum.objective, abs=1e-9)
        success, cost = learned_by_enumeration(machine, index, learned)
        assert record["learned"]["keying"] == "event"
        assert record["learned"]["success_probability"] == pytest.approx(success, abs=1e-9)
        assert record["learned"]["expected_cost"] == pytest.approx(cost, abs=1e-9)
        assert record["learned"]["expected_J"] == pytest.approx(
            1 - success + machine.rho * cost, abs=1e-9
        )
        assert record["learned"]["J_gap"] >= -1e-9
        assert record["pareto"]["optimum_on_front"]
        for key in ("prism", "prism_learned"):
            stormpy.build_model(stormpy.parse_prism_program(str(out / record[key])))
        assert f"  {state}" in printed
        assert f"{record['learned']['success_probability']:.4f}" in printed
    assert (out / "pareto.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [
            "verify.json",
            "pareto.png",
            "grab-strut-lights-on.prism",
            "grab-strut-lights-off.prism",
            "grab-strut-lights-on-learned.prism",
            "grab-strut-lights-off-learned.prism",
        ]
    )
    assert "as a DTMC" in printed and "Pareto front" in printed
    assert printed.count("same") == 2


def test_verify_the_drake_table_with_context_keyed_learning(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    machine = load_machine("grab-strut-drake-table")
    learned = context_learned([0.7, 0.1, 0.1, 0.1], [0.05, 0.05, 0.2, 0.7])
    folder = tmp_path / "learned"
    folder.mkdir()
    (folder / "summary.json").write_text(json.dumps(summary_of(machine, {"lights-off": learned})))
    out = tmp_path / "verify"
    argv = ["verify", "grab-strut-drake-table", "--state", "lights-off", "--learned", str(folder)]
    code, printed, _ = _run(argv + ["--out", str(out)], capsys)
    assert code == 0
    report = json.loads((out / "verify.json").read_text())
    assert list(report["states"]) == ["lights-off"]
    assert report["machine"]["contexts"] == {
        "e2": ["prior", "M0", "M1"],
        "e5": ["prior", "M0", "M1"],
    }
    record = report["states"]["lights-off"]
    assert record["enumeration"]["design"] == "e0 e4 e1(PI) e2(MSD1) e4 e1(PI)"
    assert record["storm"]["same_design"]
    assert record["learned"]["keying"] == "context"
    success, _ = learned_by_enumeration(machine, 1, learned)
    assert record["learned"]["success_probability"] == pytest.approx(success, abs=1e-9)
    text = (out / "grab-strut-drake-table-lights-off-learned.prism").read_text()
    assert "const double Q_e2_MSD4_stereo = " in text
    assert (
        "formula Q_e2_MSD1 = ((ctx_e2=1 | ctx_e2=2) ? Q_e2_MSD1_stereo : Q_e2_MSD1_prior);" in text
    )
    assert "per context value for e2, e5" in printed
    assert "automata keyed by context" in printed
    assert not (out / "grab-strut-drake-table-lights-on.prism").exists()


def _fails(argv: list[str], message: str, out: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, printed, error = _run(argv + ["--out", str(out)], capsys)
    assert code == 2, error
    assert printed == ""
    assert error.count("\n") == 1 and error.startswith("im-drake: error: ")
    assert message in error, error
    assert not out.exists()


def test_bad_input_is_one_clear_line_and_nothing_is_written(
    learned_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "verify"
    _fails(["verify", "grab-strut-drake"], "has no reliability for events.e0", out, capsys)
    _fails(["verify", "grab-strut", "--state", "dusk"], "--state: unknown environment", out, capsys)
    _fails(["verify", "grab-strut", "--state", "7"], "--state: unknown environment", out, capsys)
    _fails(["verify", str(tmp_path / "absent.toml")], "no such machine file", out, capsys)
    missing = tmp_path / "no-such-folder"
    _fails(["verify", "grab-strut", "--learned", str(missing)], "no summary.json in", out, capsys)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "summary.json").write_text("{")
    _fails(["verify", "grab-strut", "--learned", str(broken)], "not valid JSON", out, capsys)
    (broken / "summary.json").write_bytes(b"\xff\xfe{}")
    _fails(
        ["verify", "grab-strut", "--learned", str(broken)], "summary.json: not UTF-8", out, capsys
    )
    # An --out that cannot be a folder is refused before the model checking, not after it.
    a_file = tmp_path / "a-file"
    a_file.write_text("mine")
    for target, message in ((a_file, "exists and is not a folder"), (a_file / "sub", "is a file")):
        code, printed, error = _run(["verify", "grab-strut", "--out", str(target)], capsys)
        assert code == 2 and printed == "" and error.count("\n") == 1 and message in error, error
    assert a_file.read_text() == "mine"
    other = ["verify", "grab-strut-drake-table", "--learned", str(learned_folder)]
    _fails(other, "learned on machine 'grab-strut', not 'grab-strut-drake-table'", out, capsys)


def test_verify_is_a_library_call_whose_report_the_cli_prints(capsys) -> None:
    """``analysis.verify.verify`` returns the report (usable from a notebook); its record is what
    ``verify.json`` holds and its printer what the command prints."""
    from analysis.verify import print_verify, verify

    machine = load_machine("grab-strut-drake-table")
    report = verify(machine, [0, 1], source="grab-strut-drake-table")
    assert [state.name for state in report.states] == list(machine.states)
    for state in report.states:
        assert state.optimum == optimal_design(machine, state.index)
        assert state.storm_agrees and state.optimum_on_front
        assert state.storm.value == pytest.approx(state.optimum.objective, abs=1e-9)
    record = report.record()
    assert record["states"][machine.states[1]]["prism"] in report.files()
    assert record["learned"] is None
    print_verify(report)
    printed = capsys.readouterr().out
    assert printed.count("optimum on the front: yes") == 2
    assert report.states[0].optimum.label in printed

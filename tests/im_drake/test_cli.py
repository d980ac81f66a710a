"""The command line end to end: outputs, reports, and errors without tracebacks."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from im_drake.cli import main
from im_drake.experiment import ExperimentSettings
from im_drake.machine_file import default_machine_path, load_machine
from im_drake.results import CSV_COLUMNS
from tests.im_drake.commands import (
    assert_one_line_error,
    assert_printable_line,
    learn,
    machine_text,
    run,
)
from tests.im_drake.workloads import LEARN, ROOT, finish, start, wait_for_units


def test_reproduce_writes_curves_summary_figures_and_the_report(tmp_path: Path, capsys) -> None:
    out = tmp_path / "paper"
    code, stdout, _ = run(
        ["reproduce", "--out", str(out), "--runs", "8", "--iterations", "60", "--no-progress"],
        capsys,
    )
    assert code == 0
    assert "lights-on (iterations 1-30)" in stdout and "lights-off (iterations 31-60)" in stdout
    assert "optimum  J=0.971  e3(M0) e4 e1(PI) e2(MSD4) e4 e1(PI)" in stdout
    assert "optimum  J=1.057  e0 e4 e1(PI) e2(MSD1) e4 e1(PI)" in stdout
    assert sorted(p.name for p in out.iterdir()) == [
        "curves-shared.png",
        "curves.csv",
        "summary.json",
    ]
    with (out / "curves.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert tuple(rows[0]) == CSV_COLUMNS
    n_alternatives = 11 + 6
    assert len(rows) == 60 * n_alternatives
    first = rows[0]
    assert first["iteration"] == "1" and first["state"] == "shared"
    assert first["level"] == "coordination" and first["decision"] == "e0"
    assert {r["alternative"] for r in rows if r["decision"] == "S"} == {"S -> e3 A", "S -> e0 A"}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["settings"]["runs"] == 8 and summary["settings"]["forgetting"] == 0.95
    assert summary["settings"]["schedule"] == [[1, 0], [31, 1]]
    assert summary["optimum"]["lights-on"]["design"] == "e3(M0) e4 e1(PI) e2(MSD4) e4 e1(PI)"
    assert summary["optimum"]["lights-off"]["J"] == pytest.approx(1.05705)
    assert summary["versions"]["numpy"]
    shared = {(r["decision"], r["alternative"]): r for r in summary["final"]["shared"]}
    assert shared[("e4", "Paul")]["probability"] == 1.0


def test_learn_with_the_same_seed_writes_the_same_csv(tmp_path: Path, capsys) -> None:
    arguments = ["--runs", "5", "--iterations", "40", "--observed", "--switch-at", "20"]
    for name in ("a", "b"):
        code, _, _ = run(
            [
                "learn",
                str(default_machine_path()),
                *arguments,
                "--seed",
                "9",
                "--out",
                str(tmp_path / name),
                "--no-progress",
                "--keep-runs",
            ],
            capsys,
        )
        assert code == 0
    a, b = (tmp_path / name / "curves.csv" for name in ("a", "b"))
    assert a.read_bytes() == b.read_bytes()
    states = {row["state"] for row in csv.DictReader(a.open())}
    assert states == {"lights-on", "lights-off"}
    assert (tmp_path / "a" / "runs.npz").exists()
    assert (tmp_path / "a" / "curves-lights-off.png").exists()


BAD_MACHINE = """
[machine]
name = "bad"
rho = 1.0
[events.e1.algorithms.A]
cost = 0.1
reliability = [1.5]
[grammar]
start = "S"
productions = [{ lhs = "S", rhs = ["e1"], p = 1.0 }]
"""


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["MISSING"], "none.toml: no such machine file, nor a shipped machine of that name"),
        (
            ["TYPO"],
            "grab-strutt: no such machine file, nor a shipped machine of that name: did you mean "
            "'grab-strut'? (shipped machines: grab-strut, grab-strut-drake, "
            "grab-strut-drake-table, reactor-drake, reactor-drake-table, sense-filter-control)",
        ),
        (["BAD"], "[events.e1.algorithms.A.reliability] reliability 1.5 for state 0 is outside"),
        (["DEFAULT", "--state", "dark"], "--state: unknown environment state 'dark'"),
        (["DEFAULT", "--forgetting", "1.5"], "--forgetting must be in (0, 1]"),
        (["DEFAULT", "--env", "moon"], "unknown environment 'moon'"),
        (["DEFAULT", "--switch-to", "1"], "--switch-to needs --switch-at K"),
        (["DEFAULT", "--iterations", "10000000000"], "10000000000 iterations need about"),
        (["DEFAULT", "--runs", "99999999999999999999"], "99999999999999999999 runs x 800"),
        (
            ["DRAKE"],
            "the table environment needs a 'reliability' for every algorithm; missing at "
            "events.e0.algorithms.rough-prior, events.e1.algorithms.PD, events.e1.algorithms.PI "
            "and 8 more: add 'reliability = [...]' to each",
        ),
    ],
)
def test_bad_input_is_one_clear_line_and_nothing_is_written(
    tmp_path: Path, capsys, arguments: list[str], message: str
) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(BAD_MACHINE)
    paths = {
        "MISSING": str(tmp_path / "none.toml"),
        "BAD": str(bad),
        "DEFAULT": str(default_machine_path()),
        "DRAKE": "grab-strut-drake",
        "TYPO": "grab-strutt",
    }
    argv = ["learn", paths[arguments[0]], *arguments[1:], "--out", str(tmp_path / "out")]
    code, stdout, stderr = run(argv, capsys)
    assert code == 2
    assert message in stderr and "Traceback" not in stderr
    assert stderr.startswith("im-drake: error:") and stderr.count("\n") == 1
    assert not (tmp_path / "out").exists()


def test_help_explains_every_option(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["learn", "--help"])
    text = capsys.readouterr().out
    for option in (
        "--runs",
        "--iterations",
        "--switch-at",
        "--observed",
        "--forgetting",
        "--seed",
        "--env",
        "--workers",
        "--out",
        "--propagation",
        "--keep-runs",
    ):
        assert option in text


def test_the_records_are_sized_before_the_work(tmp_path: Path, capsys, monkeypatch) -> None:
    """A run whose per-iteration records do not fit in the memory available is refused before
    any work, saying how much it needs; the estimate is the records' actual size."""
    from im_drake.experiment import TABLE_CHUNK_RUNS, _Recorder

    machine = load_machine()
    settings = ExperimentSettings(runs=TABLE_CHUNK_RUNS + 1, iterations=300)
    learner = settings.make_learner(machine, TABLE_CHUNK_RUNS // 2 + 1)
    unit = _Recorder(learner, settings.iterations, keep=False)
    held = unit.moments.nbytes if unit.raw is None else sum(a.nbytes for a in unit.raw)
    one_run = _Recorder(settings.make_learner(machine, 1), settings.iterations, keep=False)
    assert one_run.raw is not None  # an episode unit keeps its raw state
    moments = settings.iterations * 2 * np.prod(learner.snapshot().shape[:3]) * 8
    assert settings.record_bytes(machine) == 2 * held + moments
    episodes = ExperimentSettings(runs=3, iterations=300).record_bytes(machine, episodes=True)
    assert episodes == 3 * sum(a.nbytes for a in one_run.raw) + moments
    monkeypatch.setattr("im_drake.options.available_memory", lambda: settings.record_bytes(machine))
    out = tmp_path / "out"
    argv = ["learn", "grab-strut", "--runs", str(TABLE_CHUNK_RUNS + 1), "--iterations"]
    code, _, stderr = run([*argv, "301", "--out", str(out), "--no-progress"], capsys)
    assert code == 2 and stderr.count("\n") == 1, stderr
    assert f"the records of {TABLE_CHUNK_RUNS + 1} runs x 301 iterations need about" in stderr
    assert "give fewer --runs or --iterations" in stderr and not out.exists()


# -- interrupts: one line saying what was kept and how to resume -------------------------------


@pytest.mark.parametrize(
    ("sent", "where"),
    [
        (signal.SIGINT, ["--workers", "2"]),
        (signal.SIGTERM, ["--workers", "2"]),
        (signal.SIGINT, ["--cluster", "local:2"]),
    ],
)
def test_interrupts_print_one_line_saying_how_to_resume(
    tmp_path: Path, sent: signal.Signals, where: list[str]
) -> None:
    if "--cluster" in where:
        pytest.importorskip("distributed")
    out = tmp_path / "out"
    process = start([*LEARN, *where, "--out", str(out)])
    wait_for_units(out / ".checkpoint", 2, process)
    if sent == signal.SIGINT:
        os.killpg(process.pid, sent)  # Ctrl-C reaches the whole process group
    else:
        process.send_signal(sent)  # SIGTERM to the command only, as `kill` sends it
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130
    word = "interrupted" if sent == signal.SIGINT else "terminated"
    assert stderr.count("\n") == 1, stderr
    assert stderr.startswith(f"im-drake: {word}; ") and "run the same command again" in stderr
    assert [p.name for p in tmp_path.iterdir()] == ["out"]
    assert [p.name for p in out.iterdir()] == [".checkpoint"]


INTERRUPTED_IN_ZIPFILE = (
    "import sys, zipfile, im_drake.experiment as e; e.TABLE_CHUNK_RUNS = 20\n"
    "original, calls = zipfile.ZipFile.__init__, []\n"
    "def stopped(self, file, *args, **kwargs):\n"
    "    calls.extend([file] if kwargs.get('mode') == 'w' else [])  # numpy writing an .npz\n"
    "    if len(calls) == 3:  # the third unit: Ctrl-C arrives once the file is open\n"
    "        self.fp = file\n"
    "        raise KeyboardInterrupt\n"
    "    original(self, file, *args, **kwargs)\n"
    "zipfile.ZipFile.__init__ = stopped\n"
    "from im_drake.cli import main; sys.exit(main(sys.argv[1:]))"
)
"""A learn command that Ctrl-C stops inside ``zipfile.ZipFile.__init__`` while numpy writes its
third unit, as a signal can: the half-built ZipFile fails in ``__del__`` when it is freed."""


def test_an_interrupt_inside_a_unit_write_is_still_one_line(tmp_path: Path) -> None:
    out = tmp_path / "out"
    stopped = subprocess.run(
        [sys.executable, "-c", INTERRUPTED_IN_ZIPFILE, *LEARN, "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert stopped.returncode == 130
    assert stopped.stderr.count("\n") == 1, stopped.stderr
    assert stopped.stderr.startswith("im-drake: interrupted; 2 of 40 units are kept")
    assert sorted(p.name for p in (out / ".checkpoint").glob("unit-*")) == [
        "unit-000000.npz",
        "unit-000001.npz",
    ]
    resumed = finish([*LEARN, "--out", str(out)])
    assert resumed.returncode == 0, resumed.stderr
    assert "resumed: 2 finished unit(s)" in resumed.stdout


@pytest.mark.drake
def test_ctrl_c_during_primitive_with_two_workers_is_one_line() -> None:
    process = subprocess.Popen(
        [sys.executable, "-m", "im_drake.cli", "primitive", "e2", "MSD4", "--episodes", "600"]
        + ["--workers", "2", "--no-progress"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        start_new_session=True,
    )
    time.sleep(8)  # the workers build their diagrams and simulate
    assert process.poll() is None
    os.killpg(process.pid, signal.SIGINT)  # Ctrl-C reaches the whole process group
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130
    assert stderr == "im-drake: interrupted; nothing was written\n"


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["learn", "grab-strut", "--seed", "-1"], "argument --seed: a seed must be >= 0, got -1"),
        (
            ["reproduce", "--iterations", "1"],
            "argument --iterations: reproduce switches the lights",
        ),
        (["learn", "grab-strut"], "the following arguments are required: --out"),
        (["learn", "grab-strut", "--runs", "x"], "argument --runs: expected a whole number"),
        (["learn", "grab-strut", "--propagation", "x"], "argument --propagation: invalid choice"),
        (["moon"], "argument COMMAND: invalid choice: 'moon'"),
        ([], "the following arguments are required: COMMAND"),
        (["report", "--bogus"], "unrecognized arguments: --bogus"),
        (["analyze", "--seed", "-3"], "argument --seed: a seed must be >= 0"),
        (["primitive", "e1"], "the following arguments are required: algorithm"),
        (["replay", "--seed", "x"], "argument --seed: expected a whole number"),
    ],
)
def test_argument_errors_are_one_line_naming_the_option(
    capsys, argv: list[str], fragment: str
) -> None:
    code, stdout, stderr = run(argv, capsys)
    assert_one_line_error(code, stderr, fragment)
    assert "usage:" not in stderr and " learn: error" not in stderr and not stdout


def test_switch_at_beyond_iterations_is_an_error(tmp_path: Path, capsys) -> None:
    argv = learn(Path("grab-strut"), tmp_path / "out", "--switch-at", "4")
    code, _, stderr = run(argv, capsys)
    assert_one_line_error(code, stderr, "--switch-at 4 must be below --iterations 4")
    assert not (tmp_path / "out").exists()


UNSAFE = ["\x1b[2J", "\x0b", "\u2028", "\x85", "\u202e", "\x07", "\u200b"]
"""ESC (clears the screen), VT, LINE SEPARATOR, NEXT LINE, RIGHT-TO-LEFT OVERRIDE, BEL, ZERO WIDTH
SPACE: characters a terminal acts on, or that hide or reorder text."""


@pytest.mark.parametrize("unsafe", UNSAFE)
def test_control_and_format_characters_in_a_key_are_escaped_in_the_error(
    tmp_path: Path, capsys, unsafe: str
) -> None:
    path = tmp_path / "m.toml"
    name = f"e{unsafe}1"
    toml_name = "".join(c if c.isprintable() else f"\\u{ord(c):04x}" for c in name)
    text = machine_text(event=f'"{toml_name}"')
    path.write_text(text.replace(f'[""{toml_name}""]', f'["{toml_name}"]'))
    code, _, stderr = run(learn(path, tmp_path / "out"), capsys)
    assert code == 2 and stderr.startswith("im-drake: error: "), stderr
    assert_printable_line(stderr)
    assert ascii(unsafe)[1:-1].lower() in stderr.lower()  # shown as its escape
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("unsafe", UNSAFE)
def test_control_and_format_characters_in_a_path_are_escaped_in_the_error(
    tmp_path: Path, capsys, unsafe: str
) -> None:
    path = tmp_path / f"m{unsafe}.toml"
    path.write_text("not = [toml")
    code, _, stderr = run(learn(path, tmp_path / "out"), capsys)
    assert code == 2 and "not valid TOML" in stderr, stderr
    assert_printable_line(stderr)
    code, _, stderr = run(
        ["learn", "grab-strut", "--state", f"x{unsafe}", "--out", str(path)], capsys
    )
    assert code == 2 and "--state" in stderr, stderr
    assert_printable_line(stderr)

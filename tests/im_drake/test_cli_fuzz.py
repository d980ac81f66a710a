"""Fuzzing the command line with hypothesis: machine files (valid and broken) and ``learn``
argument vectors. Whatever the input: no traceback, exit 0 or 2, one ``im-drake: error:`` line and
nothing written on error, and a run's outputs parse (strict JSON, the CSV's columns). Sizes are
tiny (a few runs and iterations of the table environment) so that the suite stays quick; a few
subprocess checks bound the time of whole commands with ``timeout``."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from im_drake.cli import main
from im_drake.machine import MachineError
from im_drake.machine_file import parse_machine
from im_drake.results import CSV_COLUMNS
from im_drake.synthetic import deep_chain, long_task
from tests.im_drake.commands import assert_one_line_error, assert_printable_line, strict_loads


def fuzz(examples: int) -> settings:
    """Derandomized: the same examples on every run (a failure is reproducible)."""
    return settings(
        max_examples=examples,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
        derandomize=True,
    )


SUBPROCESS_TIMEOUT = 120
"""Seconds a whole command may take in the subprocess checks before it counts as a hang."""


# -- a TOML writer for generated documents (tomllib only reads) --------------------------------


def toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # JSON string escapes are TOML basic-string escapes
    if isinstance(value, list):  # None: left out (TOML has no null)
        return "[" + ", ".join(toml_value(item) for item in value if item is not None) + "]"
    if isinstance(value, dict):
        items = [f"{json.dumps(k)} = {toml_value(v)}" for k, v in value.items() if v is not None]
        return "{" + ", ".join(items) + "}"
    raise TypeError(type(value))


def toml_document(document: dict[str, Any]) -> str:
    return "".join(f"{json.dumps(key)} = {toml_value(value)}\n" for key, value in document.items())


# -- strategies ---------------------------------------------------------------------------------

RESERVED = [" @ ", "@", "(", ")", ":", "->", "/", "\\", "\x00", "\n", "\t", " ", ".", ".."]
names = st.one_of(
    st.sampled_from(["e1", "e2", "S", "A", "x", "lights-on", "1", "0", "shared"]),
    st.text(st.characters(codec="utf-8", exclude_categories=["Cs"]), min_size=1, max_size=6),
    st.builds(
        lambda a, sep, b: a + sep + b,
        st.sampled_from(["e", "M", "S"]),
        st.sampled_from(RESERVED),
        st.sampled_from(["1", "x", ""]),
    ),
)
extreme_numbers = st.one_of(
    st.floats(min_value=0.0, max_value=1.0),
    st.sampled_from([0, 1, -1, 1e6, 1e6 + 1, 1e308, -0.0, 5e-324, math.nan, math.inf, -math.inf]),
    st.integers(min_value=-(2**64), max_value=2**64),
    st.booleans(),
    st.sampled_from(["0.5", "", None]),
)


@st.composite
def machines(draw: st.DrawFn, broken: bool) -> dict[str, Any]:
    """A machine document: a random right-linear grammar over a few events; with ``broken``,
    random names, numbers and keys that may make it invalid in any way."""
    name = draw(names) if broken else "fuzz"
    states = (
        draw(st.lists(names, min_size=1, max_size=3))
        if broken
        else ["s0", "s1"][: draw(st.integers(1, 2))]
    )
    number = extreme_numbers if broken else st.floats(0.0, 1.0)
    n_events = draw(st.integers(1, 3))
    event_ids = (
        draw(st.lists(names, min_size=n_events, max_size=n_events))
        if broken
        else [f"e{i}" for i in range(n_events)]
    )
    events: dict[str, Any] = {}
    for event_id in event_ids:
        n_algorithms = draw(st.integers(1, 3))
        algorithm_names = (
            draw(st.lists(names, min_size=n_algorithms, max_size=n_algorithms))
            if broken
            else [f"a{i}" for i in range(n_algorithms)]
        )
        algorithms = {}
        for algorithm in algorithm_names:
            length = draw(st.integers(0, 3)) if broken else len(states)
            algorithms[algorithm] = {
                "cost": draw(number),
                "reliability": [draw(number) for _ in range(length)],
            }
            if broken and draw(st.booleans()):
                algorithms[algorithm][draw(st.sampled_from(["relability", "costs", "p"]))] = 1
        events[event_id] = {"description": "fuzzed", "algorithms": algorithms}
    # non-terminals N0..Nk; a production of Ni may end in a later one (no cycle) or, broken, any
    n_symbols = draw(st.integers(1, 4))
    symbols = (
        draw(st.lists(names, min_size=n_symbols, max_size=n_symbols))
        if broken
        else [f"N{i}" for i in range(n_symbols)]
    )
    productions = []
    for i, lhs in enumerate(symbols):
        later = symbols[i + 1 :] if not broken else symbols
        alternatives: list[tuple[str, ...]] = []
        for alternative in range(draw(st.integers(1, 3))):
            words = draw(st.lists(st.sampled_from(event_ids), min_size=1, max_size=3))
            tail = draw(st.sampled_from([None, *later])) if later else None
            if not broken and alternative == 0 and later:
                tail = later[0]  # every non-terminal reachable
            rhs = tuple(words + ([tail] if tail else []))
            if broken or rhs not in alternatives:
                alternatives.append(rhs)
        for rhs in alternatives:
            p = draw(number) if broken else 1.0 / len(alternatives)
            productions.append({"lhs": lhs, "rhs": list(rhs), "p": p})
    if not broken:  # a valid machine uses every event it declares
        used = {symbol for production in productions for symbol in production["rhs"]}
        events = {event_id: body for event_id, body in events.items() if event_id in used}
    document: dict[str, Any] = {
        "machine": {"name": name, "rho": draw(number) if broken else 1.0, "states": states},
        "events": events,
        "grammar": {"start": symbols[0], "productions": productions},
    }
    if broken and draw(st.booleans()):
        document[draw(st.sampled_from(["machin", "grammer", "extra"]))] = {"x": 1}
    return document


option_values = {  # option: (valid values, invalid values)
    "--runs": (["1", "2", "3"], ["0", "-1", "x", "1.5", ""]),
    "--iterations": (["1", "3", "4"], ["0", "-2", "y"]),
    "--state": (["0", "1", "s0", "s1"], ["2", "-1", "moon", ""]),
    "--switch-at": (["1", "2"], ["4", "9", "0", "z"]),
    "--switch-to": (["0", "1", "s1"], ["moon", "7"]),
    "--forgetting": (["1", "0.5", "0.95"], ["0", "1.5", "nan", "inf", "-inf", "x"]),
    "--propagation": (["best", "expected"], ["worst"]),
    "--coordination": (["event", "task"], ["both"]),
    "--seed": (["0", "7", str(2**70)], ["-1", "x"]),
    "--env": (["table"], ["moon", ""]),
    "--workers": (["1"], ["0"]),
}
flags = ["--observed", "--keep-runs", "--no-progress"]


@st.composite
def learn_arguments(draw: st.DrawFn) -> list[str]:
    """``learn`` options: small sizes, each option present or not, its value mostly valid."""
    argv = []
    for option, (valid, invalid) in option_values.items():
        if draw(st.booleans()):
            values = invalid if draw(st.integers(0, 7)) == 0 else valid
            argv += [option, draw(st.sampled_from(values))]
    argv += [flag for flag in flags if draw(st.booleans())]
    if draw(st.integers(0, 9)) == 0:
        argv.append(draw(st.sampled_from(["--bogus", "extra-positional", "--runs"])))
    return argv


# -- the checks ---------------------------------------------------------------------------------


def run_in_process(argv: list[str]) -> tuple[int, str, str]:
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = main(argv)
    return code, stdout.getvalue(), stderr.getvalue()


def check_outcome(code: int, stderr: str, out: Path, root: Path) -> None:
    """Exit 0 with parseable outputs inside ``out``, or exit 2 with one line and nothing
    written anywhere under ``root``."""
    assert "Traceback" not in stderr
    assert code in (0, 2), (code, stderr)
    if code == 2:
        assert_one_line_error(code, stderr)
        assert_printable_line(stderr)  # names escaped
        assert not list(root.iterdir()), sorted(root.iterdir())
        return
    assert sorted(p.name for p in root.iterdir()) == [out.name]  # nothing beside the folder
    summary = strict_loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["settings"]["runs"] >= 1
    with (out / "curves.csv").open(encoding="utf-8", newline="") as handle:
        rows = list(csv.reader(handle))
    assert tuple(rows[0]) == CSV_COLUMNS and len(rows) > 1
    assert all(len(row) == len(CSV_COLUMNS) for row in rows)
    assert list(out.glob("curves-*.png"))


def fresh(tmp_path: Path, label: str) -> Path:
    root = tmp_path / f"{label}-{len(list(tmp_path.iterdir()))}"
    root.mkdir()
    return root


@fuzz(10)
@given(document=machines(broken=False))
def test_fuzz_valid_machines_learn_and_write_parseable_outputs(
    tmp_path: Path, document: dict[str, Any]
) -> None:
    text = toml_document(document)
    parse_machine(text)  # valid by construction
    path = tmp_path / "machine.toml"
    path.write_text(text, encoding="utf-8")
    root = fresh(tmp_path, "valid")
    out = root / "out"
    argv = ["learn", str(path), "--runs", "2", "--iterations", "3", "--out", str(out)]
    code, _, stderr = run_in_process([*argv, "--no-progress", "--observed"])
    assert code == 0, stderr
    check_outcome(code, stderr, out, root)


@fuzz(40)
@given(document=machines(broken=True), coordination=st.sampled_from(["event", "task"]))
def test_fuzz_broken_machines_are_one_line_or_run(
    tmp_path: Path, document: dict[str, Any], coordination: str
) -> None:
    text = toml_document(document)
    path = tmp_path / "machine.toml"
    path.write_text(text, encoding="utf-8")
    root = fresh(tmp_path, "broken")
    out = root / "nested" / "out"
    argv = ["learn", str(path), "--runs", "2", "--iterations", "2", "--out", str(out)]
    code, _, stderr = run_in_process([*argv, "--no-progress", "--coordination", coordination])
    try:
        parse_machine(text)
        loads = True
    except MachineError:
        loads = False
    if not loads:
        assert code == 2
    check_outcome(code, stderr, out, root)


@fuzz(30)
@given(data=st.binary(min_size=0, max_size=200))
def test_fuzz_arbitrary_bytes_as_a_machine_file(tmp_path: Path, data: bytes) -> None:
    path = tmp_path / "machine.toml"
    path.write_bytes(data)
    root = fresh(tmp_path, "bytes")
    code, _, stderr = run_in_process(["learn", str(path), "--out", str(root / "out")])
    assert code == 2
    check_outcome(code, stderr, root / "out", root)


@fuzz(30)
@given(argv=learn_arguments())
def test_fuzz_learn_argument_vectors(tmp_path: Path, argv: list[str]) -> None:
    machine = tmp_path / "machine.toml"
    if not machine.exists():
        document = {
            "machine": {"name": "fuzz", "rho": 0.5, "states": ["s0", "s1"]},
            "events": {
                "e1": {
                    "algorithms": {
                        "a": {"cost": 0.1, "reliability": [0.9, 0.2]},
                        "b": {"cost": 0.2, "reliability": [0.3, 0.8]},
                    }
                },
            },  # fmt: skip
            "grammar": {"start": "S", "productions": [{"lhs": "S", "rhs": ["e1"], "p": 1.0}]},
        }
        machine.write_text(toml_document(document), encoding="utf-8")
    root = fresh(tmp_path, "argv")
    out = root / "out"
    small = ["--runs", "2", "--iterations", "4"]
    code, _, stderr = run_in_process(["learn", str(machine), *small, *argv, "--out", str(out)])
    check_outcome(code, stderr, out, root)


# -- whole commands in a subprocess: bounded time, the same one-line errors ---------------------


def run_command(argv: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "im_drake.cli", *argv],
        capture_output=True,
        text=True,
        cwd=cwd,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
        timeout=SUBPROCESS_TIMEOUT,
    )


@pytest.mark.parametrize(
    "argv",
    [
        ["learn", "grab-strut", "--runs", "0", "--out", "out"],
        ["learn", "grab-strut", "--out", "out", "--seed", "-1"],
        ["learn", "missing.toml", "--out", "out"],
        ["learn"],
        ["reproduce", "--iterations", "1", "--out", "out"],
        ["nonsense"],
    ],
)
def test_commands_in_a_subprocess_fail_in_one_line_with_status_2(
    tmp_path: Path, argv: list[str]
) -> None:
    completed = run_command(argv, tmp_path)
    assert completed.returncode == 2, completed.stderr
    assert completed.stderr.startswith("im-drake: error: ")
    assert completed.stderr.count("\n") == 1 and completed.stdout == ""
    assert not list(tmp_path.iterdir())


def test_a_deep_grammar_and_a_valid_run_finish_in_a_subprocess(tmp_path: Path) -> None:
    (tmp_path / "deep.toml").write_text(deep_chain(1500))
    completed = run_command(
        ["learn", "deep.toml", "--runs", "2", "--iterations", "3", "--out", "o", "--no-progress"],
        tmp_path,
    )
    assert completed.returncode == 0, completed.stderr
    strict_loads((tmp_path / "o" / "summary.json").read_text())


# -- names a terminal acts on, long tasks with contexts, concurrent runs ------------------------

TERMINAL_CHARACTERS = st.characters(categories=["Cc", "Cf", "Zl", "Zp"], exclude_characters="\x00")
"""Controls (ESC, VT, BEL, NEL ...), format characters (U+202E, U+200B ...) and the line and
paragraph separators: what a terminal acts on or what hides and reorders text."""
unsafe_names = st.builds(
    lambda head, unsafe, tail: head + unsafe + tail,
    st.sampled_from(["e", "M", "S", "on", ""]),
    st.text(TERMINAL_CHARACTERS, min_size=1, max_size=3),
    st.sampled_from(["", "1", "[2J", "x"]),
)


def check_printable_line(code: int, stderr: str) -> None:
    """Exit 2 with one line in which every character is printable (escaped if it was not)."""
    assert_one_line_error(code, stderr)
    assert_printable_line(stderr)


@fuzz(40)
@given(
    name=unsafe_names,
    where=st.sampled_from(["event", "algorithm", "state", "machine", "file", "--state", "start"]),
)
def test_fuzz_names_with_control_and_format_characters_are_escaped(
    tmp_path: Path, name: str, where: str
) -> None:
    document: dict[str, Any] = {
        "machine": {"name": "fuzz", "rho": 0.5, "states": ["s0", "s1"]},
        "events": {"e1": {"algorithms": {"a": {"cost": 0.1, "reliability": [0.9, 0.2]}}}},
        "grammar": {"start": "S", "productions": [{"lhs": "S", "rhs": ["e1"], "p": 1.0}]},
    }
    if where == "event":
        document["events"] = {name: document["events"]["e1"]}
        document["grammar"]["productions"][0]["rhs"] = [name]
    elif where == "algorithm":
        document["events"]["e1"]["algorithms"] = {name: {"cost": 0.1, "reliability": [0.9, 0.2]}}
    elif where == "state":
        document["machine"]["states"] = [name, "s1"]
    elif where == "machine":
        document["machine"]["name"] = name
    elif where == "start":
        document["grammar"]["start"] = name
        document["grammar"]["productions"][0]["lhs"] = name
    root = fresh(tmp_path, "names")
    path = root / (f"m{name}.toml" if where == "file" else "m.toml")
    text = toml_document(document) + ("not toml" if where == "file" else "")
    path.write_text(text, encoding="utf-8")
    state = ["--state", name] if where == "--state" else []
    code, _, stderr = run_in_process(
        ["learn", str(path), "--runs", "1", "--iterations", "2", *state, "--out", str(root / "o")]
    )
    check_printable_line(code, stderr)
    assert not (root / "o").exists()


def naive_contexts(machine: Any, task: Any, algorithms: list[str]) -> tuple[str, ...]:
    """The context values by their definition, looking back along the task per occurrence."""
    values = []
    for position, event_id in enumerate(task.events):
        context = machine.event(event_id).context
        if context is None:
            values.append("")
            continue
        earlier = [
            (e, a)
            for e, a in zip(task.events[:position], algorithms[:position], strict=True)
            if e in context.sources
        ]
        values.append(context.value_of(*earlier[-1]) if earlier else context.otherwise)
    return tuple(values)


@st.composite
def long_context_tasks(draw: st.DrawFn) -> tuple[str, list[str]]:
    """One long task over a source event s, a second source r and e1 whose context depends on
    both (the last to run decides; 'none' before either), with random algorithms."""
    length = draw(st.integers(2, 400))
    events = draw(st.lists(st.sampled_from(["s", "r", "e1"]), min_size=length, max_size=length))
    algorithms = draw(st.lists(st.sampled_from(["A", "B"]), min_size=length, max_size=length))
    text = (
        '[machine]\nname = "long"\nrho = 1.0\n'
        "[events.s.algorithms.A]\ncost = 0.1\nreliability = [0.9]\n"
        "[events.s.algorithms.B]\ncost = 0.0\nreliability = [0.9]\n"
        "[events.r.algorithms.A]\ncost = 0.1\nreliability = [0.9]\n"
        "[events.r.algorithms.B]\ncost = 0.0\nreliability = [0.9]\n"
        '[events.e1.context]\nvalues = { none = [], sA = ["s:A"], sB = ["s:B"], r = ["r"] }\n'
        "[events.e1.algorithms.A]\ncost = 0.01\nreliability = [0.99]\n"
        "[events.e1.algorithms.B]\ncost = 0.02\nreliability = [0.98]\n"
        f'[grammar]\nstart = "S"\nproductions = [ {{ lhs = "S", rhs = {json.dumps(events)}, '
        "p = 1.0 } ]\n"
    )
    return text, algorithms


@fuzz(40)
@given(case=long_context_tasks())
def test_fuzz_long_tasks_with_contexts_take_each_value_from_the_last_source(
    case: tuple[str, list[str]],
) -> None:
    text, algorithms = case
    try:
        machine = parse_machine(text)
    except MachineError as error:  # a context source that never precedes e1 is refused
        assert "never runs before" in str(error) or "declared but used" in str(error)
        return
    (task,) = machine.grammar.tasks()
    assert machine.occurrence_contexts(task, algorithms) == naive_contexts(
        machine, task, algorithms
    )


@fuzz(3)
@given(events=st.sampled_from([1500, 4000, 8000]), iterations=st.integers(1, 2))
def test_fuzz_long_tasks_with_contexts_learn_in_bounded_time(
    tmp_path: Path, events: int, iterations: int
) -> None:
    root = fresh(tmp_path, "long")
    path = root / "long.toml"
    path.write_text(long_task(events))
    argv = ["learn", str(path), "--runs", "1", "--iterations", str(iterations), "--no-progress",
            "--out", str(root / "out")]  # fmt: skip
    completed = run_command(argv, root)  # SUBPROCESS_TIMEOUT: quadratic took minutes
    assert completed.returncode == 0, completed.stderr
    strict_loads((root / "out" / "summary.json").read_text())


CONCURRENT = {
    "learn": ["learn", "grab-strut", "--runs", "20", "--iterations", "100", "--no-progress"],
    "reproduce": ["reproduce", "--runs", "20", "--iterations", "100", "--no-progress"],
    "compare": ["compare", "grab-strut", "--runs", "10", "--iterations", "50", "--no-progress"],
}
MARKS = {"learn": "summary.json", "reproduce": "summary.json", "compare": "compare.json"}


@fuzz(4)
@given(
    commands=st.lists(st.sampled_from(sorted(CONCURRENT)), min_size=2, max_size=3),
    seeds=st.lists(st.integers(0, 3), min_size=3, max_size=3),
    delays=st.lists(st.sampled_from([0.0, 0.05, 0.2, 0.5]), min_size=3, max_size=3),
)
def test_fuzz_concurrent_commands_on_one_folder(
    tmp_path: Path, commands: list[str], seeds: list[int], delays: list[float]
) -> None:
    """Commands started together on one --out: each either finishes or is refused in one line
    (the lock); the folder ends holding whole runs of commands that finished, nothing else."""
    import time

    root = fresh(tmp_path, "concurrent")
    out = root / "out"
    environment = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    processes = []
    for command, seed, delay in zip(commands, seeds, delays, strict=False):
        time.sleep(delay)
        argv = [*CONCURRENT[command], "--seed", str(seed), "--out", str(out)]
        processes.append(
            subprocess.Popen(
                [sys.executable, "-m", "im_drake.cli", *argv],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                env=environment,
            )
        )
    finished: dict[str, list[int]] = {}
    for command, seed, process in zip(commands, seeds, processes, strict=False):
        _, stderr = process.communicate(timeout=SUBPROCESS_TIMEOUT)
        if process.returncode == 0:
            finished.setdefault(MARKS[command], []).append(seed)
        else:
            check_printable_line(process.returncode, stderr)
            assert "another im-drake command is writing into this folder" in stderr, stderr
    assert finished  # the first to take the lock finishes
    assert ".checkpoint" not in os.listdir(out)
    if "summary.json" in finished:
        summary = strict_loads((out / "summary.json").read_text())
        assert summary["settings"]["seed"] in finished["summary.json"]
        assert (out / "curves.csv").is_file()
    if "compare.json" in finished:
        report = strict_loads((out / "compare.json").read_text())
        assert report["settings"]["seed"] in finished["compare.json"]
        assert (out / "compare.csv").is_file()

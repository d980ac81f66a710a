"""Hostile input, third round (issue 24): special files as inputs, long tasks with contexts, names
unsafe in file names and on a terminal, shared and full output folders, and the Python API's
arguments. Each test runs the CLI in-process (or the library call) and checks the one-line error
(exit 2, nothing written) or that the command works."""

from __future__ import annotations

import contextlib
import math
import os
import re
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest

from im_drake.cli import main
from im_drake.experiment import ExperimentSettings, Schedule
from im_drake.inputs import MAX_INPUT_BYTES
from im_drake.machine import MachineError, parse_state
from im_drake.machine_file import machine_from_dict, parse_machine
from im_drake.synthetic import long_task
from tests.im_drake.commands import assert_one_line_error, learn, machine_text, run


@contextlib.contextmanager
def deadline(seconds: int) -> Iterator[None]:
    """Fail (instead of hanging the suite) when the block takes longer than ``seconds``."""

    def expire(signum: int, frame: object) -> None:
        raise AssertionError(f"still running after {seconds} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


# -- rows 1 and 2: special files and sizes -----------------------------------------------------


@pytest.fixture
def fifo(tmp_path: Path) -> Path:
    path = tmp_path / "fifo.toml"
    os.mkfifo(path)
    return path


def test_a_fifo_as_the_machine_file_is_refused_at_once(tmp_path: Path, fifo: Path, capsys) -> None:
    with deadline(20):
        code, _, stderr = run(learn(fifo, tmp_path / "out"), capsys)
    assert_one_line_error(code, stderr, f"{fifo}: is a FIFO, not a regular file")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("option", ["--prior", "--truth"])
def test_a_fifo_as_prior_or_truth_is_refused_at_once(
    tmp_path: Path, fifo: Path, capsys, option: str
) -> None:
    path = tmp_path / "m.toml"
    path.write_text(machine_text())
    argv = ["compare", str(path), "--runs", "2", "--iterations", "3", "--no-progress",
            "--out", str(tmp_path / "out"), option, str(fifo)]  # fmt: skip
    with deadline(20):
        code, _, stderr = run(argv, capsys)
    assert_one_line_error(code, stderr, f"{fifo}: is a FIFO, not a regular file")
    assert not (tmp_path / "out").exists()


@pytest.mark.drake
def test_a_fifo_as_the_scenario_is_refused_at_once(tmp_path: Path, fifo: Path, capsys) -> None:
    pytest.importorskip("pydrake")
    argv = learn(Path("grab-strut-drake"), tmp_path / "out", "--env", "drake", "--scenario", fifo)
    with deadline(20):
        code, _, stderr = run([str(a) for a in argv], capsys)
    assert_one_line_error(code, stderr, f"{fifo}: is a FIFO, not a regular file")
    assert not (tmp_path / "out").exists()


def test_a_device_or_a_folder_as_the_machine_file_is_refused(tmp_path: Path, capsys) -> None:
    with deadline(20):
        code, _, stderr = run(learn(Path("/dev/zero"), tmp_path / "out"), capsys)
    assert_one_line_error(code, stderr, "/dev/zero: is a character device, not a regular file")
    code, _, stderr = run(learn(tmp_path, tmp_path / "out"), capsys)
    assert_one_line_error(code, stderr, f"{tmp_path}: is a folder, not a regular file")
    assert not (tmp_path / "out").exists()


def test_a_machine_file_beyond_the_size_limit_is_refused_naming_it(tmp_path: Path, capsys) -> None:
    path = tmp_path / "big.toml"
    with path.open("wb") as file:  # sparse: no disk space taken
        file.truncate(MAX_INPUT_BYTES + 1)
    code, _, stderr = run(learn(path, tmp_path / "out"), capsys)
    assert_one_line_error(code, stderr, f"{path}: ", "larger than the limit of 64 MiB")
    assert not (tmp_path / "out").exists()
    path.write_text(machine_text())
    assert main(learn(path, tmp_path / "out")) == 0


# -- row 3: long tasks with contexts -----------------------------------------------------------


class CountingList(list):
    """A list that counts the items read from it (by index, slice or iteration)."""

    reads = 0

    def __getitem__(self, index):
        item = super().__getitem__(index)
        CountingList.reads += len(item) if isinstance(index, slice) else 1
        return item

    def __iter__(self):
        for item in super().__iter__():
            CountingList.reads += 1
            yield item


def test_context_values_of_a_long_task_are_found_in_one_walk() -> None:
    """occurrence_contexts reads each algorithm of the task a bounded number of times: it never
    looks back along the task for each occurrence (linear, not quadratic, in its length)."""
    machine = parse_machine(long_task(3000))
    (task,) = machine.grammar.tasks()
    algorithms = CountingList(["B", *["A"] * 2999])
    CountingList.reads = 0
    contexts = machine.occurrence_contexts(task, algorithms)
    assert contexts == ("", *["after-B"] * 2999)
    assert CountingList.reads <= 2 * 3000
    # the last source to run decides: a value per occurrence, in a task with two sources
    two = parse_machine(long_task(5).replace('["s", ', '["s", "e1", "s", '))
    (task,) = two.grammar.tasks()
    assert two.occurrence_contexts(task, ["A", "B", "B", "A", "A", "A", "A"]) == (
        "", "after-A", "", *["after-B"] * 4)  # fmt: skip


def test_a_long_task_with_a_context_loads_and_learns_without_hanging(
    tmp_path: Path, capsys
) -> None:
    path = tmp_path / "long.toml"
    path.write_text(long_task(20_000))
    with deadline(60):  # quadratic: minutes; cubic: hours
        code, stdout, stderr = run(learn(path, tmp_path / "out"), capsys)
    assert code == 0, stderr
    assert "learned  J=" in stdout


# -- row 10: control and format characters in messages -----------------------------------------

UNSAFE = ["\x1b[2J", "\x0b", "\u2028", "\x85", "\u202e", "\x07", "\u200b"]
"""ESC (clears the screen), VT, LINE SEPARATOR, NEXT LINE, RIGHT-TO-LEFT OVERRIDE, BEL, ZERO WIDTH
SPACE: characters a terminal acts on, or that hide or reorder text."""


def assert_escaped(stderr: str) -> None:
    assert stderr.count("\n") == 1 and stderr.endswith("\n"), stderr
    assert all(c.isprintable() for c in stderr[:-1]), ascii(stderr)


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
    assert_escaped(stderr)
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
    assert_escaped(stderr)
    code, _, stderr = run(
        ["learn", "grab-strut", "--state", f"x{unsafe}", "--out", str(path)], capsys
    )
    assert code == 2 and "--state" in stderr, stderr
    assert_escaped(stderr)


# -- row 11: empty names -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("overrides", "fragment"),
    [
        ({"algorithm": '""'}, "[events.e1.algorithms.] algorithm name is empty"),
        ({"event": '""'}, "[events.] event id is empty"),
    ],
)
def test_an_empty_name_is_refused_naming_the_key(
    tmp_path: Path, capsys, overrides: dict[str, str], fragment: str
) -> None:
    path = tmp_path / "m.toml"
    text = machine_text(**overrides)
    path.write_text(text.replace('[""""]', '[""]'))
    code, _, stderr = run(learn(path, tmp_path / "out"), capsys)
    assert_one_line_error(code, stderr, fragment, "give it a name")
    assert not (tmp_path / "out").exists()


# -- row 12: one state parser ------------------------------------------------------------------


def test_one_state_parser_reads_names_then_ascii_indices() -> None:
    states = ("on", "off", "7")
    assert [parse_state(states, text) for text in ("on", "1", "7", "0", "2")] == [0, 1, 2, 0, 2]
    for text in ("²", "١", "-1", "3", "", " 1", "1.0", "٣"):  # '²'.isdigit(), '١' a digit
        with pytest.raises(MachineError, match=r"unknown environment state .* \(known: 0 \(on\)"):
            parse_state(states, text)
    assert parse_state(("lights-on", "lights-off"), "off", {"off": 1}) == 1


@pytest.mark.parametrize("command", ["learn", "compare", "verify"])
@pytest.mark.parametrize("option", ["--state", "--switch-to"])
def test_a_digit_that_is_not_an_ascii_digit_names_the_option(
    tmp_path: Path, capsys, command: str, option: str
) -> None:
    if command == "verify":
        pytest.importorskip("stormpy")
        if option == "--switch-to":
            pytest.skip("verify has no --switch-to")
    path = tmp_path / "m.toml"
    path.write_text(machine_text())
    argv = [command, str(path), "--out", str(tmp_path / "out"), option, "²"]
    if option == "--switch-to":
        argv += ["--switch-at", "2", "--iterations", "4"]
    code, _, stderr = run(argv, capsys)
    assert_one_line_error(code, stderr, f"{option}: unknown environment state '²' (known: 0 (on)")
    assert not (tmp_path / "out").exists()


# -- row 13: a prior row given twice; a negative stiffness -------------------------------------


def test_a_prior_row_given_twice_is_refused_naming_both_lines(tmp_path: Path, capsys) -> None:
    path = tmp_path / "m.toml"
    path.write_text(machine_text())
    prior = tmp_path / "prior.csv"
    prior.write_text(
        "event,algorithm,state,condition,model_point,model_bound\n"
        "e1,A,on,,0.9,0.8\ne1,B,on,,0.7,0.6\ne1,A,on,,0.2,0.1\n"
    )
    code, _, stderr = run(learn(path, tmp_path / "out", "--prior", str(prior)), capsys)
    assert_one_line_error(
        code, stderr, f"{prior}: line 4: e1 A in state 'on' is given twice (lines 2 and 4)"
    )
    assert not (tmp_path / "out").exists()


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


# -- row 15: the Python API's arguments --------------------------------------------------------


@pytest.mark.parametrize("document", [[], None, "text", 3])
def test_machine_from_something_not_a_table_is_a_machine_error(document: object) -> None:
    with pytest.raises(MachineError, match=r"<machine>: the document must be a table"):
        machine_from_dict(document)  # type: ignore[arg-type]


@pytest.mark.parametrize("text", [None, b"[machine]", 3])
def test_parse_machine_of_something_not_text_is_a_machine_error(text: object) -> None:
    with pytest.raises(MachineError, match=r"<machine>: the machine text must be a str"):
        parse_machine(text)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("arguments", "fragment"),
    [
        ({"runs": 2.5}, "runs must be a whole number >= 1, got 2.5"),
        ({"runs": True}, "runs must be a whole number >= 1, got True"),
        ({"iterations": 0}, "iterations must be a whole number >= 1, got 0"),
        ({"iterations": "10"}, "iterations must be a whole number >= 1, got '10'"),
        ({"seed": -1}, "seed must be a whole number >= 0, got -1"),
        ({"seed": 1.5}, "seed must be a whole number >= 0, got 1.5"),
        ({"forgetting": math.nan}, "forgetting factor must be in (0, 1], got nan"),
        ({"forgetting": 0.0}, "forgetting factor must be in (0, 1], got 0.0"),
        (
            {"iterations": 10, "schedule": Schedule.switch(0, 1, at=20)},
            "schedule: the state changes at iteration 21, after the last of 10 iterations",
        ),
        (
            {"iterations": 10, "schedule": Schedule.switch(0, 1, at=10)},
            "schedule: the state changes at iteration 11, after the last of 10 iterations",
        ),
    ],
)
def test_experiment_settings_refuse_what_the_cli_refuses(arguments: dict, fragment: str) -> None:
    with pytest.raises(ValueError) as raised:
        ExperimentSettings(**arguments)
    assert fragment in str(raised.value)


def test_experiment_settings_accept_what_the_cli_accepts() -> None:
    settings = ExperimentSettings(runs=1, iterations=10, schedule=Schedule.switch(0, 1, at=9))
    assert settings.schedule.states(10).tolist() == [0] * 9 + [1]
    assert ExperimentSettings.paper(runs=1, iterations=2).iterations == 2


@pytest.mark.parametrize(
    ("arguments", "fragment"),
    [((0, 1, 0), "the switch iteration must be >= 1, got 0"), ((0, 1, 2.5), "got 2.5")],
)
def test_a_switch_at_a_non_iteration_is_refused(arguments: tuple, fragment: str) -> None:
    with pytest.raises(ValueError, match=re.escape(fragment)):
        Schedule.switch(*arguments)

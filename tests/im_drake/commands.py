"""Helpers of the tests that run ``im-drake`` in this process and check what it prints: a small
machine file made from a template, a ``learn`` command line on it, the command's exit status and
output, the checks of a one-line error and of a printable line; a strict JSON reader and a
deadline for a block that could hang."""

from __future__ import annotations

import contextlib
import json
import signal
from collections.abc import Iterator
from pathlib import Path

from im_drake.cli import main

MACHINE = """
[machine]
name = "toy"
rho = {rho}
states = {states}

[events.{event}]
description = "move"
[events.{event}.algorithms.{algorithm}]
cost = {cost}
reliability = {reliability}
[events.{event}.algorithms.B]
cost = 0.2
reliability = {reliability}
{extra}
[grammar]
start = "{start}"
productions = [{{ lhs = "{start}", rhs = ["{event}"], p = 1.0 }}]
"""


def machine_text(**overrides: str) -> str:
    """The template :data:`MACHINE` with ``overrides`` of its fields."""
    fields = {
        "rho": "1.0",
        "states": '["on", "off"]',
        "event": "e1",
        "algorithm": "A",
        "cost": "0.1",
        "reliability": "[0.9, 0.8]",
        "extra": "",
        "start": "S",
    }
    return MACHINE.format(**{**fields, **overrides})


def run(argv: list[str], capsys) -> tuple[int, str, str]:
    """``im-drake argv`` in this process: its exit status, stdout and stderr."""
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_one_line_error(code: int, stderr: str, *fragments: str) -> None:
    """Exit status 2 and one line ``im-drake: error: ...`` holding every fragment."""
    assert code == 2, stderr
    assert stderr.startswith("im-drake: error: ") and stderr.count("\n") == 1, stderr
    assert "Traceback" not in stderr
    for fragment in fragments:
        assert fragment in stderr, stderr


def assert_printable_line(stderr: str) -> None:
    """One line, ending in its newline, every character of it printable (what a name held that a
    terminal acts on is shown escaped)."""
    assert stderr.count("\n") == 1 and stderr.endswith("\n"), ascii(stderr)
    assert all(c.isprintable() for c in stderr[:-1]), ascii(stderr)


def learn(path: Path, out: Path, *options: str) -> list[str]:
    """A short ``learn`` command line on the machine file ``path``."""
    return ["learn", str(path), "--runs", "2", "--iterations", "4", "--no-progress",
            "--out", str(out), *options]  # fmt: skip


def strict_loads(text: str) -> object:
    """``json.loads`` refusing NaN and the infinities, which strict JSON has not."""

    def refuse(constant: str) -> None:
        raise AssertionError(f"not strict JSON: {constant}")

    return json.loads(text, parse_constant=refuse)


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

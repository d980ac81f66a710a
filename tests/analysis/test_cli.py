"""The plug-in commands: every help page, and ``primitive`` end to end."""

from __future__ import annotations

import argparse

import pytest

from im_drake.cli import build_parser, main


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (commands,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(commands.choices)


def test_every_command_is_registered() -> None:
    assert set(_subcommands()) == {
        "reproduce", "learn", "compare", "analyze", "primitive", "report", "replay", "verify"
    }  # fmt: skip


@pytest.mark.parametrize("command", sorted(_subcommands()))
def test_help_pages_print_percent_signs_as_written(command: str, capsys) -> None:
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = capsys.readouterr().out
    assert "%%" not in text
    if command in ("primitive", "analyze"):
        assert "95% Wilson interval" in " ".join(text.split())


@pytest.mark.drake
def test_primitive_prints_the_reliability_with_its_interval(capsys) -> None:
    pytest.importorskip("pydrake")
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
    pytest.importorskip("pydrake")
    code = main(["primitive", *arguments, "--episodes", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err and err.startswith("im-drake: error:") and err.count("\n") == 1


COMMAND_MODULES = (
    "im_drake/cli.py",
    "im_drake/jobs.py",
    "analysis/cli.py",
    "systems/cli.py",
    "analysis/grab_strut/analyze.py",
    "analysis/grab_strut/primitive.py",
    "analysis/verify.py",
    "analysis/reactor/analyze.py",
    "analysis/reactor/primitive.py",
)
"""The modules of the commands (the core's, and those analysis and systems register): parse ->
one library call -> a printer."""


def test_no_command_function_is_over_sixty_lines() -> None:
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    long = {}
    for module in COMMAND_MODULES:
        for node in ast.walk(ast.parse((root / module).read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef) and node.end_lineno - node.lineno >= 60:
                long[f"{module}:{node.name}"] = node.end_lineno - node.lineno + 1
    assert long == {}

"""The plug-in commands (analysis.cli): every one registered, every help page, and no command
function over sixty lines."""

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

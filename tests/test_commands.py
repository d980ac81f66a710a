"""The plug-in commands: their help pages, the layers they respect, ``primitive`` end to end."""

from __future__ import annotations

import argparse
import ast
from pathlib import Path

import pytest

from im_drake.cli import build_parser, main

ROOT = Path(__file__).resolve().parent.parent


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (commands,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(commands.choices)


def test_every_command_is_registered() -> None:
    assert set(_subcommands()) == {"reproduce", "learn", "analyze", "primitive", "report", "replay"}


@pytest.mark.parametrize("command", sorted(_subcommands()))
def test_help_pages_print_percent_signs_as_written(command: str, capsys) -> None:
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = capsys.readouterr().out
    assert "%%" not in text
    if command in ("primitive", "analyze"):
        assert "95% Wilson interval" in " ".join(text.split())


def _imported_packages(path: Path) -> set[str]:
    packages = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            packages |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            packages.add(node.module.split(".")[0])
    return packages


@pytest.mark.parametrize(
    ("package", "forbidden"),
    [("im_drake", {"pydrake", "systems", "analysis"}), ("systems", {"analysis"})],
)
def test_layers_import_only_downwards(package: str, forbidden: set[str]) -> None:
    offenders = {
        path.relative_to(ROOT).as_posix(): sorted(_imported_packages(path) & forbidden)
        for path in sorted((ROOT / package).rglob("*.py"))
    }
    assert {name: found for name, found in offenders.items() if found} == {}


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
    ],
)
def test_primitive_rejects_bad_input_in_one_line(arguments: list[str], message: str, capsys):
    pytest.importorskip("pydrake")
    code = main(["primitive", *arguments, "--episodes", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err and err.startswith("im-drake: error:") and err.count("\n") == 1

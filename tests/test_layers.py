"""The layers: each package imports only the ones below it (docs/design.md, "Architecture")."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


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

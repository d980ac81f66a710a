"""The layers: each package imports only the ones below it (docs/design.md, "Architecture")."""

from __future__ import annotations

import ast
import graphlib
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


PACKAGES = ("im_drake", "systems", "analysis")


def _module_sources() -> dict[str, str]:
    """Source text of every module of the three packages, by dotted name (a package by its own)."""
    sources = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            sources[name] = path.read_text(encoding="utf-8")
    return sources


def import_graph(sources: dict[str, str]) -> dict[str, set[str]]:
    """Which of ``sources``' modules each one imports, read with ast.

    Every import statement counts: at module level, inside functions and methods, and under
    ``if TYPE_CHECKING:`` (a circle that only the type checker sees is still a circle). ``from
    package import name`` is an edge to the submodule ``package.name`` when there is one, else to
    the package itself; the implicit import of a module's parent packages is not an edge.
    """

    def known(name: str) -> str | None:
        while name and name not in sources:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for module, text in sources.items():
        is_package = any(other.startswith(f"{module}.") for other in sources)
        targets = set()
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.Import):
                targets |= {known(alias.name) for alias in node.names}
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = module.split(".")[: None if is_package else -1]
                    anchor = anchor[: len(anchor) - node.level + 1]
                    base = ".".join([*anchor, *([node.module] if node.module else [])])
                targets |= {known(f"{base}.{alias.name}") or known(base) for alias in node.names}
        graph[module] = {target for target in targets if target and target != module}
    return graph


def import_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of ``graph`` (its modules, the first repeated at the end), or None."""
    try:
        graphlib.TopologicalSorter(graph).prepare()
    except graphlib.CycleError as error:
        return list(error.args[1])
    return None


def test_no_import_circle() -> None:
    graph = import_graph(_module_sources())
    assert len(graph) > 40  # every module of the three packages was read
    assert import_cycle(graph) is None


@pytest.mark.parametrize(
    ("module", "added"),
    [
        ("im_drake.hierarchy", "\n\ndef _f() -> None:\n    from im_drake.learner import Learner\n"),
        (
            "im_drake.accelerated",
            "\nif TYPE_CHECKING:\n    from im_drake.schemes import Fu\n",
        ),
        ("im_drake.execution", "\nimport im_drake.checkpoint\n"),
        ("systems.grab_strut.scene", "\nfrom systems.grab_strut import station\n"),
        ("im_drake.hierarchy", "\nfrom .learner import Learner\n"),
        ("im_drake.machine", "\nfrom im_drake import Machine\n"),
    ],
)
def test_an_import_added_back_is_a_circle(module: str, added: str) -> None:
    sources = _module_sources()
    sources[module] += added
    cycle = import_cycle(import_graph(sources))
    assert cycle is not None and module in cycle


def _renames(path: Path) -> list[str]:
    """The calls in ``path`` that rename a file: ``os.replace``, ``os.rename``, ``shutil.move``,
    ``<path>.rename(target)`` and ``<path>.replace(target)`` (one argument and no keyword:
    ``str.replace`` takes two, ``dataclasses.replace`` keywords)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if not isinstance(node, ast.Call) or not isinstance(node.func, ast.Attribute):
            continue
        owner = node.func.value.id if isinstance(node.func.value, ast.Name) else None
        name = node.func.attr
        if (owner, name) in {("os", "replace"), ("os", "rename"), ("shutil", "move")} or (
            name in ("rename", "replace")
            and len(node.args) == 1
            and not node.keywords  # dataclasses.replace(instance, field=...)
            and owner not in ("os", "re", "dataclasses")
        ):
            found.append(f"{path.relative_to(ROOT).as_posix()}:{node.lineno}")
    return found


def test_only_the_publisher_renames_files_into_place() -> None:
    """One place publishes output (im_drake/publish.py, docs/design.md "Output folders"): no other
    module renames a file into place."""
    offenders = [
        call
        for package in PACKAGES
        for path in sorted((ROOT / package).rglob("*.py"))
        if path != ROOT / "im_drake" / "publish.py"
        for call in _renames(path)
    ]
    assert offenders == []
    assert _renames(ROOT / "im_drake" / "publish.py")  # the check sees renames


CASE_STUDIES = ("grab_strut", "reactor")
"""The case-study folders of systems/ and analysis/ (docs/design.md, "Two case studies")."""
REGISTERS_A_CASE_STUDY_S_COMMAND = {"systems/cli.py"}
"""Shared modules allowed to name a case study: ``replay`` is Grab-Strut's command."""


def _case_study_imports(path: Path) -> set[str]:
    """The case-study packages ``path`` imports (``systems.grab_strut``, ``analysis.reactor``)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        names = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module, *(f"{node.module}.{alias.name}" for alias in node.names)]
        for name in names:
            parts = name.split(".")
            if len(parts) > 1 and parts[0] in ("systems", "analysis") and parts[1] in CASE_STUDIES:
                found.add(".".join(parts[:2]))
    return found


def test_shared_modules_do_not_import_a_case_study() -> None:
    """What is shared (the top-level modules of systems/ and analysis/) works for any case study:
    it finds them through the registry, never by importing one, so a third touches nothing
    shared."""
    offenders = {
        path.relative_to(ROOT).as_posix(): sorted(_case_study_imports(path))
        for package in ("systems", "analysis")
        for path in sorted((ROOT / package).glob("*.py"))
        if path.relative_to(ROOT).as_posix() not in REGISTERS_A_CASE_STUDY_S_COMMAND
    }
    assert {name: found for name, found in offenders.items() if found} == {}
    assert _case_study_imports(ROOT / "systems" / "cli.py") == {"systems.grab_strut"}

"""Report notebooks: executed with nbclient from their jupytext sources, written as HTML.

The notebooks live in ``notebooks/`` as paired jupytext ``.py`` files (percent format, outputs
never committed). Each has one cell tagged ``parameters`` whose assignments set its sizes; a run
replaces them with the values given here (``small`` for the tests, ``full`` for the report).
"""

from __future__ import annotations

import ast
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jupytext
import nbformat
from nbclient import NotebookClient
from nbconvert import HTMLExporter

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
"""The notebooks of a source checkout (an editable install); ``notebook_paths`` takes another."""


SMALL_PARAMETERS: dict[str, dict[str, Any]] = {
    "01_paper_reproduction": {"runs": 6, "iterations": 60},
    "02_primitive_reliability": {"episodes": 4, "workers": 2},
    "03_learned_vs_optimal": {"runs": 2, "iterations": 6, "episodes": 3, "workers": 2},
}
"""Sizes for a quick end-to-end run (the tests, ``im-drake report --small``); the notebooks'
own parameter cells hold the full sizes."""


@dataclass(frozen=True)
class NotebookRun:
    name: str
    notebook: nbformat.NotebookNode
    html: Path | None


def notebook_paths(folder: Path | None = None) -> list[Path]:
    """The report notebooks in order (``01_...py``, ``02_...py``, ...)."""
    folder = folder or (Path("notebooks") if Path("notebooks").is_dir() else NOTEBOOKS)
    paths = sorted(folder.glob("[0-9][0-9]_*.py"))
    if not paths:
        raise ValueError(f"no report notebooks (NN_name.py) in {folder}: pass --notebooks DIR")
    return paths


def _parameters_cell(notebook: nbformat.NotebookNode) -> nbformat.NotebookNode:
    cells = [c for c in notebook.cells if "parameters" in c.get("metadata", {}).get("tags", [])]
    if len(cells) != 1:
        raise ValueError("a report notebook needs exactly one cell tagged 'parameters'")
    return cells[0]


def parameter_names(notebook: nbformat.NotebookNode) -> set[str]:
    """The names the notebook's ``parameters`` cell assigns."""
    return {
        target.id
        for node in ast.parse(_parameters_cell(notebook).source).body
        if isinstance(node, ast.Assign)
        for target in node.targets
        if isinstance(target, ast.Name)
    }


def with_parameters(notebook: nbformat.NotebookNode, values: Mapping[str, Any]) -> None:
    """Replace the assignments of the cell tagged ``parameters`` by ``values`` (known names)."""
    cell = _parameters_cell(notebook)
    known = parameter_names(notebook)
    unknown = set(values) - known
    if unknown:
        raise ValueError(f"unknown notebook parameter(s) {sorted(unknown)}; known: {sorted(known)}")
    lines = [line for line in cell.source.splitlines() if line.split("=")[0].strip() not in values]
    lines += [f"{name} = {value!r}" for name, value in values.items()]
    cell.source = "\n".join(lines)


def prepared_notebook(
    path: Path,
    parameters: Mapping[str, Any] | None = None,
    shared: Mapping[str, Any] | None = None,
) -> nbformat.NotebookNode:
    """The notebook read from its jupytext source with its parameters set (see run_notebook)."""
    notebook = jupytext.read(path)
    known = parameter_names(notebook)
    values = {name: value for name, value in (shared or {}).items() if name in known}
    with_parameters(notebook, {**values, **(parameters or {})})
    return notebook


def run_notebook(
    path: Path,
    parameters: Mapping[str, Any] | None = None,
    html_dir: Path | None = None,
    timeout: int = 3600,
    shared: Mapping[str, Any] | None = None,
) -> NotebookRun:
    """Execute one notebook (raises ``nbclient`` errors on a failing cell); write HTML if asked.

    ``parameters`` must all be names of the notebook's ``parameters`` cell; ``shared`` values
    are set only in the notebooks that declare them (e.g. ``cache_dir``, where the report's
    notebooks keep and share their Drake Monte Carlo and learning runs). ``timeout`` is per
    cell, in seconds.
    """
    notebook = prepared_notebook(path, parameters, shared)
    NotebookClient(
        notebook,
        timeout=timeout,
        kernel_name="python3",
        resources={"metadata": {"path": str(path.parent)}},
    ).execute()
    html = None
    if html_dir is not None:
        html_dir.mkdir(parents=True, exist_ok=True)
        body, _ = HTMLExporter().from_notebook_node(notebook)
        html = html_dir / f"{path.stem}.html"
        html.write_text(body, encoding="utf-8")
    return NotebookRun(path.stem, notebook, html)

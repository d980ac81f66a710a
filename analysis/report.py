"""Report notebooks: executed with nbclient from their jupytext sources, written as HTML, and
their tables, printed results and figures collected into ``results.md``.

The notebooks live in ``notebooks/`` as paired jupytext ``.py`` files (percent format, outputs
never committed). Each has one cell tagged ``parameters`` whose assignments set its sizes; a run
replaces them with the values given here (``small`` for the tests, ``full`` for the report).

The HTML reads as a report: the code is left out (the notebook is the source, named at the top
of the page, with the date, the versions and the settings of the run), the narrative, the printed
results, the tables and the figures stay; standard-error streams (progress bars, warnings) are
left out. :func:`results_markdown` gathers, from the executed notebooks, every Markdown table and
every printed result into one Markdown page with the date, versions and settings of the run that
produced them: ``im-drake report`` writes it as ``results.md`` next to the HTML.
"""

from __future__ import annotations

import ast
import base64
import copy
import platform
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import jupytext
import nbformat
from jupyter_client.manager import KernelManager
from nbclient import NotebookClient
from nbconvert import HTMLExporter

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
"""The notebooks of a source checkout (an editable install); ``notebook_paths`` takes another."""


SMALL_PARAMETERS: dict[str, dict[str, Any]] = {
    "01_paper_reproduction": {"runs": 6, "iterations": 60},
    "02_primitive_reliability": {"episodes": 4, "workers": 2},
    "03_learned_vs_optimal": {
        "runs": 2,
        "iterations": 6,
        "episodes": 3,
        "workers": 2,
        "compare_runs": 2,
        "prediction_runs": 20,
    },
    "04_reactor": {
        "episodes": 2,
        "workers": 2,
        "shortfall_episodes": 2,
        "distribution_free": False,
        "compare_runs": 1,
        "iterations": 6,
        "prediction_runs": 10,
    },
}
"""Sizes for a quick end-to-end run (the tests, ``im-drake report --small``); the notebooks'
own parameter cells hold the full sizes."""


VERSIONED_PACKAGES = ("im_drake", "numpy", "scipy", "numba", "drake", "cvxpy", "stormpy")
"""The distributions whose versions a report states (those installed)."""


@dataclass(frozen=True)
class NotebookRun:
    """One executed notebook: its outputs, the parameters cell it ran with and its HTML file."""

    name: str
    notebook: nbformat.NotebookNode
    html: Path | None
    settings: str = ""
    """The source of the notebook's ``parameters`` cell as executed (its sizes and seed), without
    the ``shared`` values (where the run kept its files)."""
    finished: datetime | None = None
    """When the execution ended (UTC)."""


def versions() -> dict[str, str]:
    """Python's and each installed :data:`VERSIONED_PACKAGES` distribution's version."""
    found = {"python": platform.python_version()}
    for name in VERSIONED_PACKAGES:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return found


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
    # The kernel is reached over local (IPC) sockets in a folder of its own, not TCP: no ports,
    # and no kernel warning about unencrypted TCP on every notebook's standard error.
    with tempfile.TemporaryDirectory(prefix="im-drake-kernel-") as sockets:
        kernel = KernelManager(kernel_name="python3", transport="ipc", ip=f"{sockets}/kernel")
        try:
            NotebookClient(
                notebook,
                km=kernel,
                timeout=timeout,
                resources={"metadata": {"path": str(path.parent)}},
            ).execute()
        finally:
            if kernel.has_kernel:
                kernel.shutdown_kernel()
    run = NotebookRun(
        path.stem,
        notebook,
        None,
        settings="\n".join(
            line
            for line in _parameters_cell(notebook).source.splitlines()
            if line.split("=")[0].strip() not in (shared or {})
        ),
        finished=datetime.now(UTC),
    )
    if html_dir is None:
        return run
    html_dir.mkdir(parents=True, exist_ok=True)
    html = html_dir / f"{path.stem}.html"
    html.write_text(report_html(run, f"notebooks/{path.name}"), encoding="utf-8")
    return NotebookRun(run.name, notebook, html, run.settings, run.finished)


def _provenance(run: NotebookRun, source: str) -> str:
    """Markdown: where the page comes from, when, with which versions and settings."""
    stamp = run.finished.strftime("%Y-%m-%d %H:%M UTC") if run.finished else "unknown date"
    packages = ", ".join(f"{name} {version}" for name, version in versions().items())
    settings = "; ".join(line.strip() for line in run.settings.splitlines() if line.strip())
    return (
        f"*Generated by `im-drake report` from `{source}` on {stamp} (the code is in the "
        f"notebook). Versions: {packages}. Settings: `{settings}`.*"
    )


def report_html(run: NotebookRun, source: str) -> str:
    """The executed notebook as an HTML report: a provenance line first, then the narrative,
    printed results, tables and figures, without the code and without standard-error streams."""
    notebook = copy.deepcopy(run.notebook)
    for cell in notebook.cells:
        if cell.cell_type == "code":
            cell.outputs = [o for o in cell.get("outputs", []) if o.get("name") != "stderr"]
    notebook.cells.insert(0, nbformat.v4.new_markdown_cell(_provenance(run, source)))
    exporter = HTMLExporter(exclude_input=True, exclude_input_prompt=True)
    exporter.exclude_output_prompt = True
    body, _ = exporter.from_notebook_node(notebook)
    return body


def _title(notebook: nbformat.NotebookNode, fallback: str) -> str:
    for cell in notebook.cells:
        if cell.cell_type == "markdown":
            for line in cell.source.splitlines():
                if line.startswith("# "):
                    return line[2:].strip()
    return fallback


FIGURES = "results-figures"
"""The folder beside ``results.md`` that holds its figures (``NN_name-K.png``)."""


def results_markdown(runs: Sequence[NotebookRun], size: str, figures: Path | None = None) -> str:
    """``results.md``: per notebook, its settings, then every Markdown table it displayed, every
    result it printed and, with ``figures`` (a folder beside ``results.md``), every figure it
    drew, in cell order; headed by the date, versions and ``size`` (a sentence saying at which
    sizes the notebooks ran).

    The figures are written as ``figures/NN_name-K.png`` (K from 1 in each notebook) and linked
    relative to ``results.md``; PNG files left in ``figures`` by an earlier report are removed
    first, so that the folder holds exactly this run's figures."""
    if figures is not None:
        figures.mkdir(parents=True, exist_ok=True)
        for stale in figures.glob("*.png"):
            stale.unlink()
    finished = [run.finished for run in runs if run.finished is not None]
    stamp = max(finished).strftime("%Y-%m-%d %H:%M UTC") if finished else "unknown date"
    packages = ", ".join(f"{name} {version}" for name, version in versions().items())
    lines = [
        "# Results",
        "",
        f"Written by `im-drake report` on {stamp} from the notebooks it executed; every number "
        f"below is an output of that run. {size}",
        "",
        f"Versions: {packages}.",
    ]
    for run in runs:
        title = _title(run.notebook, run.name)
        lines += ["", f"## {title}", "", f"`notebooks/{run.name}.py`, settings:", ""]
        lines += ["```python", run.settings.strip(), "```"]
        drawn = 0
        for cell in run.notebook.cells:
            if cell.cell_type != "code":
                continue
            for output in cell.get("outputs", []):
                data = output.get("data", {})
                if "text/markdown" in data:
                    lines += ["", data["text/markdown"].strip()]
                elif "image/png" in data and figures is not None:
                    drawn += 1
                    name = f"{run.name}-{drawn}.png"
                    (figures / name).write_bytes(base64.b64decode(data["image/png"]))
                    lines += ["", f"![{title}, figure {drawn}]({figures.name}/{name})"]
                elif output.get("output_type") == "stream" and output.get("name") == "stdout":
                    lines += ["", "```", output["text"].rstrip(), "```"]
    return "\n".join(lines) + "\n"

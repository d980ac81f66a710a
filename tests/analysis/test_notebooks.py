"""The report notebooks (notebooks/, run by analysis.report) run end to end at small sizes."""

from __future__ import annotations

import pytest

pytest.importorskip("nbclient")

from analysis.report import (  # noqa: E402
    NOTEBOOKS,
    SMALL_PARAMETERS,
    notebook_paths,
    prepared_notebook,
    run_notebook,
    with_parameters,
)


def test_every_notebook_has_small_sizes() -> None:
    assert sorted(p.stem for p in notebook_paths(NOTEBOOKS)) == sorted(SMALL_PARAMETERS)


@pytest.mark.parametrize("name", sorted(SMALL_PARAMETERS))
def test_notebook_runs(name: str, tmp_path, capfd) -> None:
    run = run_notebook(NOTEBOOKS / f"{name}.py", SMALL_PARAMETERS[name], html_dir=tmp_path)
    # The kernel (local sockets, not TCP) prints no transport warning.
    assert "without encryption" not in capfd.readouterr().err
    errors = [
        output
        for cell in run.notebook.cells
        if cell.cell_type == "code"
        for output in cell.get("outputs", [])
        if output.get("output_type") == "error"
    ]
    assert not errors
    images = sum(
        "image/png" in output.get("data", {})
        for cell in run.notebook.cells
        if cell.cell_type == "code"
        for output in cell.get("outputs", [])
    )
    assert images >= 2
    assert run.html.read_text().count("<img") >= 2


def test_unknown_parameters_are_rejected() -> None:
    import jupytext

    notebook = jupytext.read(NOTEBOOKS / "01_paper_reproduction.py")
    with pytest.raises(ValueError, match="unknown notebook parameter"):
        with_parameters(notebook, {"nonsense": 1})


def test_shared_parameters_reach_only_the_notebooks_that_declare_them() -> None:
    shared = {"cache_dir": "/tmp/report"}
    declared = {}
    for path in notebook_paths(NOTEBOOKS):
        text = "".join(cell.source for cell in prepared_notebook(path, shared=shared).cells)
        declared[path.stem] = "cache_dir = '/tmp/report'" in text
    assert declared == {
        "01_paper_reproduction": False,
        "02_primitive_reliability": True,
        "03_learned_vs_optimal": True,
        "04_reactor": True,
    }

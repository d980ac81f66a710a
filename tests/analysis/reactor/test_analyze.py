"""The reactor's analyze command (analysis.reactor.analyze): the agreement, the optimum, the
measured table and the table twin written on one episode per case."""

from __future__ import annotations

import json

import pytest

from analysis.agreement import ModelPrediction
from analysis.reactor import analyze as reactor_analyze
from im_drake.cli import main
from im_drake.machine_file import load_machine
from systems.reactor.primitives import all_cases

pytestmark = pytest.mark.drake


def test_analyze_writes_the_agreement_the_optimum_and_the_table_twin(tmp_path, monkeypatch):
    """The command's plumbing on one episode per case (the model replaced by a fixed point)."""

    def fixed(keys, scenario=None):
        return {key: ModelPrediction(point=0.5, bound=0.0, method="fixed") for key in keys}

    monkeypatch.setattr(reactor_analyze, "model_predictions", fixed)
    out, table = tmp_path / "out", tmp_path / "twin.toml"
    argv = ["analyze", "--machine", "reactor-drake", "--episodes", "1", "--out", str(out)]
    assert main([*argv, "--table", str(table), "--no-progress"]) == 0
    optimum = json.loads((out / "optimum.json").read_text())
    assert set(optimum["monte_carlo"]) == {"clean", "fouled"}
    for state in ("clean", "fouled"):
        assert optimum["storm_monte_carlo"][state]["J"] == pytest.approx(
            optimum["monte_carlo"][state]["J"]
        )
    rows = (out / "agreement.csv").read_text().splitlines()
    assert len(rows) == 1 + sum(c.event in ("estimate", "regulate") for c in all_cases())
    assert load_machine(table).name == "reactor-drake-table"
    assert "What the linear model leaves out" in (out / "agreement.md").read_text()
    measured = (out / "measured.csv").read_text().splitlines()
    assert measured[0].split(",") == list(reactor_analyze.MEASURED_COLUMNS)
    assert len(measured) == 1 + len(all_cases())

"""The agreement table's flags."""

from __future__ import annotations

import csv
import json
import math

import pytest

from analysis.agreement import (
    Learned,
    ModelPrediction,
    agreement_rows,
    markdown_table,
    write_csv,
)
from analysis.monte_carlo import Proportion


def test_flags_and_learned_columns(tmp_path) -> None:
    key_ok = ("e3", "M0", "lights-on", "")
    key_off = ("e2", "MSD4", "lights-off", "prior")
    models = {
        key_ok: ModelPrediction(point=0.86, bound=0.47, method="gaussian"),
        key_off: ModelPrediction(point=0.60, bound=0.99, method="quadrature", note="no bias"),
    }
    measured = {key_ok: Proportion(850, 1000), key_off: Proportion(400, 1000)}
    rows = agreement_rows(models, measured, {("e3", "M0", "lights-on"): Learned(0.84, 120.0)})
    ok, off = rows
    assert ok.agrees and ok.bound_holds and ok.learned_estimate == 0.84
    assert not off.agrees and not off.bound_holds and math.isnan(off.learned_estimate)
    table = markdown_table(rows)
    assert "NO: no bias" in table and "0.840 (120)" in table
    write_csv(rows, tmp_path / "agreement.csv")
    assert (tmp_path / "agreement.csv").read_text().startswith("event,algorithm,state")


def test_missing_model_and_bad_values_are_errors() -> None:
    with pytest.raises(ValueError, match="no model prediction"):
        agreement_rows({}, {("e1", "PI", "on", ""): Proportion(1, 2)})
    with pytest.raises(ValueError, match="outside"):
        ModelPrediction(point=1.2, bound=0.5, method="x")


@pytest.mark.drake
def test_analyze_writes_the_table_the_optima_and_the_storm_models(tmp_path, capsys) -> None:
    pytest.importorskip("pydrake")
    import stormpy

    from im_drake.cli import main

    out = tmp_path / "analyze"
    argv = ["analyze", "--episodes", "2", "--workers", "2", "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    stdout = capsys.readouterr().out
    assert "rows agree; the bound holds in" in stdout
    names = sorted(p.name for p in out.iterdir())
    assert names == [
        "agreement.csv",
        "agreement.md",
        "grab-strut-drake-lights-off.prism",
        "grab-strut-drake-lights-on.prism",
        "optimum.json",
    ]
    with (out / "agreement.csv").open() as handle:
        assert len(list(csv.DictReader(handle))) == 42
    optimum = json.loads((out / "optimum.json").read_text())
    for state in ("lights-on", "lights-off"):
        storm, enumerated = optimum["storm_monte_carlo"][state], optimum["monte_carlo"][state]
        assert storm["J"] == pytest.approx(enumerated["J"], abs=1e-9)
        assert "model" in optimum and state in optimum["model"]
        text = (out / f"grab-strut-drake-{state}.prism").read_text()
        assert "R_e2_MSD4_prior" in text and text.startswith("// MDP")
        stormpy.parse_prism_program(str(out / f"grab-strut-drake-{state}.prism"))

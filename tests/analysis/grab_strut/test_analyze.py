"""Grab-Strut's analyze command (analysis.grab_strut.analyze): the table, the optima and Storm's
models written, published with optimum.json last, the Monte Carlo read from a cache and a foreign
cache refused before any work; on a small constructed analysis, the optimum record, the files and
the printout; a table twin refused."""

from __future__ import annotations

import csv
import json
import os

import pytest

from analysis.agreement import ModelPrediction, agreement_rows
from analysis.grab_strut import analyze as grab_strut_analyze
from analysis.grab_strut import reliability as grab_strut
from analysis.grab_strut.analyze import GrabStrutAnalysis, print_analysis
from analysis.grab_strut.reliability import Optima
from analysis.monte_carlo import Proportion
from im_drake.cli import main
from im_drake.design import Design
from systems.case_study import NO_TASK
from systems.grab_strut.primitives import all_cases
from systems.grab_strut.scenario import GrabStrutScenario
from tests.im_drake.commands import assert_one_line_error, run

pytestmark = pytest.mark.drake


def test_analyze_writes_the_table_the_optima_and_the_storm_models(
    tmp_path, capsys, monkeypatch
) -> None:
    import stormpy

    out = tmp_path / "analyze"
    argv = ["analyze", "--episodes", "2", "--workers", "2", "--out", str(out), "--no-progress"]
    argv += ["--cache", str(tmp_path / "monte-carlo.npz")]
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

    # Run again (from the cache) and killed while its files move in: the earlier optimum.json,
    # the mark of a finished run, is gone before any new file lands beside it.
    moves: list[str] = []
    replace = os.replace

    def killed_at_the_second_move(source, target) -> None:
        moves.append(str(target))
        if len(moves) == 2:
            raise KeyboardInterrupt
        replace(source, target)

    monkeypatch.setattr(os, "replace", killed_at_the_second_move)
    assert main(argv) != 0
    assert len(moves) == 2 and not (out / "optimum.json").exists()


def test_analyze_reads_its_monte_carlo_from_a_cache_and_refuses_a_foreign_one(
    tmp_path, capsys, monkeypatch
) -> None:
    cases = all_cases()
    keys = [grab_strut.case_key(case) for case in cases]
    models = {key: ModelPrediction(0.5, 0.4, "synthetic") for key in keys}
    monkeypatch.setattr(grab_strut_analyze, "model_predictions", lambda cases, scenario: models)

    def measured_again(*args, **kwargs):
        raise AssertionError("work done that the cache (or its refusal) should have saved")

    monkeypatch.setattr(grab_strut, "monte_carlo", measured_again)
    cache = tmp_path / "monte-carlo.json"
    fingerprint = {
        "cases": [list(key) for key in keys],
        "trials": 7,
        "seed": 0,
        "scenario": repr(GrabStrutScenario()),
    }
    proportions = [
        {"successes": i % 8, "trials": 7, "mean_error": None, "faults": 0}
        for i in range(len(cases))
    ]
    cache.write_text(json.dumps({"fingerprint": fingerprint, "proportions": proportions}))
    out = tmp_path / "analyze"
    argv = ["analyze", "--episodes", "7", "--cache", str(cache), "--no-progress"]
    assert main([*argv, "--out", str(out)]) == 0
    with (out / "agreement.csv").open() as handle:
        successes = [int(row["mc_successes"]) for row in csv.DictReader(handle)]
    assert successes == [i % 8 for i in range(len(cases))]
    capsys.readouterr()
    cache.write_text("[]")
    # refused before work:
    monkeypatch.setattr(grab_strut_analyze, "model_predictions", measured_again)
    other = tmp_path / "other"
    code, _, err = run([*argv, "--out", str(other)], capsys)
    assert_one_line_error(code, err, f"{cache}: not a Monte Carlo cache of im-drake")
    assert not other.exists()


def _design(label: str, objective: float, reliability: float) -> Design:
    return Design(NO_TASK, (), reliability, 0.1, objective, label)


SMALL = GrabStrutAnalysis(
    rows=agreement_rows(
        {
            ("e4", "Paul", "lights-on", ""): ModelPrediction(0.5, 0.4, "m"),
            ("e3", "M0", "lights-off", ""): ModelPrediction(0.99, 0.05, "m"),
        },
        {
            ("e4", "Paul", "lights-on", ""): Proportion(5, 10),
            ("e3", "M0", "lights-off", ""): Proportion(1, 10),
        },
    ),
    optima=Optima(
        model={"lights-on": _design("e3(M0) e4", 0.2, 0.9), "lights-off": _design("A", 0.5, 0.6)},
        monte_carlo={
            "lights-on": _design("e3(M1) e4", 0.25, 0.85),
            "lights-off": _design("B", 0.6, 0.5),
        },
    ),
    storm={
        "lights-on": {"design": "e3(M1) e4", "J": 0.251, "R": 0.85},
        "lights-off": {"design": "B", "J": 0.6, "R": 0.5},
    },
    prism_files=["grab-strut-drake-lights-on.prism"],
)
"""An analysis of two rows (both bounds hold, one row agrees) and the optima of both states
(Storm's J apart from the enumeration's, to tell the two in the printout)."""


def test_the_optimum_record_holds_each_source_s_optimum_per_state(tmp_path) -> None:
    record = SMALL.optimum_record()
    assert record["model"] == {
        "lights-on": {"design": "e3(M0) e4", "J": 0.2, "R": 0.9},
        "lights-off": {"design": "A", "J": 0.5, "R": 0.6},
    }
    assert record["monte_carlo"]["lights-on"] == {"design": "e3(M1) e4", "J": 0.25, "R": 0.85}
    assert record["storm_monte_carlo"] is SMALL.storm
    written = SMALL.write(tmp_path)
    assert written == ["agreement.csv", "agreement.md", "optimum.json", *SMALL.prism_files]
    assert json.loads((tmp_path / "optimum.json").read_text()) == record
    assert (tmp_path / "agreement.md").read_text() == SMALL.table + "\n"
    with (tmp_path / "agreement.csv").open() as handle:
        assert [row["event"] for row in csv.DictReader(handle)] == ["e4", "e3"]


def test_the_printed_analysis_counts_the_agreeing_rows_and_gives_each_state_s_optima(
    capsys,
) -> None:
    print_analysis(SMALL)
    lines = capsys.readouterr().out.splitlines()
    agreeing = sum(row.agrees for row in SMALL.rows)
    holding = sum(row.bound_holds for row in SMALL.rows)
    assert (agreeing, holding) == (1, 2)  # the second row: 1/10 against 0.99, bound 0.05
    assert lines[-3] == "1/2 rows agree; the bound holds in 2/2"
    assert lines[-2] == (
        "optimum, lights-on: model e3(M0) e4 (J=0.200); Monte Carlo e3(M1) e4 (J=0.250); "
        "Storm on the Monte Carlo e3(M1) e4 (J=0.251)"
    )
    assert lines[-1].startswith("optimum, lights-off: model A (J=0.500); Monte Carlo B")


def test_analyze_refuses_a_table_twin_for_grab_strut(tmp_path, capsys, monkeypatch) -> None:
    def analyzed(*args, **kwargs):
        raise AssertionError("work done that the refusal should have saved")

    monkeypatch.setattr(grab_strut_analyze, "analyze_grab_strut", analyzed)
    out = tmp_path / "out"
    argv = ["analyze", "--table", str(tmp_path / "twin.toml"), "--out", str(out)]
    code, _, err = run(argv, capsys)
    assert_one_line_error(code, err)
    assert err.startswith("im-drake: error: --table: only the reactor's table twin is written")
    assert not out.exists()

"""A run's files (im_drake.results): strict JSON, curves.csv quoting names that hold commas, quotes
and percents, and the phase reports computed once per result."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from im_drake.experiment import ExperimentSettings, run_experiment
from im_drake.machine_file import MAX_RHO, load_machine
from im_drake.results import strict_json
from tests.im_drake.commands import learn, machine_text, run, strict_loads


def test_phase_reports_are_computed_once_per_result(monkeypatch) -> None:
    from im_drake import results

    machine = load_machine()
    result = run_experiment(machine, ExperimentSettings.paper(runs=2, iterations=4))
    calls = []
    original = results.learned_probabilities
    monkeypatch.setattr(
        results, "learned_probabilities", lambda *a: calls.append(1) or original(*a)
    )
    first = results.phase_reports(result)
    assert results.phase_reports(result) == first and len(calls) == 2  # two phases, once each
    other = run_experiment(machine, ExperimentSettings.paper(runs=2, iterations=4, seed=1))
    results.phase_reports(other)
    assert len(calls) == 4


def test_json_outputs_are_strict(tmp_path: Path, capsys) -> None:
    document = {"a": math.nan, "b": [math.inf, -math.inf, 1.5], "c": {"d": 2, "e": True}}
    assert strict_loads(strict_json(document)) == {
        "a": None,
        "b": [None, None, 1.5],
        "c": {"d": 2, "e": True},
    }
    path = tmp_path / "m.toml"
    path.write_text(machine_text(rho=str(MAX_RHO), cost="1e6"))
    out = tmp_path / "out"
    # one run: every standard error is NaN; rho at its limit: J near 1e12
    code, _, stderr = run([*learn(path, out), "--runs", "1"], capsys)
    assert code == 0, stderr
    summary = strict_loads((out / "summary.json").read_text())
    assert summary["machine"]["rho"] == MAX_RHO
    assert all(row["cost_se"] is None for row in summary["final"]["shared"])


def test_curves_csv_quotes_names_holding_commas_quotes_and_percents(tmp_path: Path, capsys) -> None:
    path = tmp_path / "quoted.toml"
    text = machine_text(event='"e,1%"', algorithm='"A\\"%sx"', states='["on,%d", "off"]')
    path.write_text(text.replace('[""e,1%""]', '["e,1%"]'))  # the production names the event
    out = tmp_path / "out"
    code, _, stderr = run(learn(path, out, "--observed"), capsys)
    assert code == 0, stderr
    with (out / "curves.csv").open(encoding="utf-8", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 4 * 2 * 3  # 4 iterations x 2 states x (2 algorithms + 1 production)
    assert {(row["decision"], row["alternative"]) for row in rows} == {
        ("e,1%", 'A"%sx'),
        ("e,1%", "B"),
        ("S", "S -> e,1%"),
    }
    assert {row["state"] for row in rows} == {"on,%d", "off"}


def test_the_phases_are_the_schedules_within_the_iterations() -> None:
    from types import SimpleNamespace

    from im_drake.experiment import Schedule
    from im_drake.results import Phase, phases

    def of(schedule: Schedule, iterations: int) -> list[Phase]:
        settings = ExperimentSettings(runs=1, iterations=iterations, schedule=schedule)
        return phases(SimpleNamespace(settings=settings))  # type: ignore[arg-type]

    assert of(Schedule.constant(1), 5) == [Phase(1, 5, 1)]
    assert of(Schedule.switch(0, 1, at=3), 6) == [Phase(1, 3, 0), Phase(4, 6, 1)]
    three = Schedule(changes=((1, 0), (3, 1), (5, 0)))
    assert of(three, 6) == [Phase(1, 2, 0), Phase(3, 4, 1), Phase(5, 6, 0)]

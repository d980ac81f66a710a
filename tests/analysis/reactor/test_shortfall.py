"""Where the reactor's model falls short (analysis.reactor.shortfall): the part of the regulation
spec the model misses, against Drake's episodes; the worst part, which rows are measured and with
which seeds, and the table."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from analysis.reactor import shortfall
from analysis.reactor.shortfall import Shortfall, shortfall_markdown, shortfalls
from systems.reactor.scenario import ReactorScenario

pytestmark = pytest.mark.drake

SCENARIO = ReactorScenario()


def test_the_shortfall_names_the_part_the_model_misses() -> None:
    """LQR after the Kalman filter, clean: the model's final band and product band agree with
    Drake's episodes, its probability of staying below the safety limit is far lower (its spread
    of T_R after the set point step too wide); the spec's probability is at most each part's."""
    from analysis.reactor.models import regulate_prediction, regulation_parts

    model = regulation_parts(SCENARIO, 0, "LQR", "KF")
    point = regulate_prediction(SCENARIO, 0, "LQR", "KF").point
    assert point <= min(model[p] for p in ("final band", "safety limit", "product band")) + 1e-3
    row = AgreementRowStub(event="regulate", algorithm="LQR", state="clean", condition="KF")
    (found,) = shortfalls([row], SCENARIO, seed=0, episodes=12)
    assert found.worst_part == "safety limit"
    assert found.drake["safety limit"] - found.model["safety limit"] > 0.3
    assert abs(found.drake["final band"] - found.model["final band"]) < 0.2
    assert abs(found.model["mean there"] - found.drake["mean there"]) < 0.5
    assert found.model["spread there"] > 2 * found.drake["spread there"]
    assert "| LQR after KF, clean |" in shortfall_markdown([found])


@dataclass(frozen=True)
class AgreementRowStub:
    """The fields of an agreement row the shortfall reads (a rejected row)."""

    event: str
    algorithm: str
    state: str
    condition: str
    model_point: float = 0.38
    mc_estimate: float = 0.85
    agrees: bool = False


MODEL = {
    "final band": 0.10,
    "safety limit": 0.90,
    "product band": 0.95,
    "binding sample": 4.0,
    "mean there": 135.42,
    "spread there": 0.61,
}
"""A model's figures for a rejected row: its final band far below Drake's (0.5 under), its safety
limit above it (0.4 over), its product band close (0.05 over)."""
DRAKE = {
    "final band": 0.60,
    "safety limit": 0.50,
    "product band": 0.90,
    "mean there": 135.38,
    "spread there": 0.25,
}
"""Drake's figures for the same row."""


def test_the_worst_part_is_the_one_farthest_from_drake_s_either_way() -> None:
    row = AgreementRowStub("regulate", "LQR", "clean", "KF")
    assert Shortfall(row, MODEL, DRAKE, 12, 0.5 / 60).worst_part == "final band"
    below = {**DRAKE, "safety limit": 0.20}  # the model now 0.70 over Drake's
    assert Shortfall(row, MODEL, below, 12, 0.5 / 60).worst_part == "safety limit"


def test_only_the_regulation_rows_that_disagree_are_measured(monkeypatch) -> None:
    """The rows that agree, and the estimate and tuned-regulation rows, are left out; a measured
    row's model is asked in the row's state index, its Drake episodes drawn from (seed, the row's
    number, the episode) at the model's binding sample."""
    asked = []

    def model(scenario, state, controller, estimator):
        asked.append(("model", state, controller, estimator))
        return {**MODEL, "binding sample": 4.0 + state}

    def drake(stations, state, seeds, controller, estimator, sample):
        asked.append(("drake", state, [s.entropy for s in seeds], controller, estimator, sample))
        return DRAKE

    monkeypatch.setattr(shortfall.models, "regulation_parts", model)
    monkeypatch.setattr(shortfall, "regulation_parts", drake)
    rows = [
        AgreementRowStub("regulate", "LQR", "clean", "KF", agrees=True),
        AgreementRowStub("estimate", "KF", "fouled", "TC"),
        AgreementRowStub("regulate-tuned", "PI-ZN", "clean", "KF"),
        AgreementRowStub("regulate", "MPC", "fouled", "UKF"),
    ]
    (found,) = shortfalls(rows, SCENARIO, seed=7, episodes=2)
    assert asked == [
        ("model", 1, "MPC", "UKF"),
        ("drake", 1, [[7, 3, 0], [7, 3, 1]], "MPC", "UKF", 5),
    ]
    assert (found.row, found.drake, found.episodes) == (rows[3], DRAKE, 2)
    assert found.sample_period == SCENARIO.sample_period


def test_the_shortfall_table_has_a_row_per_shortfall_under_its_header() -> None:
    assert shortfall_markdown([]) == "No regulation row is rejected."
    row = AgreementRowStub("regulate", "LQR", "clean", "KF")
    table = shortfall_markdown([Shortfall(row, MODEL, DRAKE, 12, 0.5 / 60)]).splitlines()
    assert "fraction of 12 Drake episodes" in table[0] and table[1] == ""
    header, rule, line = table[2:]
    assert line == (
        "| LQR after KF, clean | 0.380 | 0.850 | 0.100 / 0.600 | 0.900 / 0.500 | 0.950 / 0.900 "
        "| 2.0 | 135.42 / 135.38 | 0.61 / 0.25 | final band |"
    )
    assert header.count("|") == rule.count("|") == line.count("|")

"""The reactor's model-based analysis: the linear model against the station, the Riccati and
Lyapunov solutions, the box probabilities, the table twin and the analyze command."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from analysis.agreement import ModelPrediction
from analysis.monte_carlo import Proportion
from analysis.reactor import analyze as reactor_analyze
from analysis.reactor.measure import reliability_table
from analysis.reactor.models import (
    LinearReactor,
    box_probabilities,
    control_law,
    estimate_prediction,
    riccati_covariance,
    stationary_covariance,
)
from analysis.reactor.table import table_machine_text
from im_drake.cli import main
from im_drake.machine_file import load_machine
from systems.reactor.estimators import FilterModel
from systems.reactor.primitive_specs import STATE_NAMES
from systems.reactor.primitives import all_cases
from systems.reactor.scenario import ReactorScenario
from systems.reactor.station import ReactorEpisode, ReactorStation, episode_samples

pytestmark = pytest.mark.drake

SCENARIO = ReactorScenario()


@pytest.mark.parametrize("controller", ["LQR"])
def test_the_linear_model_s_mean_trajectory_is_the_station_s(controller: str) -> None:
    """With no noise and the nominal inlet the station's T_R and the linear model's agree within
    0.1 K over observe and regulate windows (the rest is the linearisation and the quantiser).
    The MPC's active safety constraint and the PI's anti-windup switching, which the model leaves
    out, make those two differ by 0.3-0.4 K (measured)."""
    linear = LinearReactor(SCENARIO, 0)
    model = linear.simulate(np.zeros(linear.draws), "both", "KF", control_law(SCENARIO, controller))
    station = ReactorStation(SCENARIO, "both", "KF")
    samples = episode_samples(SCENARIO)
    station.start(ReactorEpisode(False, 5.1, 130.0, 0.0, np.zeros(samples), np.zeros(samples)))
    station.open_loop(SCENARIO.estimate.heat)
    observe = station.run(SCENARIO.estimate.duration)
    if controller == "MPC":
        station.start_controller("MPC")
    else:
        from systems.reactor.controllers import PI_TUNINGS

        kind = "LQR" if controller == "LQR" else "PI"
        station.start_controller(kind, PI_TUNINGS.get(controller))
    spec = SCENARIO.regulate
    regulate = station.run(spec.duration, SCENARIO.samples(spec.duration) // 2, spec.load_step)
    simulated = np.concatenate([observe.states[:, 2], regulate.states[:, 2]])
    assert np.max(np.abs(simulated - model["T_R"])) < 0.1


def test_the_riccati_covariance_is_the_limit_of_filterpy_s_recursion() -> None:
    model = FilterModel(SCENARIO, "both")
    kf = KalmanFilter(dim_x=model.size, dim_z=2)
    kf.F, kf.H, kf.Q, kf.R = (
        model.transition,
        model.output,
        model.process_noise,
        (model.measurement_noise),
    )
    kf.P = model.initial_covariance.copy()
    for _ in range(3000):
        kf.predict()
        kf.update(np.zeros(2))
    kf.predict()
    assert np.allclose(riccati_covariance(SCENARIO, "both"), kf.P, rtol=1e-6, atol=1e-9)


def test_the_stationary_covariance_solves_lyapunov_s_equation() -> None:
    a, noise = np.array([[0.9, 0.1], [0.0, 0.5]]), np.diag([0.2, 0.3])
    x = stationary_covariance(a, noise)
    assert np.allclose(x, a @ x @ a.T + noise)
    assert stationary_covariance(np.array([[0.6]]), np.array([[1.0]]))[0, 0] == pytest.approx(
        1 / (1 - 0.36)
    )


def test_box_probabilities_bracket_and_drop_only_slack_samples() -> None:
    mean, covariance = np.zeros(3), np.diag([1.0, 1.0, 1e-6])
    lower, upper = np.array([-2.0, -1.0, -1.0]), np.array([2.0, 1.0, 1.0])
    point, certified, free = box_probabilities(mean, covariance, lower, upper)
    exact = (math.erf(2 / math.sqrt(2))) * math.erf(1 / math.sqrt(2))
    assert point == pytest.approx(exact, abs=2e-4)
    assert free <= certified <= point
    # the third sample is slack (a 1e-3 sd against a unit interval): left out at no cost
    assert certified == pytest.approx(point, abs=1e-12)


def test_the_estimate_model_predicts_the_thermocouple_s_offset_failure() -> None:
    clean = estimate_prediction(SCENARIO, 0, "KF", "TC")
    fouled = estimate_prediction(SCENARIO, 1, "KF", "TC")
    assert clean.point > 0.99 and fouled.point < 0.05
    assert clean.bound <= clean.point and clean.distribution_free <= clean.point


def test_the_table_twin_carries_the_measured_reliabilities(tmp_path) -> None:
    measured = {}
    for index, case in enumerate(all_cases()):
        key = (case.event, case.algorithm, STATE_NAMES[case.state], case.condition)
        measured[key] = Proportion(index % 5, 4)
    machine = load_machine("reactor-drake")
    text = table_machine_text(measured, 4, 7)
    assert "4 episodes per case" in text and "seed 7" in text
    path = tmp_path / "twin.toml"
    path.write_text(text)
    twin = load_machine(path)
    regulate = twin.event("regulate").algorithms[0]
    index = [
        c
        for c in all_cases()
        if (c.event, c.algorithm, c.state, c.condition) == ("regulate", regulate.name, 1, "KF")
    ]
    assert index
    table = reliability_table({k: p.estimate for k, p in measured.items()}, machine)
    assert table[("sense", "TC", 0, "")] == 1.0
    assert len(table) == len(measured) + 6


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


def test_primitive_measures_a_reactor_case(capsys) -> None:
    argv = ["primitive", "estimate", "KF", "--machine", "reactor-drake", "--state", "fouled"]
    assert main([*argv, "--condition", "TC", "--episodes", "2", "--no-progress"]) == 0
    assert "estimate KF (fouled, sensors TC): R = 0.000" in capsys.readouterr().out
    assert main([*argv, "--condition", "nowhere", "--episodes", "2"]) == 2
    assert "needs a sensors among" in capsys.readouterr().err
    assert main(["primitive", "e1", "PI", "--condition", "KF", "--episodes", "1"]) == 2
    assert "--condition applies to the reactor" in capsys.readouterr().err

"""The reactor's linear models (analysis.reactor.models): the mean trajectory against the station,
the Riccati and Lyapunov solutions, the box probabilities, and the estimate model's thermocouple
offset failure."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from analysis.reactor.models import (
    LinearReactor,
    box_probabilities,
    control_law,
    estimate_prediction,
    riccati_covariance,
    stationary_covariance,
)
from systems.reactor.estimators import FilterModel
from systems.reactor.scenario import ReactorScenario
from systems.reactor.station import ReactorEpisode, ReactorStation, episode_samples

pytestmark = pytest.mark.drake

SCENARIO = ReactorScenario()


def test_the_linear_model_s_mean_trajectory_is_the_station_s() -> None:
    """With no noise and the nominal inlet the station's T_R and the linear model's agree within
    0.1 K over observe and regulate windows under the LQR (the rest is the linearisation and the
    quantiser). The MPC's active safety constraint and the PI's anti-windup switching, which the
    model leaves out, make those two differ by 0.3-0.4 K (measured)."""
    linear = LinearReactor(SCENARIO, 0)
    model = linear.simulate(np.zeros(linear.draws), "both", "KF", control_law(SCENARIO, "LQR"))
    station = ReactorStation(SCENARIO, "both", "KF")
    samples = episode_samples(SCENARIO)
    station.start(ReactorEpisode(False, 5.1, 130.0, 0.0, np.zeros(samples), np.zeros(samples)))
    station.open_loop(SCENARIO.estimate.heat)
    observe = station.run(SCENARIO.estimate.duration)
    station.start_controller("LQR")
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

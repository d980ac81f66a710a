"""The reactor's state estimators (systems.reactor.estimators): filterpy's filters, the moving
average's window, the Kalman filter's spec on the station, the thermocouple's unobservable offset,
and the batch unscented filter against filterpy's stock filter."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter

from im_drake.machine_file import load_machine
from systems.reactor.environment import ReactorEnvironment
from systems.reactor.estimators import FilterModel, KalmanEstimator, UnscentedEstimator
from systems.reactor.primitive_specs import CLEAN, FOULED
from systems.reactor.scenario import ReactorScenario
from systems.reactor.station import ReactorStation, sample_episode
from tests.systems.reactor.episodes import observe, rk4_reference

pytestmark = pytest.mark.drake

SCENARIO = ReactorScenario()


@pytest.fixture(scope="module")
def station() -> ReactorStation:
    return ReactorStation(SCENARIO, "both", "KF")


def test_the_filters_are_filterpy_s() -> None:
    assert isinstance(KalmanEstimator(SCENARIO, "both").filter, KalmanFilter)
    assert isinstance(UnscentedEstimator(SCENARIO, "TC").filter, UnscentedKalmanFilter)


def test_the_moving_average_is_the_mean_of_the_last_readings() -> None:
    station = ReactorStation(SCENARIO, "TC", "MA")
    station.start(sample_episode(np.random.default_rng(3), SCENARIO, False))
    station.open_loop(SCENARIO.estimate.heat)
    readings, estimates = [], []
    measurement = station.diagram.GetOutputPort("measurement")
    for k in range(8):
        station.simulator.AdvanceTo(k * SCENARIO.sample_period - 1e-9 if k else 0.0)
        readings.append(measurement.Eval(station.context)[0])
        station.simulator.AdvanceTo(k * SCENARIO.sample_period + 1e-9)
        estimates.append(station.estimate()[2])
    window = SCENARIO.estimate.window
    expected = [np.mean(readings[max(0, k - window + 1) : k + 1]) for k in range(8)]
    assert estimates == pytest.approx(expected, abs=1e-9)


def test_the_kalman_filter_meets_its_spec_with_both_sensors(station: ReactorStation) -> None:
    """RMS(T̂_R - T_R) over the observe window within eps (K), in three clean episodes."""
    for seed in range(3):
        log = observe(station, CLEAN, seed)
        error = np.sqrt(np.mean((log.estimates[:, 2] - log.states[:, 2]) ** 2))
        assert error <= SCENARIO.estimate.eps


def test_a_fouled_thermocouple_alone_biases_every_estimator() -> None:
    """The offset (about 0.6 K) is not observable from the thermocouple alone."""
    environment = ReactorEnvironment(load_machine("reactor-drake"))
    for estimator in ("MA", "KF", "UKF"):
        context = environment.start_episode(FOULED, None, np.random.default_rng(1))
        environment.execute(FOULED, "sense", "TC", context)
        outcome = environment.execute(FOULED, "estimate", estimator, context)
        assert not outcome.success and outcome.error > SCENARIO.estimate.eps


@pytest.mark.parametrize("sensors", ["TC", "RTD", "both"])
def test_the_batch_unscented_filter_is_filterpy_s_stock_filter(sensors: str) -> None:
    """40 samples of readings and heat through the station's filter and through filterpy's own
    UnscentedKalmanFilter (its loops over the sigma points, scipy's Cholesky, the model's RK4 on
    plain floats per sigma point): the same means and covariances to 1e-9 relative."""
    model = FilterModel(SCENARIO, sensors)
    estimator = UnscentedEstimator(SCENARIO, sensors)

    def fx(z: np.ndarray, dt: float, heat: float) -> np.ndarray:
        out = np.array(z, dtype=float)
        point = model.point
        out[:4] = rk4_reference(
            z[:4].tolist(), point.feed, heat, point.inlet_concentration, float(z[4]), dt
        )
        if model.lag is not None:
            out[model.lag] = model.rtd_a * z[model.lag] + (1.0 - model.rtd_a) * z[2]
        return out

    n = model.size
    stock = UnscentedKalmanFilter(
        dim_x=n,
        dim_z=len(model.output),
        dt=SCENARIO.sample_period,
        hx=model.hx,
        fx=fx,
        points=MerweScaledSigmaPoints(n, alpha=1.0, beta=2.0, kappa=0.0),
    )
    stock.Q, stock.R = model.process_noise, model.measurement_noise
    stock.x, stock.P = model.prior.copy(), model.initial_covariance.copy()
    state = estimator.initial_state()
    rng = np.random.default_rng(2)
    for k in range(40):
        heat = -4500.0 + 800.0 * rng.standard_normal()
        readings = model.prior[2] + 0.5 * np.sin(k / 5) + rng.normal(0.0, 0.1, 2)
        state = estimator.step(state, readings, heat, started=k > 0)
        if k > 0:
            stock.predict(heat=heat)
        else:
            stock.sigmas_f = stock.points_fn.sigma_points(stock.x, stock.P)
        stock.update(model.measurements(readings))
        assert state[:n] == pytest.approx(stock.x, rel=1e-9, abs=1e-12)
        covariance = state[n:].reshape(n, n)
        assert np.max(np.abs(covariance - stock.P)) <= 1e-9 * np.max(np.abs(stock.P))

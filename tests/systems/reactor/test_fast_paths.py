"""The reactor's fast paths give the answers of the paths they replace: the MPC's QP compiled once
(:class:`ParametricQP`) against cvxpy's own ``problem.solve``, and the unscented filter with its
sigma points through the model at once against filterpy's stock filter, per sigma point."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from systems.reactor.controllers import MPCController, ParametricQP
from systems.reactor.estimators import FilterModel, UnscentedEstimator
from systems.reactor.plant import cstr_derivatives, rk4_points
from systems.reactor.scenario import ReactorScenario

pytestmark = pytest.mark.drake

SCENARIO = ReactorScenario()


def test_the_compiled_qp_gives_cvxpy_s_answers_with_and_without_active_constraints() -> None:
    """80 MPC problems about the operating point: the first move agrees with cvxpy's solve to
    1e-7 (units of 1000 kJ/h, so 1e-4 kJ/h), every move to 1e-6; the draws put some problems
    on the heat limits and some on the safety ceiling, so that both constraint sets are met."""
    mpc = MPCController(SCENARIO)
    point = mpc.model.point
    low, high = ((limit - point.heat) / mpc.SCALE for limit in SCENARIO.operation.heat_range)
    free, g = mpc.prediction
    rng = np.random.default_rng(0)
    at_limits = at_ceiling = 0
    for _ in range(80):
        estimate = np.concatenate([point.state, [point.inlet_temperature]])
        estimate += rng.normal(0.0, [0.05, 0.05, 1.5, 3.0, 3.0])
        setpoint = 135.0 + rng.normal(0.0, 1.0)
        theta = mpc.parameters(estimate, setpoint, point.heat + rng.normal(0.0, 2000.0))
        fast = mpc.qp.solve(theta)
        reference = mpc.qp.solve_through_cvxpy(theta)
        assert abs(fast[0] - reference[0]) <= 1e-7
        assert np.max(np.abs(fast - reference)) <= 1e-6
        at_limits += bool(np.any(np.isclose(reference, low) | np.isclose(reference, high)))
        predicted = theta[: len(free)] + g @ reference
        at_ceiling += bool(np.any(predicted >= theta[-1] - 1e-6))
    assert at_limits >= 5 and at_ceiling >= 5


def test_without_data_updates_each_solve_builds_its_solver() -> None:
    """Where Clarabel refuses a data update (its presolve removed rows) each solve builds the
    solver afresh, with the same answers."""
    mpc = MPCController(SCENARIO)
    point = mpc.model.point
    estimate = np.concatenate([point.state, [point.inlet_temperature]]) + 1.0
    theta = mpc.parameters(estimate, 135.0, point.heat)
    updated = mpc.qp.solve(theta)
    mpc.qp._updates = False
    first = mpc.qp._solver
    assert mpc.qp.solve(theta) == pytest.approx(updated, abs=1e-9)
    assert mpc.qp._solver is not first


def test_a_parameter_in_the_qp_s_matrices_is_refused() -> None:
    x, gain = cp.Variable(2), cp.Parameter(nonneg=True)
    problem = cp.Problem(cp.Minimize(cp.sum_squares(x)), [gain * x[0] >= 1.0])
    with pytest.raises(ValueError, match="moves the QP's P or A"):
        ParametricQP(problem, [gain], x)


def test_an_infeasible_qp_is_a_solver_error() -> None:
    x, floor = cp.Variable(2), cp.Parameter()
    problem = cp.Problem(cp.Minimize(cp.sum_squares(x - 3.0)), [x >= floor, x <= 0.0])
    qp = ParametricQP(problem, [floor], x)
    assert qp.solve(np.array([-1.0])) == pytest.approx([0.0, 0.0], abs=1e-7)
    with pytest.raises(cp.SolverError, match="Infeasible"):
        qp.solve(np.array([1.0]))


def rk4_reference(x, feed, heat, inlet_concentration, inlet_temperature, dt):
    """One classical RK4 step of :func:`cstr_derivatives` on plain floats: the per-sigma-point
    model the unscented filter ran before :func:`rk4_points`."""
    plant = SCENARIO.plant

    def f(state):
        return cstr_derivatives(state, feed, heat, inlet_concentration, inlet_temperature, plant)

    k1 = f(x)
    k2 = f([xi + 0.5 * dt * ki for xi, ki in zip(x, k1, strict=True)])
    k3 = f([xi + 0.5 * dt * ki for xi, ki in zip(x, k2, strict=True)])
    k4 = f([xi + dt * ki for xi, ki in zip(x, k3, strict=True)])
    return [
        xi + dt / 6.0 * (a + 2.0 * b + 2.0 * c + d)
        for xi, a, b, c, d in zip(x, k1, k2, k3, k4, strict=True)
    ]


def test_the_rk4_of_many_states_at_once_is_that_of_each() -> None:
    rng = np.random.default_rng(1)
    states = np.array([1.0, 0.9, 135.0, 130.0]) + rng.normal(0.0, 0.5, (9, 4))
    inlet = 130.0 + rng.normal(0.0, 2.0, 9)
    dt = SCENARIO.sample_period
    batch = rk4_points(states, inlet, 14.19, -4000.0, 5.1, SCENARIO.plant, dt)
    for i in range(9):
        one = rk4_reference(states[i].tolist(), 14.19, -4000.0, 5.1, float(inlet[i]), dt)
        assert batch[i] == pytest.approx(one, rel=1e-13)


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

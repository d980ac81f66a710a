"""The reactor's controllers (systems.reactor.controllers): the regulation spec of LQR and MPC, only
the selected controller computing, the relay's describing function, and the MPC's QP compiled once
(ParametricQP) against cvxpy's own solve."""

from __future__ import annotations

import math

import cvxpy as cp
import numpy as np
import pytest

from im_drake.machine_file import load_machine
from systems.reactor.controllers import MPCController, ParametricQP, RelayTuner, pi_from_relay
from systems.reactor.environment import ReactorEnvironment
from systems.reactor.primitive_specs import CLEAN, trial_setup
from systems.reactor.scenario import ReactorScenario
from systems.reactor.station import ReactorStation
from tests.systems.reactor.episodes import observe

pytestmark = pytest.mark.drake

SCENARIO = ReactorScenario()


@pytest.fixture(scope="module")
def station() -> ReactorStation:
    return ReactorStation(SCENARIO, "both", "KF")


@pytest.mark.parametrize("controller", ["LQR", "MPC"])
def test_model_based_control_meets_the_regulation_spec(
    station: ReactorStation, controller: str
) -> None:
    spec = SCENARIO.regulate
    observe(station, CLEAN, 4)
    station.start_controller(controller)
    log = station.run(spec.duration, SCENARIO.samples(spec.duration) // 2, spec.load_step)
    final = log.states[-SCENARIO.samples(spec.final) :]
    assert np.max(np.abs(final[:, 2] - spec.setpoint)) <= spec.tolerance
    assert np.max(log.states[:, 2]) <= spec.safety_limit
    assert np.all(log.heat >= SCENARIO.operation.heat_range[0] - 1e-9)
    assert np.all(log.heat <= SCENARIO.operation.heat_range[1] + 1e-9)


def test_only_the_selected_controller_computes(station: ReactorStation) -> None:
    observe(station, CLEAN, 5)
    station.start_controller("LQR")
    before = station.mpc.solves
    station.run(4 * SCENARIO.sample_period)
    assert station.mpc.solves == before
    station.start_controller("MPC")
    station.run(4 * SCENARIO.sample_period)
    assert station.mpc.solves - before <= 5  # one QP per sample (cached between samples)


def test_the_relay_result_is_the_describing_function_s() -> None:
    """A recorded symmetric oscillation of amplitude a and period P: K_u = 4 d / (π a)."""
    relay = RelayTuner(SCENARIO)
    context = relay.CreateDefaultContext()
    relay.start(context, reference=135.0, applied_heat=-5000.0)
    state = context.get_discrete_state_vector().CopyToVector()
    times = [0.01, 0.05, 0.09, 0.13, 0.17]
    peaks = [135.2, 134.6, 135.4, 134.6, 135.4]  # the first half period is dropped
    state[1] = len(times)
    state[4 : 4 + len(times)] = times
    state[4 + 24 : 4 + 24 + len(times)] = peaks
    context.SetDiscreteState(state)
    result = relay.result(context)
    assert result.ultimate_gain == pytest.approx(4 * 1000.0 / (math.pi * 0.4))
    assert result.ultimate_period == pytest.approx(0.08)
    assert result.periods == 1
    zn, tl = pi_from_relay("ZN", 1000.0, 0.1), pi_from_relay("TL", 1000.0, 0.1)
    assert (zn.gain, zn.integral_time) == pytest.approx((450.0, 0.1 / 1.2))
    assert (tl.gain, tl.integral_time) == pytest.approx((312.5, 0.22))


def test_the_relay_finds_the_loop_s_oscillation() -> None:
    environment = ReactorEnvironment(load_machine("reactor-drake"))
    context = environment.start_episode(CLEAN, None, np.random.default_rng(2))
    for event, algorithm in trial_setup("tune", "KF"):
        environment.execute(CLEAN, event, algorithm, context)
    outcome = environment.execute(CLEAN, "tune", "relay", context)
    assert outcome.success and outcome.details["periods"] >= 1
    assert 1 / 60 < outcome.details["ultimate_period"] < 10 / 60  # h: minutes, as the plant's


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

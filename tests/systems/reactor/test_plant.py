"""The Van de Vusse plant in Drake (systems.reactor.plant) against two peers: scipy's solve_ivp on
an independent transcription of the benchmark's equations, and (when installed) do-mpc's own
simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from systems.reactor.plant import CSTRParameters, VanDeVusseCSTR, rk4_points, steady_state
from tests.systems.reactor.episodes import SCENARIO, rk4_reference

pytestmark = pytest.mark.drake

X0 = (0.8, 0.5, 134.14, 130.0)
"""do-mpc's initial state (mol/l, mol/l, °C, °C)."""
SEGMENTS = (  # (duration h, F 1/h, Q̇ kJ/h, c_A0 mol/l, T_in °C): steps in every input
    (0.05, 20.0, -4000.0, 5.1, 130.0),
    (0.05, 35.0, -7500.0, 5.1, 130.0),
    (0.05, 10.0, -500.0, 4.6, 127.0),
    (0.05, 60.0, -8500.0, 5.6, 133.0),
)
RELATIVE = 1e-6


def _drake_states(parameters: CSTRParameters | None = None) -> list[np.ndarray]:
    """The state at the end of every segment, by Drake's error-controlled integrator."""
    plant = VanDeVusseCSTR(parameters, initial_state=X0)
    simulator = Simulator(plant)
    integrator = simulator.get_mutable_integrator()
    integrator.set_target_accuracy(1e-9)
    context = simulator.get_mutable_context()
    ports = [plant.get_input_port(i) for i in range(3)]
    states, t = [], 0.0
    for duration, feed, heat, c_a0, t_in in SEGMENTS:
        ports[0].FixValue(context, [feed])
        ports[1].FixValue(context, [heat])
        ports[2].FixValue(context, [c_a0, t_in])
        t += duration
        simulator.AdvanceTo(t)
        states.append(context.get_continuous_state_vector().CopyToVector())
    return states


def _transcribed(t: float, x: np.ndarray, u: tuple[float, ...]) -> list[float]:
    """Chen, Kremling & Allgöwer's CSTR as do-mpc's example writes it, typed here anew."""
    ca, cb, tr, tk = x
    feed, q_dot, ca0, t_in = u
    k_1 = 1.287e12 * math.exp(-9758.3 / (tr + 273.15))
    k_2 = 1.287e12 * math.exp(-9758.3 / (tr + 273.15))
    k_3 = 9.043e9 * math.exp(-8560.0 / (tr + 273.15))
    rou, cp, cp_k, a_r, v_r, m_k, k_w = 0.9342, 3.01, 2.0, 0.215, 10.01, 5.0, 4032.0
    return [
        feed * (ca0 - ca) - k_1 * ca - k_3 * ca**2,
        -feed * cb + k_1 * ca - k_2 * cb,
        (k_1 * ca * 4.2 + k_2 * cb * (-11.0) + k_3 * ca**2 * (-41.85)) / (-rou * cp)
        + feed * (t_in - tr)
        + (k_w * a_r * (tk - tr)) / (rou * cp * v_r),
        (q_dot + k_w * a_r * (tr - tk)) / (m_k * cp_k),
    ]


def _scipy_states() -> list[np.ndarray]:
    from scipy.integrate import solve_ivp

    states, x = [], np.array(X0)
    for duration, *u in SEGMENTS:
        solution = solve_ivp(
            _transcribed,
            (0.0, duration),
            x,
            args=(tuple(u),),
            method="DOP853",
            rtol=1e-12,
            atol=1e-12,
        )
        assert solution.success
        x = solution.y[:, -1]
        states.append(x)
    return states


def _relative_error(a: list[np.ndarray], b: list[np.ndarray]) -> float:
    return max(float(np.max(np.abs(x - y) / np.abs(y))) for x, y in zip(a, b, strict=True))


def test_drake_plant_matches_solve_ivp_to_1e_6_relative() -> None:
    assert _relative_error(_drake_states(), _scipy_states()) < RELATIVE


def test_the_peer_check_detects_a_changed_parameter() -> None:
    """A 1 % error in one heat of reaction is far outside the tolerance."""
    changed = CSTRParameters(h_ad=-41.85 * 1.01)
    assert _relative_error(_drake_states(changed), _scipy_states()) > 100 * RELATIVE


def test_drake_plant_matches_do_mpc_simulator() -> None:
    do_mpc = pytest.importorskip("do_mpc")
    casadi = pytest.importorskip("casadi")
    model = do_mpc.model.Model("continuous")
    x = [model.set_variable("_x", name) for name in ("C_a", "C_b", "T_R", "T_K")]
    u = [model.set_variable("_u", name) for name in ("F", "Q_dot")]
    d = [model.set_variable("_tvp", name) for name in ("C_A0", "T_in")]
    k_1 = 1.287e12 * casadi.exp(-9758.3 / (x[2] + 273.15))
    k_2 = 1.287e12 * casadi.exp(-9758.3 / (x[2] + 273.15))
    k_3 = 9.043e9 * casadi.exp(-8560.0 / (x[2] + 273.15))
    model.set_rhs("C_a", u[0] * (d[0] - x[0]) - k_1 * x[0] - k_3 * x[0] ** 2)
    model.set_rhs("C_b", -u[0] * x[1] + k_1 * x[0] - k_2 * x[1])
    model.set_rhs(
        "T_R",
        (k_1 * x[0] * 4.2 + k_2 * x[1] * (-11.0) + k_3 * x[0] ** 2 * (-41.85)) / (-0.9342 * 3.01)
        + u[0] * (d[1] - x[2])
        + 4032.0 * 0.215 * (x[3] - x[2]) / (0.9342 * 3.01 * 10.01),
    )
    model.set_rhs("T_K", (u[1] + 4032.0 * 0.215 * (x[2] - x[3])) / (5.0 * 2.0))
    model.setup()
    step = 0.05
    simulator = do_mpc.simulator.Simulator(model)
    simulator.set_param(t_step=step, integration_opts={"abstol": 1e-12, "reltol": 1e-12})
    inlet = {"value": (5.1, 130.0)}
    template = simulator.get_tvp_template()

    def tvp(t_now: float):
        template["C_A0"], template["T_in"] = inlet["value"]
        return template

    simulator.set_tvp_fun(tvp)
    simulator.setup()
    simulator.x0 = np.array(X0)
    states = []
    for duration, feed, heat, c_a0, t_in in SEGMENTS:
        assert duration == step
        inlet["value"] = (c_a0, t_in)
        states.append(np.asarray(simulator.make_step(np.array([[feed], [heat]]))).ravel())
    assert _relative_error(_drake_states(), states) < RELATIVE


def test_steady_state_is_an_equilibrium_of_the_system() -> None:
    parameters = CSTRParameters()
    x = steady_state(20.0, -6000.0, 5.1, 130.0, parameters)
    plant = VanDeVusseCSTR(parameters, initial_state=tuple(x))
    context = plant.CreateDefaultContext()
    plant.get_input_port(0).FixValue(context, [20.0])
    plant.get_input_port(1).FixValue(context, [-6000.0])
    plant.get_input_port(2).FixValue(context, [5.1, 130.0])
    derivatives = plant.EvalTimeDerivatives(context).CopyToVector()
    assert np.max(np.abs(derivatives)) < 1e-7
    assert plant.GetOutputPort("temperature").Eval(context)[0] == pytest.approx(x[2])


def test_the_rk4_of_many_states_at_once_is_that_of_each() -> None:
    rng = np.random.default_rng(1)
    states = np.array([1.0, 0.9, 135.0, 130.0]) + rng.normal(0.0, 0.5, (9, 4))
    inlet = 130.0 + rng.normal(0.0, 2.0, 9)
    dt = SCENARIO.sample_period
    batch = rk4_points(states, inlet, 14.19, -4000.0, 5.1, SCENARIO.plant, dt)
    for i in range(9):
        one = rk4_reference(states[i].tolist(), 14.19, -4000.0, 5.1, float(inlet[i]), dt)
        assert batch[i] == pytest.approx(one, rel=1e-13)

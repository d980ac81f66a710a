"""Set-ups shared by the reactor's test modules (no tests of its own): a station's observe phase,
a phase's log made by hand, and one RK4 step on plain floats, the reference of the batched RK4."""

from __future__ import annotations

import numpy as np

from systems.reactor.plant import cstr_derivatives
from systems.reactor.primitive_specs import FOULED
from systems.reactor.scenario import ReactorScenario
from systems.reactor.station import PhaseLog, ReactorStation, sample_episode

SCENARIO = ReactorScenario()


def observe(station: ReactorStation, state: int, seed: int):
    station.start(sample_episode(np.random.default_rng(seed), SCENARIO, state == FOULED))
    station.open_loop(SCENARIO.estimate.heat)
    return station.run(SCENARIO.estimate.duration)


def phase_log(t_r, c_b=None, t_r_hat=None) -> PhaseLog:
    """A phase's log with the given T_R (°C), c_B (mol/l, default 0.9) and T̂_R (default T_R)
    per sample."""
    t_r = np.asarray(t_r, dtype=float)
    states = np.zeros((len(t_r), 4))
    states[:, 1] = 0.9 if c_b is None else c_b
    states[:, 2] = t_r
    estimates = np.zeros((len(t_r), 5))
    estimates[:, 2] = t_r if t_r_hat is None else t_r_hat
    return PhaseLog(np.zeros(len(t_r)), states, estimates, np.zeros(len(t_r)))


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

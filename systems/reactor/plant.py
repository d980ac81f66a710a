"""The Van de Vusse continuously stirred tank reactor, as a Drake ``LeafSystem``.

The benchmark of Chen, Kremling & Allgöwer, "Nonlinear predictive control of a benchmark CSTR",
Proc. 3rd European Control Conference, 1995: A -> B -> C and 2A -> D in a cooled, stirred tank.
The parameters are those of do-mpc's CSTR example (``examples/CSTR/template_model.py`` of the
do-mpc/do-mpc repository), with the activation energies given as E/R (K). States, inputs and
units (time in hours throughout, as the parameters are):

=======  ================================================  =========
symbol   meaning                                           unit
=======  ================================================  =========
c_A      concentration of A in the reactor                 mol/l
c_B      concentration of B (the product)                 mol/l
T_R      reactor temperature                               °C
T_K      jacket (coolant) temperature                      °C
F        feed, the dilution rate V̇ / V_R (input)           1/h
Q̇        heat added to the jacket (input; < 0 cools)       kJ/h
c_A0     inlet concentration of A (disturbance)            mol/l
T_in     inlet temperature (disturbance)                   °C
=======  ================================================  =========

    k_i    = k0_i exp(-E_i / (T_R + 273.15))
    ċ_A    = F (c_A0 - c_A) - k_1 c_A - k_3 c_A²
    ċ_B    = -F c_B + k_1 c_A - k_2 c_B
    Ṫ_R    = (k_1 c_A ΔH_AB + k_2 c_B ΔH_BC + k_3 c_A² ΔH_AD) / (-ρ C_p) + F (T_in - T_R)
             + K_w A_R (T_K - T_R) / (ρ C_p V_R)
    Ṫ_K    = (Q̇ + K_w A_R (T_R - T_K)) / (m_K C_p,K)

do-mpc's uncertain factors alpha (on E_3) and beta (on k0_1) are :class:`CSTRParameters` fields,
1 by default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem
from scipy.linalg import expm
from scipy.optimize import fsolve

try:
    import numba
except ImportError:  # the unscented filter's RK4 runs as Python without it
    numba = None

KELVIN = 273.15
"""0 °C in K."""


@dataclass(frozen=True)
class CSTRParameters:
    """do-mpc's CSTR example values (units in the field comments)."""

    k0_ab: float = 1.287e12  # 1/h
    k0_bc: float = 1.287e12  # 1/h
    k0_ad: float = 9.043e9  # l/(mol h)
    e_ab: float = 9758.3  # E/R, K
    e_bc: float = 9758.3  # E/R, K
    e_ad: float = 8560.0  # E/R, K
    h_ab: float = 4.2  # kJ/mol A
    h_bc: float = -11.0  # kJ/mol B
    h_ad: float = -41.85  # kJ/mol A
    density: float = 0.9342  # kg/l
    heat_capacity: float = 3.01  # kJ/(kg K)
    coolant_heat_capacity: float = 2.0  # kJ/(kg K)
    wall_area: float = 0.215  # m²
    volume: float = 10.01  # l
    coolant_mass: float = 5.0  # kg
    wall_coefficient: float = 4032.0  # kJ/(h m² K)
    alpha: float = 1.0  # factor on E_ad (do-mpc's uncertain parameter)
    beta: float = 1.0  # factor on k0_ab (do-mpc's uncertain parameter)

    @cached_property
    def coefficients(self) -> tuple[float, ...]:
        """The constants of the rate equations, in :func:`rates`' order: (β k0_AB, E_AB, k0_BC,
        E_BC, k0_AD, α E_AD, ΔH_AB, ΔH_BC, ΔH_AD, ρ C_p, K_w A_R, ρ C_p V_R, m_K C_p,K)."""
        rho_cp = self.density * self.heat_capacity
        return (
            self.beta * self.k0_ab,
            self.e_ab,
            self.k0_bc,
            self.e_bc,
            self.k0_ad,
            self.alpha * self.e_ad,
            self.h_ab,
            self.h_bc,
            self.h_ad,
            rho_cp,
            self.wall_coefficient * self.wall_area,
            rho_cp * self.volume,
            self.coolant_mass * self.coolant_heat_capacity,
        )


def rates(
    c_a: float,
    c_b: float,
    t_r: float,
    t_k: float,
    feed: float,
    heat: float,
    inlet_concentration: float,
    inlet_temperature: float,
    k: tuple[float, ...],
) -> tuple[float, float, float, float]:
    """The module docstring's equations on plain floats, with the constants ``k`` of
    :attr:`CSTRParameters.coefficients`; numba compiles the same function for
    :func:`rk4_points`."""
    absolute = t_r + KELVIN
    k1 = k[0] * math.exp(-k[1] / absolute)
    k2 = k[2] * math.exp(-k[3] / absolute)
    k3 = k[4] * math.exp(-k[5] / absolute)
    return (
        feed * (inlet_concentration - c_a) - k1 * c_a - k3 * c_a * c_a,
        -feed * c_b + k1 * c_a - k2 * c_b,
        (k1 * c_a * k[6] + k2 * c_b * k[7] + k3 * c_a * c_a * k[8]) / (-k[9])
        + feed * (inlet_temperature - t_r)
        + k[10] * (t_k - t_r) / k[11],
        (heat + k[10] * (t_r - t_k)) / k[12],
    )


def cstr_derivatives(
    x: tuple[float, ...] | np.ndarray,
    feed: float,
    heat: float,
    inlet_concentration: float,
    inlet_temperature: float,
    p: CSTRParameters,
) -> tuple[float, float, float, float]:
    """(ċ_A, ċ_B, Ṫ_R, Ṫ_K) in mol/(l h), mol/(l h), K/h, K/h at state ``x`` = (c_A, c_B, T_R,
    T_K)."""
    c_a, c_b, t_r, t_k = x
    return rates(
        c_a, c_b, t_r, t_k, feed, heat, inlet_concentration, inlet_temperature, p.coefficients
    )


def steady_state(
    feed: float,
    heat: float,
    inlet_concentration: float,
    inlet_temperature: float,
    p: CSTRParameters,
    guess: tuple[float, float, float, float] = (1.2, 0.9, 135.0, 130.0),
) -> np.ndarray:
    """The steady state (c_A, c_B, T_R, T_K) for constant inputs and inlet (ValueError when the
    solver does not converge)."""
    solution, _, converged, message = fsolve(
        lambda x: cstr_derivatives(x, feed, heat, inlet_concentration, inlet_temperature, p),
        guess,
        full_output=True,
        xtol=1e-12,
    )
    if converged != 1:
        raise ValueError(f"no steady state found: {message}")
    return solution


def jacobians(
    x: np.ndarray,
    feed: float,
    heat: float,
    inlet_concentration: float,
    inlet_temperature: float,
    p: CSTRParameters,
    step: float = 1e-6,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, E): ∂f/∂x (1/h), ∂f/∂(F, Q̇), ∂f/∂(c_A0, T_in) at the point, by central
    differences (relative step ``step``)."""
    point = np.array([*x, feed, heat, inlet_concentration, inlet_temperature], dtype=float)

    def f(z: np.ndarray) -> np.ndarray:
        return np.array(cstr_derivatives(z[:4], z[4], z[5], z[6], z[7], p))

    columns = []
    for i in range(len(point)):
        h = step * max(1.0, abs(point[i]))
        up, down = point.copy(), point.copy()
        up[i] += h
        down[i] -= h
        columns.append((f(up) - f(down)) / (2 * h))
    jac = np.array(columns).T
    return jac[:, :4], jac[:, 4:6], jac[:, 6:8]


class VanDeVusseCSTR(LeafSystem):
    """The reactor: continuous state (c_A, c_B, T_R, T_K), time in hours.

    Ports: ``feed`` (F, 1/h), ``heat`` (Q̇, kJ/h), ``inlet`` ((c_A0 mol/l, T_in °C): the
    episode's disturbances) in; ``state`` (c_A, c_B, T_R, T_K) and ``temperature`` (T_R, °C)
    out.
    """

    def __init__(
        self,
        parameters: CSTRParameters | None = None,
        initial_state: tuple[float, float, float, float] = (0.8, 0.5, 134.14, 130.0),
    ) -> None:
        super().__init__()
        self.parameters = parameters or CSTRParameters()
        self._feed = self.DeclareVectorInputPort("feed", 1)
        self._heat = self.DeclareVectorInputPort("heat", 1)
        self._inlet = self.DeclareVectorInputPort("inlet", 2)
        state = self.DeclareContinuousState(BasicVector(np.asarray(initial_state, float)))
        self.DeclareStateOutputPort("state", state)
        self.DeclareVectorOutputPort(
            "temperature",
            1,
            self._calc_temperature,
            prerequisites_of_calc={self.xc_ticket()},
        )

    def _calc_temperature(self, context, output) -> None:
        output.SetAtIndex(0, context.get_continuous_state_vector().GetAtIndex(2))

    def DoCalcTimeDerivatives(self, context, derivatives) -> None:  # noqa: N802 (Drake's name)
        # Python floats: the same IEEE arithmetic as numpy's scalars, without their overhead.
        x = context.get_continuous_state_vector().CopyToVector().tolist()
        concentration, temperature = self._inlet.Eval(context).tolist()
        derivatives.get_mutable_vector().SetFromVector(
            cstr_derivatives(
                x,
                float(self._feed.Eval(context)[0]),
                float(self._heat.Eval(context)[0]),
                concentration,
                temperature,
                self.parameters,
            )
        )


class ReactorFault(RuntimeError):
    """A simulation fault inside a reactor primitive (a solver failure, a NaN, a filter whose
    covariance is no longer positive definite): the primitive's failure, never the run's."""


@dataclass(frozen=True)
class OperatingPoint:
    """A steady state and the inputs that hold it: the linearisation point of the model-based
    estimators and controllers."""

    state: np.ndarray
    """(c_A, c_B, T_R, T_K), mol/l, mol/l, °C, °C."""
    feed: float
    """F, 1/h."""
    heat: float
    """Q̇, kJ/h."""
    inlet_concentration: float
    """c_A0, mol/l."""
    inlet_temperature: float
    """T_in, °C."""
    a: np.ndarray
    """∂f/∂x, 1/h."""
    b_heat: np.ndarray
    """∂f/∂Q̇ (4,)."""
    e_inlet: np.ndarray
    """∂f/∂T_in (4,)."""


def operating_point(
    feed: float,
    heat: float,
    inlet_concentration: float,
    inlet_temperature: float,
    p: CSTRParameters,
) -> OperatingPoint:
    """The steady state under these inputs and its Jacobians."""
    x = steady_state(feed, heat, inlet_concentration, inlet_temperature, p)
    a, b, e = jacobians(x, feed, heat, inlet_concentration, inlet_temperature, p)
    return OperatingPoint(
        x, feed, heat, inlet_concentration, inlet_temperature, a, b[:, 1].copy(), e[:, 1].copy()
    )


def _rk4_points(
    states: np.ndarray,
    inlet_temperatures: np.ndarray,
    feed: float,
    heat: float,
    inlet_concentration: float,
    k: tuple[float, ...],
    dt: float,
) -> np.ndarray:
    out = np.empty_like(states)
    for i in range(states.shape[0]):
        x0, x1, x2, x3 = states[i, 0], states[i, 1], states[i, 2], states[i, 3]
        t_in = inlet_temperatures[i]
        a0, a1, a2, a3 = _rates(x0, x1, x2, x3, feed, heat, inlet_concentration, t_in, k)
        h = 0.5 * dt
        b0, b1, b2, b3 = _rates(
            x0 + h * a0, x1 + h * a1, x2 + h * a2, x3 + h * a3,
            feed, heat, inlet_concentration, t_in, k,
        )  # fmt: skip
        c0, c1, c2, c3 = _rates(
            x0 + h * b0, x1 + h * b1, x2 + h * b2, x3 + h * b3,
            feed, heat, inlet_concentration, t_in, k,
        )  # fmt: skip
        d0, d1, d2, d3 = _rates(
            x0 + dt * c0, x1 + dt * c1, x2 + dt * c2, x3 + dt * c3,
            feed, heat, inlet_concentration, t_in, k,
        )  # fmt: skip
        w = dt / 6.0
        out[i, 0] = x0 + w * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
        out[i, 1] = x1 + w * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
        out[i, 2] = x2 + w * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        out[i, 3] = x3 + w * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
    return out


def _compiled(function):
    """``function`` compiled by numba (at its first call, cached on disk) when numba is installed
    (the ``fast`` extra), else itself."""
    return function if numba is None else numba.njit(cache=True, error_model="numpy")(function)


_rates = _compiled(rates)
_rk4_kernel = _compiled(_rk4_points)


def rk4_points(
    states: np.ndarray,
    inlet_temperatures: np.ndarray,
    feed: float,
    heat: float,
    inlet_concentration: float,
    p: CSTRParameters,
    dt: float,
) -> np.ndarray:
    """One classical Runge-Kutta step of ``dt`` hours with constant inputs from each row of
    ``states`` (n x 4: c_A, c_B, T_R, T_K), row i at inlet temperature ``inlet_temperatures[i]``
    (°C): the unscented filter's model of one sample period, all its sigma points at once. A
    numba kernel when numba is installed, the same code in Python otherwise."""
    return _rk4_kernel(
        np.ascontiguousarray(states, dtype=float),
        np.ascontiguousarray(inlet_temperatures, dtype=float),
        float(feed),
        float(heat),
        float(inlet_concentration),
        p.coefficients,
        float(dt),
    )


def discretised(point: OperatingPoint, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The linearisation at ``point`` with T_in as a fifth, constant state, discretised with a
    zero-order hold over ``dt`` hours: (Φ 5x5, Γ 5 per kJ/h of Q̇), in deviations from the
    point."""
    m = np.zeros((6, 6))
    m[:4, :4] = point.a
    m[:4, 4] = point.e_inlet
    m[:4, 5] = point.b_heat
    exponential = expm(m * dt)
    return exponential[:5, :5], exponential[:5, 5]

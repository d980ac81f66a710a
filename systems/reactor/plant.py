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

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem
from scipy.linalg import expm
from scipy.optimize import fsolve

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


def cstr_derivatives(
    x: tuple[float, ...] | np.ndarray,
    feed: float,
    heat: float,
    inlet_concentration: float,
    inlet_temperature: float,
    p: CSTRParameters,
) -> tuple[float, float, float, float]:
    """(ċ_A, ċ_B, Ṫ_R, Ṫ_K) in mol/(l h), mol/(l h), K/h, K/h at state ``x`` = (c_A, c_B, T_R,
    T_K): plain floats for one state (the plant), or arrays of many states, one per entry (the
    unscented filter's sigma points at once; ``inlet_temperature`` may be such an array too)."""
    c_a, c_b, t_r, t_k = x
    absolute = t_r + KELVIN
    exp = math.exp if isinstance(absolute, float) else np.exp
    k1 = p.beta * p.k0_ab * exp(-p.e_ab / absolute)
    k2 = p.k0_bc * exp(-p.e_bc / absolute)
    k3 = p.k0_ad * exp(-p.alpha * p.e_ad / absolute)
    rho_cp = p.density * p.heat_capacity
    wall = p.wall_coefficient * p.wall_area
    return (
        feed * (inlet_concentration - c_a) - k1 * c_a - k3 * c_a * c_a,
        -feed * c_b + k1 * c_a - k2 * c_b,
        (k1 * c_a * p.h_ab + k2 * c_b * p.h_bc + k3 * c_a * c_a * p.h_ad) / (-rho_cp)
        + feed * (inlet_temperature - t_r)
        + wall * (t_k - t_r) / (rho_cp * p.volume),
        (heat + wall * (t_r - t_k)) / (p.coolant_mass * p.coolant_heat_capacity),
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


def rk4_step(
    x: tuple[float, ...],
    feed: float,
    heat: float,
    inlet_concentration: float,
    inlet_temperature: float,
    p: CSTRParameters,
    dt: float,
    substeps: int = 2,
) -> tuple[float, ...]:
    """The state after ``dt`` hours of constant inputs by ``substeps`` classical Runge-Kutta
    steps (the unscented filter's model of one sample period); ``x``'s entries may be arrays of
    many states (:func:`cstr_derivatives`)."""
    h = dt / substeps
    for _ in range(substeps):
        k1 = cstr_derivatives(x, feed, heat, inlet_concentration, inlet_temperature, p)
        x2 = tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k1, strict=True))
        k2 = cstr_derivatives(x2, feed, heat, inlet_concentration, inlet_temperature, p)
        x3 = tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k2, strict=True))
        k3 = cstr_derivatives(x3, feed, heat, inlet_concentration, inlet_temperature, p)
        x4 = tuple(xi + h * ki for xi, ki in zip(x, k3, strict=True))
        k4 = cstr_derivatives(x4, feed, heat, inlet_concentration, inlet_temperature, p)
        x = tuple(
            xi + h / 6.0 * (a + 2.0 * b + 2.0 * c + d)
            for xi, a, b, c, d in zip(x, k1, k2, k3, k4, strict=True)
        )
    return x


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

"""The reactor's temperature controllers as ``LeafSystem``s, all manipulating the jacket heat Q̇
(kJ/h) at the sample period with F held at the operating point's feed.

Ports of every controller: ``estimate`` (the estimator's (c_A, c_B, T_R, T_K, T_in)),
``setpoint`` (T_set, °C) and ``heat_applied`` (the Q̇ the plant receives, for anti-windup and the
move penalty) in; ``heat`` (kJ/h, within the plant's limits) out. The command is the output
computed from the estimate of the same sample (the output port's value is cached by Drake
between samples); states (integrators, the last move) update at the samples.

- :class:`PIController`: Q̇ = Q̇_0 + K_p (e + z / T_i), e = T_set - T̂_R, ż = e with conditional
  integration (no integration while saturated in the error's direction). Two fixed tunings
  (:data:`PI_TUNINGS`), or gains set by the relay experiment.
- :class:`LQRController`: the linearisation, discretised, with an integral of T̂_R - T_set; the
  gain from Drake's ``DiscreteTimeLinearQuadraticRegulator``; the target (x_ss, Q̇_ss) of the set
  point at the estimated inlet from the linear model.
- :class:`MPCController`: linear MPC as a QP in cvxpy (solved by CLARABEL): predicted T_R over
  a horizon against T_set, a move penalty, Q̇ within its limits and T_R below the safety limit
  less a back-off (softened by a heavily weighted slack). cvxpy states and canonicalises the QP
  once; each sample only the parameters' values change, and :class:`ParametricQP` hands the
  canonical data, affine in them, to CLARABEL directly (cvxpy's own per-solve path, the same
  solver on the same data, cost 4 ms a sample in its bookkeeping). A solver failure is a
  :class:`~systems.reactor.plant.ReactorFault`.
- :class:`RelayTuner`: the relay experiment (Åström & Hägglund, 1984): Q̇ = Q̇_0 ± d switched when
  T̂_R leaves its start value ± a hysteresis; the switching times and the extremes of T̂_R give the
  ultimate gain K_u = 4 d / (π a) and period P_u, and PI gains by Ziegler–Nichols
  (K_p = 0.45 K_u, T_i = P_u / 1.2) or Tyreus–Luyben (K_p = K_u / 3.2, T_i = 2.2 P_u).
- :class:`HeatSelector`: which command reaches the plant (open loop, relay or a controller),
  a parameter of the context; only the selected input is evaluated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import clarabel
import cvxpy as cp
import numpy as np
import scipy.sparse
from cvxpy.reductions.dcp2cone.cone_matrix_stuffing import ConeMatrixStuffing
from cvxpy.reductions.solvers.conic_solvers.clarabel_conif import dims_to_solver_cones
from pydrake.systems.controllers import DiscreteTimeLinearQuadraticRegulator
from pydrake.systems.framework import BasicVector, LeafSystem

from systems.reactor.estimators import ESTIMATE_SIZE, estimator_operating_point
from systems.reactor.plant import OperatingPoint, ReactorFault, discretised
from systems.reactor.scenario import ReactorScenario


@dataclass(frozen=True)
class PITuning:
    """K_p in kJ/(h K), T_i in h."""

    gain: float
    integral_time: float


PI_TUNINGS: dict[str, PITuning] = {
    "PI-fast": PITuning(gain=4000.0, integral_time=3.0 / 60),
    "PI-slow": PITuning(gain=2500.0, integral_time=4.0 / 60),
}
"""The regulate event's two fixed PI tunings: aggressive (loop gain about 7 at the plant's
1.8 K per 1000 kJ/h) and cautious (about 4.5, a longer integral time)."""

TUNING_RULES = ("ZN", "TL")
"""The relay experiment's rules: Ziegler–Nichols, Tyreus–Luyben."""


def pi_from_relay(rule: str, ultimate_gain: float, ultimate_period: float) -> PITuning:
    """PI gains from the relay's K_u (kJ/(h K)) and P_u (h) by ``rule``."""
    if rule == "ZN":
        return PITuning(0.45 * ultimate_gain, ultimate_period / 1.2)
    if rule == "TL":
        return PITuning(ultimate_gain / 3.2, 2.2 * ultimate_period)
    raise ValueError(f"unknown tuning rule {rule!r} ({', '.join(TUNING_RULES)})")


class _Controller(LeafSystem):
    """The ports shared by the controllers (module docstring)."""

    def __init__(self, scenario: ReactorScenario, state_size: int = 1) -> None:
        super().__init__()
        self.scenario = scenario
        self._state_size = state_size
        self.limits = scenario.operation.heat_range
        self._estimate = self.DeclareVectorInputPort("estimate", ESTIMATE_SIZE)
        self._setpoint = self.DeclareVectorInputPort("setpoint", 1)
        self._applied = self.DeclareVectorInputPort("heat_applied", 1)
        self._state = self.DeclareDiscreteState(state_size)
        self.DeclarePeriodicDiscreteUpdateEvent(scenario.sample_period, 0.0, self._update)
        self.DeclareVectorOutputPort(
            "heat",
            1,
            self._calc_heat,
            prerequisites_of_calc={
                self.input_port_ticket(self._estimate.get_index()),
                self.input_port_ticket(self._setpoint.get_index()),
                self.xd_ticket(),
                self.all_parameters_ticket(),
            },
        )

    def clamp(self, heat: float) -> float:
        return min(max(heat, self.limits[0]), self.limits[1])

    def reset(self, context, applied_heat: float) -> None:
        """The controller's state when it takes over from ``applied_heat`` (kJ/h)."""
        context.SetDiscreteState(self._state, np.zeros(self._state_size))

    def _update(self, context, discrete_state) -> None:
        pass

    def _calc_heat(self, context, output) -> None:
        raise NotImplementedError


class PIController(_Controller):
    """PI on T̂_R (module docstring). Parameters: (K_p kJ/(h K), T_i h, Q̇_0 kJ/h); state: z (K h)."""

    def __init__(self, scenario: ReactorScenario) -> None:
        super().__init__(scenario, 1)
        self._gains = self.DeclareNumericParameter(BasicVector([1000.0, 0.05, 0.0]))

    def set_tuning(self, context, tuning: PITuning, applied_heat: float) -> None:
        """Gains and bumpless start at ``applied_heat``: Q̇_0 = it, z = 0."""
        if not (tuning.gain > 0 and tuning.integral_time > 0):
            raise ReactorFault(f"PI: invalid tuning {tuning}")
        context.get_mutable_numeric_parameter(self._gains).SetFromVector(
            [tuning.gain, tuning.integral_time, applied_heat]
        )
        context.SetDiscreteState(self._state, [0.0])

    def _terms(self, context) -> tuple[float, float, float]:
        gain, integral_time, bias = context.get_numeric_parameter(self._gains).get_value()
        error = self._setpoint.Eval(context)[0] - self._estimate.Eval(context)[2]
        z = context.get_discrete_state(self._state).GetAtIndex(0)
        return error, bias + gain * (error + z / integral_time), z

    def _update(self, context, discrete_state) -> None:
        error, unclamped, z = self._terms(context)
        saturated = (unclamped > self.limits[1] and error > 0) or (
            unclamped < self.limits[0] and error < 0
        )
        if not saturated:
            discrete_state.get_mutable_vector(self._state).SetAtIndex(
                0, z + error * self.scenario.sample_period
            )

    def _calc_heat(self, context, output) -> None:
        output.SetAtIndex(0, self.clamp(self._terms(context)[1]))


class _LinearModel:
    """The controllers' discrete linear model at the estimators' operating point."""

    def __init__(self, scenario: ReactorScenario) -> None:
        self.point: OperatingPoint = estimator_operating_point(scenario)
        phi, gamma = discretised(self.point, scenario.sample_period)
        self.phi_x, self.phi_d, self.gamma = phi[:4, :4], phi[:4, 4], gamma[:4]
        self.output = np.array([0.0, 0.0, 1.0, 0.0])
        m = np.zeros((5, 5))
        m[:4, :4] = self.phi_x - np.eye(4)
        m[:4, 4] = self.gamma
        m[4, :4] = self.output
        self._target = np.linalg.inv(m)

    def target(self, setpoint: float, inlet: float) -> tuple[np.ndarray, float]:
        """Deviations (δx_ss, δQ̇_ss) holding T_R at ``setpoint`` with T_in at ``inlet``."""
        d = inlet - self.point.inlet_temperature
        rhs = np.concatenate([-self.phi_d * d, [setpoint - self.point.state[2]]])
        solution = self._target @ rhs
        return solution[:4], float(solution[4])


@dataclass(frozen=True)
class LQRWeights:
    """Q on (c_A, c_B, T_R, T_K, integral of the T_R error) and R on Q̇ (per (kJ/h)²)."""

    state: tuple[float, ...] = (0.0, 0.0, 1.0, 0.0, 400.0)
    heat: float = 2e-7


class LQRController(_Controller):
    """LQR with integral action on the linearisation (module docstring); state: the integral of
    T̂_R - T_set (K per sample)."""

    def __init__(self, scenario: ReactorScenario, weights: LQRWeights | None = None) -> None:
        super().__init__(scenario, 1)
        self.model = model = _LinearModel(scenario)
        weights = weights or LQRWeights()
        a = np.zeros((5, 5))
        a[:4, :4] = model.phi_x
        a[4, :4] = model.output
        a[4, 4] = 1.0
        b = np.zeros((5, 1))
        b[:4, 0] = model.gamma
        gain, _ = DiscreteTimeLinearQuadraticRegulator(
            a, b, np.diag(weights.state), np.array([[weights.heat]])
        )
        self.gain = np.asarray(gain)[0]

    def _command(self, context) -> tuple[float, float, float]:
        estimate = self._estimate.Eval(context)
        setpoint = self._setpoint.Eval(context)[0]
        dx_ss, du_ss = self.model.target(setpoint, estimate[4])
        dx = estimate[:4] - self.model.point.state - dx_ss
        z = context.get_discrete_state(self._state).GetAtIndex(0)
        heat = self.model.point.heat + du_ss - self.gain @ np.concatenate([dx, [z]])
        return float(heat), float(estimate[2] - setpoint), z

    def _update(self, context, discrete_state) -> None:
        heat, error, z = self._command(context)
        saturated = (heat > self.limits[1] and error < 0) or (heat < self.limits[0] and error > 0)
        if not saturated:
            discrete_state.get_mutable_vector(self._state).SetAtIndex(0, z + error)

    def _calc_heat(self, context, output) -> None:
        output.SetAtIndex(0, self.clamp(self._command(context)[0]))


class ParametricQP:
    """A cvxpy problem solved by CLARABEL for many values of its parameters, compiled once.

    cvxpy canonicalises ``problem`` (DPP) to CLARABEL's data: P x²/2 + q x subject to A x + s = b,
    s in the cones. Here the parameters may move only q and b, affinely (the MPC's: the free
    response, the set point, the last move and the ceiling are offsets); q and b are read from
    cvxpy's canonicalisation at θ = 0 and at each unit vector of θ (all parameters' entries
    flattened in ``parameters``' order), and a ValueError says so when P or A moves. A solve is
    then q(θ), b(θ), Clarabel's ``update`` and ``solve``: the same solver, settings and data as
    ``problem.solve(solver=cp.CLARABEL)``, without cvxpy's per-solve reductions.
    """

    SOLVED = ("Solved", "AlmostSolved")
    """Clarabel's statuses that cvxpy reports as optimal (or optimal, inaccurate)."""

    def __init__(
        self, problem: cp.Problem, parameters: list[cp.Parameter], variable: cp.Variable
    ) -> None:
        self.problem, self.parameters, self.variable = problem, parameters, variable
        self.size = sum(parameter.size for parameter in parameters)
        data, chain, inverse = self._data(np.zeros(self.size))
        self._p, self._a = data["P"], data["A"].tocsc()
        self._q0, self._b0 = data["c"].copy(), data["b"].copy()
        self._dq = np.zeros((len(self._q0), self.size))
        self._db = np.zeros((len(self._b0), self.size))
        for j, unit in enumerate(np.eye(self.size)):
            probe = self._data(unit)[0]
            if (probe["P"] != self._p).nnz or (probe["A"] != data["A"]).nnz:
                raise ValueError("ParametricQP: a parameter moves the QP's P or A")
            self._dq[:, j] = probe["c"] - self._q0
            self._db[:, j] = probe["b"] - self._b0
        stuffing = next(
            data
            for reduction, data in zip(chain.reductions, inverse, strict=True)
            if isinstance(reduction, ConeMatrixStuffing)
        )
        start = stuffing.var_offsets[variable.id]
        self._slice = slice(start, start + variable.size)
        self._cones = dims_to_solver_cones(data["dims"])
        self._solver = self._new_solver(self._q0, self._b0)
        # Clarabel refuses a data update where its presolve removed rows: a solver per solve.
        self._updates = self._solver.is_data_update_allowed()

    def _new_solver(self, q: np.ndarray, b: np.ndarray) -> clarabel.DefaultSolver:
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        p = scipy.sparse.triu(self._p).tocsc()
        return clarabel.DefaultSolver(p, q, self._a, b, self._cones, settings)

    def _data(self, theta: np.ndarray):
        self._assign(theta)
        return self.problem.get_problem_data(cp.CLARABEL)

    def _assign(self, theta: np.ndarray) -> None:
        start = 0
        for parameter in self.parameters:
            values = theta[start : start + parameter.size]
            parameter.value = values.reshape(parameter.shape) if parameter.shape else values[0]
            start += parameter.size

    def solve(self, theta: np.ndarray) -> np.ndarray:
        """``variable``'s value at the optimum for parameters ``theta``; cp.SolverError when
        Clarabel fails or ends without a solution (its status in the message)."""
        try:
            q, b = self._q0 + self._dq @ theta, self._b0 + self._db @ theta
            if self._updates:
                self._solver.update(q=q, b=b)
            else:
                self._solver = self._new_solver(q, b)
            solution = self._solver.solve()
        except Exception as error:  # Clarabel raises its own (PanicException, ValueError)
            raise cp.SolverError(f"CLARABEL: {error}") from None
        if str(solution.status) not in self.SOLVED:
            raise cp.SolverError(f"CLARABEL ended {solution.status}")
        return np.asarray(solution.x)[self._slice]

    def solve_through_cvxpy(self, theta: np.ndarray) -> np.ndarray:
        """The same through ``problem.solve`` (cvxpy's whole per-solve path): the reference
        :meth:`solve` replaces, to check it against."""
        self._assign(theta)
        self.problem.solve(solver=cp.CLARABEL)
        if self.problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            raise cp.SolverError(f"cvxpy ended {self.problem.status}")
        return np.asarray(self.variable.value)


@dataclass(frozen=True)
class MPCSettings:
    """The MPC's horizon (samples), weights and safety back-off."""

    horizon: int = 12
    tracking: float = 1.0
    """Weight of (T_R - T_set)², per K²."""
    move: float = 0.0005
    """Weight of the move ΔQ̇², per (1000 kJ/h)²."""
    terminal: float = 10.0
    """Factor on the last predicted sample's tracking weight."""
    backoff: float = 0.3
    """T_R is kept below the safety limit less this, K."""
    slack: float = 1e3
    """Weight of the softened safety constraint's slack, per K."""


class MPCController(_Controller):
    """Linear MPC, one QP per sample in cvxpy (module docstring). State: the last Q̇ applied."""

    SCALE = 1000.0
    """Q̇ in the QP is in units of 1000 kJ/h."""

    def __init__(self, scenario: ReactorScenario, settings: MPCSettings | None = None) -> None:
        super().__init__(scenario, 1)
        self.settings = s = settings or MPCSettings()
        self.model = model = _LinearModel(scenario)
        n = s.horizon
        # Predicted δT_R[i] (i = 1..n) = P_x δx_0 + P_d δd + G δu.
        powers = [np.eye(4)]
        for _ in range(n):
            powers.append(model.phi_x @ powers[-1])
        c = model.output
        p_x = np.array([c @ powers[i + 1] for i in range(n)])
        p_d = np.array([sum(c @ powers[j] @ model.phi_d for j in range(i + 1)) for i in range(n)])
        g = np.zeros((n, n))
        for i in range(n):
            for j in range(i + 1):
                g[i, j] = c @ powers[i - j] @ model.gamma * self.SCALE
        self._free = np.hstack([p_x, p_d[:, None]])
        self.prediction = (self._free, g)
        """(P, G): predicted δT_R = P (δx_0, δT_in) + G u (u in units of :attr:`SCALE`)."""
        self._x0 = cp.Parameter(n, name="free_response")
        self._target = cp.Parameter(name="setpoint")
        self._previous = cp.Parameter(name="previous_heat")
        self._ceiling = cp.Parameter(name="ceiling")
        u = cp.Variable(n, name="heat")
        slack = cp.Variable(n, nonneg=True, name="slack")
        weights = np.full(n, s.tracking)
        weights[-1] *= s.terminal
        predicted = self._x0 + g @ u
        moves = cp.hstack([u[0] - self._previous, cp.diff(u)])
        low, high = (
            (limit - model.point.heat) / self.SCALE for limit in scenario.operation.heat_range
        )
        self._problem = cp.Problem(
            cp.Minimize(
                cp.sum(cp.multiply(weights, cp.square(predicted - self._target)))
                + s.move * cp.sum_squares(moves)
                + s.slack * cp.sum(slack)
            ),
            [u >= low, u <= high, predicted <= self._ceiling + slack],
        )
        self._u = u
        self.solves = 0

    @cached_property
    def qp(self) -> ParametricQP:
        """The QP compiled once, at the first solve (:class:`ParametricQP`); θ = (free response,
        set point, last Q̇, ceiling), deviations from the operating point, Q̇ in units of
        :attr:`SCALE`."""
        return ParametricQP(
            self._problem, [self._x0, self._target, self._previous, self._ceiling], self._u
        )

    def reset(self, context, applied_heat: float) -> None:
        context.SetDiscreteState(self._state, [applied_heat])

    def _update(self, context, discrete_state) -> None:
        discrete_state.get_mutable_vector(self._state).SetAtIndex(0, self._applied.Eval(context)[0])

    def parameters(self, estimate: np.ndarray, setpoint: float, previous: float) -> np.ndarray:
        """The QP's θ (:attr:`qp`) for ``estimate``, ``setpoint`` (°C) and the last Q̇ applied
        ``previous`` (kJ/h)."""
        point = self.model.point
        dx = np.concatenate([estimate[:4] - point.state, [estimate[4] - point.inlet_temperature]])
        ceiling = self.scenario.regulate.safety_limit - self.settings.backoff - point.state[2]
        return np.concatenate(
            [
                self._free @ dx,
                [setpoint - point.state[2], (previous - point.heat) / self.SCALE, ceiling],
            ]
        )

    def _calc_heat(self, context, output) -> None:
        theta = self.parameters(
            self._estimate.Eval(context),
            self._setpoint.Eval(context)[0],
            context.get_discrete_state(self._state).GetAtIndex(0),
        )
        self.solves += 1
        try:
            u = self.qp.solve(theta)
        except cp.SolverError as error:
            raise ReactorFault(f"MPC: the QP solver failed ({error})") from None
        output.SetAtIndex(0, self.clamp(self.model.point.heat + self.SCALE * float(u[0])))


# Relay state layout: [sign, switches, last extreme, running max, running min, times..., peaks...]
_SIGN, _SWITCHES, _MAX, _MIN = range(4)
_RELAY_SLOTS = 24


@dataclass(frozen=True)
class RelayResult:
    """What one relay experiment found: K_u (kJ/(h K)), P_u (h), the full periods seen."""

    ultimate_gain: float
    ultimate_period: float
    periods: int


class RelayTuner(LeafSystem):
    """The relay experiment (module docstring). Ports: ``estimate`` in, ``heat`` out.
    Parameters: (T_ref °C, Q̇_0 kJ/h, d kJ/h, hysteresis K)."""

    def __init__(self, scenario: ReactorScenario) -> None:
        super().__init__()
        self.scenario = scenario
        self.limits = scenario.operation.heat_range
        self._estimate = self.DeclareVectorInputPort("estimate", ESTIMATE_SIZE)
        self._parameters = self.DeclareNumericParameter(BasicVector([0.0, 0.0, 0.0, 0.0]))
        self._state = self.DeclareDiscreteState(4 + 2 * _RELAY_SLOTS)
        self.DeclarePeriodicDiscreteUpdateEvent(scenario.sample_period, 0.0, self._update)
        self.DeclareVectorOutputPort(
            "heat",
            1,
            self._calc_heat,
            prerequisites_of_calc={self.xd_ticket(), self.all_parameters_ticket()},
        )

    def start(self, context, reference: float, applied_heat: float) -> None:
        """Begin an experiment around T_ref = ``reference`` from ``applied_heat``."""
        tune = self.scenario.tune
        context.get_mutable_numeric_parameter(self._parameters).SetFromVector(
            [reference, applied_heat, tune.amplitude, tune.hysteresis]
        )
        state = np.zeros(4 + 2 * _RELAY_SLOTS)
        state[_SIGN] = 1.0
        state[_MAX], state[_MIN] = -math.inf, math.inf
        context.SetDiscreteState(self._state, state)

    def _update(self, context, discrete_state) -> None:
        reference, _, _, hysteresis = context.get_numeric_parameter(self._parameters).get_value()
        state = context.get_discrete_state(self._state).get_value().copy()
        t_r = self._estimate.Eval(context)[2]
        state[_MAX], state[_MIN] = max(state[_MAX], t_r), min(state[_MIN], t_r)
        error = t_r - reference
        switch = (state[_SIGN] > 0 and error > hysteresis) or (
            state[_SIGN] < 0 and error < -hysteresis
        )
        if switch:
            index = int(state[_SWITCHES])
            if index < _RELAY_SLOTS:
                state[4 + index] = context.get_time()
                # The extreme of the half period that ends: a maximum when heating stops.
                state[4 + _RELAY_SLOTS + index] = state[_MAX] if state[_SIGN] > 0 else state[_MIN]
                state[_SWITCHES] = index + 1
            state[_SIGN] = -state[_SIGN]
            state[_MAX], state[_MIN] = -math.inf, math.inf
        discrete_state.get_mutable_vector(self._state).SetFromVector(state)

    def _calc_heat(self, context, output) -> None:
        _, bias, amplitude, _ = context.get_numeric_parameter(self._parameters).get_value()
        sign = context.get_discrete_state(self._state).GetAtIndex(_SIGN)
        output.SetAtIndex(0, min(max(bias + sign * amplitude, self.limits[0]), self.limits[1]))

    def result(self, context) -> RelayResult | None:
        """K_u and P_u from the switches after the first (the first half period starts from
        rest); None without two full periods after it."""
        state = context.get_discrete_state(self._state).get_value()
        count = int(state[_SWITCHES])
        times = state[4 : 4 + count][1:]
        peaks = state[4 + _RELAY_SLOTS : 4 + _RELAY_SLOTS + count][1:]
        periods = (len(times) - 1) // 2
        if periods < 1:
            return None
        amplitude = 0.5 * float(np.mean(np.abs(np.diff(peaks))))
        period = float(np.mean(times[2:] - times[:-2]))
        if not (amplitude > 0 and period > 0):
            return None
        _, _, d, _ = context.get_numeric_parameter(self._parameters).get_value()
        return RelayResult(4 * d / (math.pi * amplitude), period, periods)


OPEN_LOOP, RELAY = "open-loop", "relay"


class HeatSelector(LeafSystem):
    """Which command reaches the plant. Ports: one input per name of ``sources`` (kJ/h) and
    ``heat`` out. Parameters: (the selected source's index, the open-loop Q̇ kJ/h); index -1
    selects the open-loop value."""

    def __init__(self, sources: tuple[str, ...]) -> None:
        super().__init__()
        self.sources = sources
        self._inputs = [self.DeclareVectorInputPort(name, 1) for name in sources]
        self._parameters = self.DeclareNumericParameter(BasicVector([-1.0, 0.0]))
        self.DeclareVectorOutputPort(
            "heat",
            1,
            self._calc_heat,
            prerequisites_of_calc={self.all_input_ports_ticket(), self.all_parameters_ticket()},
        )

    def select(self, context, source: str, open_loop_heat: float = 0.0) -> None:
        index = -1 if source == OPEN_LOOP else self.sources.index(source)
        context.get_mutable_numeric_parameter(self._parameters).SetFromVector(
            [index, open_loop_heat]
        )

    def _calc_heat(self, context, output) -> None:
        index, heat = context.get_numeric_parameter(self._parameters).get_value()
        if index >= 0:
            heat = self._inputs[int(index)].Eval(context)[0]
        output.SetAtIndex(0, heat)

"""Model-based reliability of the reactor's primitives, from the linearised model.

The model is the plant linearised at the estimators' operating point (Q̇ = -5000 kJ/h, nominal
inlet) and discretised over the sample period, the sensors as linear lags with Gaussian noise
(the quantisation as uniform noise of variance q²/12), the per-episode inlet and thermocouple
offset Gaussian, and the primitives' own linear laws: the Kalman filter's step (the same filterpy
code the station runs: its covariance and gains do not depend on the data, so the filter is an
affine map of its readings), the moving average, the PI and LQR laws (with the station's limits
and anti-windup) and the MPC's unconstrained optimum within the limits. Every quantity of a
window is then an affine function ``μ + M w`` of the episode's
standard normal draws ``w`` (inlet, offset, one noise draw per sensor and sample) about the mean
trajectory (``w = 0``, on which the input limits and the anti-windup act as in the station), so
Gaussian under the model:

- **estimate**: the window's errors ``ε = T̂_R - T_R`` (12 samples); the spec ``Σ ε² <= n eps²``
  is a ball, whose exact Gaussian probability is Imhof's (:func:`analysis.bounds.
  gaussian_ball_probability`); certified bound: the Gaussian probability of the inscribed box
  ``|ε_k| <= eps`` (Genz); distribution-free: the generalised Chebyshev SDP of that box (cvxpy;
  any law with the model's mean and covariance). The window's covariance is the filter's exact
  transient from its prior; the steady state its recursion converges to is the solution of the
  filter's discrete Riccati equation (:func:`riccati_covariance`, checked against filterpy).
- **regulate**: the regulation window's T_R and the final window's c_B; the spec is a box (T_R <=
  T_max throughout; |T_R - T_set| <= ΔT and c_B in its band in the final window), whose exact
  Gaussian probability is Genz's; distribution-free: the Chebyshev SDP of the same box. The
  window is the closed loop's transient (set point and load steps); for a loop driven by white
  noise alone its stationary covariance is the discrete Lyapunov equation's solution
  (:func:`stationary_covariance`).

What the linearisation leaves out is listed in :data:`LEFT_OUT`. The relay experiment (``tune``)
and the PI it tunes (``regulate-tuned``) switch: the linear model has no prediction for them, and
they are measured only (their rows are not in the agreement table).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy import linalg, stats

from analysis.agreement import Key, ModelPrediction
from analysis.bounds import (
    chebyshev_box_bound,
    gaussian_ball_probability,
    gaussian_box_probability,
)
from systems.reactor.controllers import PI_TUNINGS, LQRController, MPCController, PITuning
from systems.reactor.estimators import ESTIMATORS, FilterModel, KalmanEstimator
from systems.reactor.plant import jacobians, steady_state
from systems.reactor.primitive_specs import FOULED, STATE_NAMES
from systems.reactor.scenario import ReactorScenario, SensorParameters

LEFT_OUT = (
    "the plant's nonlinearity away from the operating point (Arrhenius rates: the linear model "
    "is exact only for small deviations from T_R = 133.7 °C)",
    "the sensors' quantisation (replaced by uniform noise of the same variance)",
    "a saturation of Q̇ (-8500 <= Q̇ <= 0 kJ/h) or an anti-windup switch driven by the noise: the "
    "limits act on the mean trajectory, about which the rest is linearised",
    "the MPC's safety constraint (T_R below the limit less a back-off): its unconstrained "
    "optimum, clipped to the input limits, is the model",
    "the unscented filter's nonlinearity (it is predicted as the Kalman filter, its first-order "
    "equal)",
    "the relay experiment and the PI it tunes (a switching loop: measured only)",
)
"""What the linear model of this module leaves out."""

MODELLED_EVENTS = ("estimate", "regulate")
DIFFERENCE_STEP = 1e-3
"""The step (in standard deviations of a draw) of the linearisation about the mean trajectory."""
"""The events with a model prediction."""


@dataclass(frozen=True)
class Window:
    """A window's outputs as an affine map of the episode's standard normal draws: mean ``mean``
    and ``gain`` (outputs x draws), so that the covariance is ``gain @ gain.T``."""

    mean: np.ndarray
    gain: np.ndarray

    @property
    def covariance(self) -> np.ndarray:
        return self.gain @ self.gain.T


class LinearReactor:
    """The linearised reactor, its sensors and the primitives' linear laws, for one scenario and
    one environment state."""

    def __init__(self, scenario: ReactorScenario, state: int) -> None:
        self.scenario = scenario
        self.fouled = state == FOULED
        model = FilterModel(scenario, "both")
        self.point = model.point
        op, p = scenario.operation, scenario.plant
        a, b, e = jacobians(
            self.point.state,
            op.feed,
            self.point.heat,
            op.inlet_concentration,
            op.inlet_temperature,
            p,
        )
        m = np.zeros((7, 7))
        m[:4, :4], m[:4, 4:6], m[:4, 6] = a, e, b[:, 1]
        exponential = linalg.expm(m * scenario.sample_period)
        self.phi = exponential[:6, :6]  # (δx, δc_A0, δT_in)
        self.gamma = exponential[:6, 6]
        start = steady_state(
            op.feed, op.start_heat, op.inlet_concentration, op.inlet_temperature, p
        )
        a0, _, e0 = jacobians(
            start, op.feed, op.start_heat, op.inlet_concentration, op.inlet_temperature, p
        )
        self.start = start - self.point.state
        self.start_sensitivity = -np.linalg.solve(a0, e0)  # ∂x_ss/∂(c_A0, T_in)
        r = scenario.randomness
        self.inlet_sd = np.array([r.inlet_concentration_sd, r.inlet_temperature_sd])

    def _lag(self, sensor: SensorParameters) -> float:
        lag = sensor.fouled_lag if self.fouled else sensor.lag
        return math.exp(-self.scenario.sample_period / lag) if lag > 0 else 0.0

    @cached_property
    def draws(self) -> int:
        """Standard normal draws of an episode: inlet (2), offset (1), then per sample the
        thermocouple's and the RTD's noise (with their quantisation)."""
        return 3 + 2 * self.samples

    @cached_property
    def samples(self) -> int:
        s = self.scenario
        return s.samples(s.estimate.duration) + s.samples(s.regulate.duration)

    def simulate(
        self,
        w: np.ndarray,
        sensors: str,
        estimator: str,
        controller: Callable[[np.ndarray, np.ndarray, float], float] | None,
    ) -> dict[str, np.ndarray]:
        """The linear episode for draws ``w``: the observe window (open loop), then, with a
        ``controller`` ``(estimate, previous estimate, setpoint) -> Q̇`` (the station's
        controllers update their states from the previous sample's estimate), the regulation
        window. Returns per sample
        T_R, T̂_R and c_B (absolute values) and the Q̇ applied from it (kJ/h)."""
        s = self.scenario
        tc, rtd = s.thermocouple, s.rtd
        a_tc, a_rtd = self._lag(tc), self._lag(rtd)
        sd_tc = math.sqrt(tc.noise**2 + tc.quantum**2 / 12)
        sd_rtd = math.sqrt(rtd.noise**2 + rtd.quantum**2 / 12)
        inlet = self.inlet_sd * w[:2]
        offset = (tc.fouled_offset_mean + tc.fouled_offset_sd * w[2]) if self.fouled else 0.0
        z = np.concatenate([self.start + self.start_sensitivity @ inlet, inlet])
        lag_tc = lag_rtd = z[2]
        system = _estimator(s, estimator, sensors)
        filter_state = system.initial_state()
        base = self.point.state[2]
        observe = s.samples(s.estimate.duration)
        heat = s.estimate.heat
        t_r, t_hat, c_b, applied = [], [], [], []
        for k in range(self.samples if controller else observe):
            if controller is not None and k == observe + s.samples(s.regulate.duration) // 2:
                z[5] += s.regulate.load_step
            lag_tc = a_tc * lag_tc + (1 - a_tc) * z[2]
            lag_rtd = a_rtd * lag_rtd + (1 - a_rtd) * z[2]
            readings = base + np.array(
                [
                    lag_tc + offset + sd_tc * w[3 + 2 * k],
                    lag_rtd + sd_rtd * w[4 + 2 * k],
                ]
            )
            previous = system.estimate_of(filter_state)
            filter_state = system.step(filter_state, readings, heat, k > 0)
            estimate = system.estimate_of(filter_state)
            if controller is not None and k >= observe:
                heat = controller(estimate, previous, s.regulate.setpoint)
            t_r.append(base + z[2])
            t_hat.append(estimate[2])
            c_b.append(self.point.state[1] + z[1])
            applied.append(heat)
            z = self.phi @ z + self.gamma * (heat - self.point.heat)
        return {
            "T_R": np.array(t_r),
            "T_hat": np.array(t_hat),
            "c_B": np.array(c_b),
            "heat": np.array(applied),
        }

    def window(self, outputs: Callable[[np.ndarray], np.ndarray]) -> Window:
        """``outputs`` linearised about the mean trajectory (``w = 0``): its mean, and its
        derivative in ``w`` by differences of :data:`DIFFERENCE_STEP` (exact where the episode is
        affine in ``w``; where an input limit is active on the mean trajectory, the input does not
        respond to the draws)."""
        zero = outputs(np.zeros(self.draws))
        h = DIFFERENCE_STEP
        columns = [(outputs(h * unit) - zero) / h for unit in np.eye(self.draws)]
        return Window(zero, np.array(columns).T)


# -- the control laws, linear --------------------------------------------------------------


Law = Callable[[np.ndarray, np.ndarray, float], float]
"""``(estimate, previous estimate, setpoint) -> Q̇`` (kJ/h)."""


def _clamp(scenario: ReactorScenario, heat: float) -> float:
    low, high = scenario.operation.heat_range
    return min(max(heat, low), high)


def pi_law(scenario: ReactorScenario, tuning: PITuning) -> Law:
    """The station's PI: Q̇ = Q̇_0 + K_p (e + z / T_i) within the limits, z the integral of e
    (K h) by the previous samples' errors with conditional integration, Q̇_0 the observe window's
    heat (the bumpless start)."""
    state = {"z": 0.0}
    low, high = scenario.operation.heat_range

    def unclamped(error: float) -> float:
        return scenario.estimate.heat + tuning.gain * (error + state["z"] / tuning.integral_time)

    def law(estimate: np.ndarray, previous: np.ndarray, setpoint: float) -> float:
        error = setpoint - previous[2]
        heat = unclamped(error)
        if not ((heat > high and error > 0) or (heat < low and error < 0)):
            state["z"] += error * scenario.sample_period
        return _clamp(scenario, unclamped(setpoint - estimate[2]))

    return law


@functools.lru_cache(maxsize=16)
def _controller(scenario: ReactorScenario, kind: str) -> LQRController | MPCController:
    """The station's LQR or MPC for ``scenario``, built once (the laws read only its gain and
    model, which hold no state of an episode)."""
    return LQRController(scenario) if kind == "LQR" else MPCController(scenario)


@functools.lru_cache(maxsize=16)
def _estimator(scenario: ReactorScenario, estimator: str, sensors: str):
    """The station's estimator system, built once: its :meth:`step` is a function of the state
    it is handed (the UKF stands as the Kalman filter, its first-order equal)."""
    return (KalmanEstimator if estimator == "UKF" else ESTIMATORS[estimator])(scenario, sensors)


def lqr_law(scenario: ReactorScenario) -> Law:
    """The station's LQR with its integral state (conditional integration, the limits)."""
    lqr = _controller(scenario, "LQR")
    state = {"z": 0.0}
    low, high = scenario.operation.heat_range

    def command(estimate: np.ndarray, setpoint: float) -> float:
        dx_ss, du_ss = lqr.model.target(setpoint, estimate[4])
        dx = estimate[:4] - lqr.model.point.state - dx_ss
        return float(lqr.model.point.heat + du_ss - lqr.gain @ np.concatenate([dx, [state["z"]]]))

    def law(estimate: np.ndarray, previous: np.ndarray, setpoint: float) -> float:
        heat, error = command(previous, setpoint), previous[2] - setpoint
        if not ((heat > high and error < 0) or (heat < low and error > 0)):
            state["z"] += error
        return _clamp(scenario, command(estimate, setpoint))

    return law


def mpc_law(scenario: ReactorScenario) -> Law:
    """The MPC's unconstrained optimum within the input limits: the first move of the QP's
    minimiser without its inequality constraints, clipped."""
    mpc = _controller(scenario, "MPC")
    free, g = mpc.prediction
    s, n = mpc.settings, mpc.settings.horizon
    weights = np.full(n, s.tracking)
    weights[-1] *= s.terminal
    difference = np.eye(n) - np.eye(n, k=-1)
    hessian = g.T @ (weights[:, None] * g) + s.move * difference.T @ difference
    point = mpc.model.point
    state = {"previous": scenario.estimate.heat}

    def law(estimate: np.ndarray, previous_estimate: np.ndarray, setpoint: float) -> float:
        dx = np.concatenate([estimate[:4] - point.state, [estimate[4] - point.inlet_temperature]])
        residual = free @ dx - (setpoint - point.state[2])
        previous = (state["previous"] - point.heat) / mpc.SCALE
        gradient = g.T @ (weights * residual) - s.move * previous * difference[0]
        u = -np.linalg.solve(hessian, gradient)
        heat = _clamp(scenario, point.heat + mpc.SCALE * float(u[0]))
        state["previous"] = heat
        return heat

    return law


def control_law(scenario: ReactorScenario, algorithm: str) -> Law:
    """A fresh linear law of the regulate event's ``algorithm``."""
    if algorithm in PI_TUNINGS:
        return pi_law(scenario, PI_TUNINGS[algorithm])
    if algorithm == "LQR":
        return lqr_law(scenario)
    if algorithm == "MPC":
        return mpc_law(scenario)
    raise ValueError(f"no linear law for {algorithm!r}")


# -- Riccati and Lyapunov -------------------------------------------------------------------


def riccati_covariance(scenario: ReactorScenario, sensors: str) -> np.ndarray:
    """The Kalman filter's steady-state prior error covariance: the solution P of the filter
    model's discrete algebraic Riccati equation P = F P Fᵀ + Q - F P Hᵀ (H P Hᵀ + R)⁻¹ H P Fᵀ."""
    model = FilterModel(scenario, sensors)
    return linalg.solve_discrete_are(
        model.transition.T, model.output.T, model.process_noise, model.measurement_noise
    )


def stationary_covariance(closed_loop: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """The stationary covariance X = A X Aᵀ + N of a stable linear system driven by white noise
    of covariance N (the discrete Lyapunov equation)."""
    return linalg.solve_discrete_lyapunov(closed_loop, noise)


# -- the predictions ------------------------------------------------------------------------


GENZ_ERROR = 1e-4
"""The absolute error of the box integrations (Genz), far below the Monte Carlo's resolution."""
SLACK_TAIL = 1e-4
"""A sample of a spec's box whose Gaussian probability of leaving its interval is below this is
left out of the joint integration (its tail is subtracted for the certified bound)."""


def box_probabilities(
    mean: np.ndarray,
    covariance: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    distribution_free: bool = True,
) -> tuple[float, float, float]:
    """(point, certified, distribution-free) for ``P(lower <= x <= upper)``: the exact Gaussian
    probability over the binding coordinates (those whose marginal tail exceeds
    :data:`SLACK_TAIL`), itself less the others' Gaussian tails (a certified lower bound), and
    the Chebyshev SDP of the binding box less the others' Cantelli tails (distribution-free;
    NaN without ``distribution_free``: the SDP is most of the model's cost)."""
    sd = np.sqrt(np.diag(covariance))
    below = stats.norm.cdf((lower - mean) / sd)
    above = stats.norm.sf((upper - mean) / sd)
    binding = below + above > SLACK_TAIL
    slack_tail = float(np.sum((below + above)[~binding]))
    cantelli = 0.0
    for i in np.flatnonzero(~binding):
        for gap in (mean[i] - lower[i], upper[i] - mean[i]):
            if np.isfinite(gap):
                cantelli += sd[i] ** 2 / (sd[i] ** 2 + gap**2)
    if not binding.any():
        free = max(0.0, 1.0 - cantelli) if distribution_free else math.nan
        return 1.0, max(0.0, 1.0 - slack_tail), free
    index = np.ix_(binding, binding)
    point = gaussian_box_probability(
        mean[binding],
        covariance[index],
        lower[binding],
        upper[binding],
        absolute_error=GENZ_ERROR,
    )
    free = math.nan
    if distribution_free:
        chebyshev = chebyshev_box_bound(
            mean[binding], covariance[index], lower[binding], upper[binding]
        ).probability_lower_bound
        free = float(np.clip(chebyshev - cantelli, 0.0, 1.0))
    return float(np.clip(point, 0.0, 1.0)), float(np.clip(point - slack_tail, 0.0, 1.0)), free


def estimate_prediction(
    scenario: ReactorScenario,
    state: int,
    estimator: str,
    sensors: str,
    distribution_free: bool = True,
) -> ModelPrediction:
    linear = LinearReactor(scenario, state)
    window = linear.window(
        lambda w: (lambda out: out["T_hat"] - out["T_R"])(
            linear.simulate(w, sensors, estimator, None)
        )
    )
    n, eps = len(window.mean), scenario.estimate.eps
    covariance = window.covariance + 1e-12 * np.eye(n)
    point = gaussian_ball_probability(covariance, eps * math.sqrt(n), window.mean)
    box = np.full(n, eps)
    _, certified, free = box_probabilities(window.mean, covariance, -box, box, distribution_free)
    return ModelPrediction(
        point=float(np.clip(point, 0.0, 1.0)),
        bound=float(np.clip(min(certified, point), 0.0, 1.0)),
        distribution_free=float(free),
        method="linearised plant and sensors, the estimator's own affine step: Gaussian RMS "
        "ball (Imhof)",
        bound_method="the Gaussian probability of the inscribed box |error| <= eps per sample "
        "(Genz); distribution-free: Chebyshev SDP of that box (cvxpy)",
        note="UKF predicted as the KF" if estimator == "UKF" else "",
    )


REGULATION_PARTS = ("final band", "safety limit", "product band")
"""The regulation spec's three parts: every sample of the final window within ±ΔT of T_set; T_R
never above the safety limit; c_B within its band over the final window."""


@functools.lru_cache(maxsize=64)
def regulation_window(
    scenario: ReactorScenario, state: int, controller: str, estimator: str
) -> tuple[Window, dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    """The regulation window's outputs (T_R over the regulation, then c_B over its final window)
    as a :class:`Window`, and each of :data:`REGULATION_PARTS` as (the outputs it bounds, lower,
    upper); kept for the process (the prediction and :func:`regulation_parts` share it)."""
    from systems.reactor.primitive_specs import CONTROL_SETUP, SENSORS

    sensors = next(v for v, execution in SENSORS.values if execution == CONTROL_SETUP[0])
    linear = LinearReactor(scenario, state)
    spec = scenario.regulate
    observe = scenario.samples(scenario.estimate.duration)
    final = scenario.samples(spec.final)

    def outputs(w: np.ndarray) -> np.ndarray:
        out = linear.simulate(w, sensors, estimator, control_law(scenario, controller))
        return np.concatenate([out["T_R"][observe:], out["c_B"][-final:]])

    window = linear.window(outputs)
    n_t = len(window.mean) - final
    band = np.arange(n_t - final, n_t)
    parts = {
        "final band": (
            band,
            np.full(final, spec.setpoint - spec.tolerance),
            np.full(final, spec.setpoint + spec.tolerance),
        ),
        "safety limit": (np.arange(n_t), np.full(n_t, -np.inf), np.full(n_t, spec.safety_limit)),
        "product band": (
            np.arange(n_t, n_t + final),
            np.full(final, spec.product_band[0]),
            np.full(final, spec.product_band[1]),
        ),
    }
    return window, parts


def regulate_prediction(
    scenario: ReactorScenario,
    state: int,
    controller: str,
    estimator: str,
    distribution_free: bool = True,
) -> ModelPrediction:
    window, parts = regulation_window(scenario, state, controller, estimator)
    lower = np.full(len(window.mean), -np.inf)
    upper = np.full(len(window.mean), np.inf)
    for index, low, high in parts.values():
        lower[index] = np.maximum(lower[index], low)
        upper[index] = np.minimum(upper[index], high)
    covariance = window.covariance + 1e-12 * np.eye(len(window.mean))
    point, certified, free = box_probabilities(
        window.mean, covariance, lower, upper, distribution_free
    )
    return ModelPrediction(
        point=point,
        bound=certified,
        distribution_free=free,
        method="linearised closed loop (plant, sensors, estimator, linear law): Gaussian box "
        "probability of the spec (Genz) over its binding samples",
        bound_method="the same less the other samples' Gaussian tails (Bonferroni); "
        "distribution-free: Chebyshev SDP of the binding samples' box (cvxpy) less the others' "
        "Cantelli tails",
        note="UKF predicted as the KF" if estimator == "UKF" else "",
    )


def regulation_parts(
    scenario: ReactorScenario, state: int, controller: str, estimator: str
) -> dict[str, float]:
    """The model's Gaussian probability of each of :data:`REGULATION_PARTS` on its own (Genz);
    ``"binding sample"``, the regulation's sample where T_R is likeliest above the safety limit
    under the model, and T_R's ``"mean there"`` (°C) and ``"spread there"`` (its standard
    deviation, K)."""
    window, parts = regulation_window(scenario, state, controller, estimator)
    covariance = window.covariance + 1e-12 * np.eye(len(window.mean))
    probabilities = {}
    for name, (index, low, high) in parts.items():
        probabilities[name] = float(
            np.clip(
                gaussian_box_probability(
                    window.mean[index],
                    covariance[np.ix_(index, index)],
                    low,
                    high,
                    absolute_error=GENZ_ERROR,
                ),
                0.0,
                1.0,
            )
        )
    t_r = parts["safety limit"][0]
    sd = np.sqrt(np.diag(covariance)[t_r])
    binding = int(
        np.argmax(stats.norm.sf((scenario.regulate.safety_limit - window.mean[t_r]) / sd))
    )
    probabilities["binding sample"] = binding
    probabilities["mean there"] = float(window.mean[t_r][binding])
    probabilities["spread there"] = float(sd[binding])
    return probabilities


def model_predictions(
    keys: Sequence[Key],
    scenario: ReactorScenario | None = None,
    distribution_free: bool = True,
) -> dict[Key, ModelPrediction]:
    """The model row of every key of a modelled event (:data:`MODELLED_EVENTS`); without
    ``distribution_free`` the rows have no distribution-free bound (NaN)."""
    scenario = scenario or ReactorScenario()
    predictions: dict[Key, ModelPrediction] = {}
    computed: dict[Key, ModelPrediction] = {}
    for key in keys:
        event, algorithm, state_name, condition = key
        state = STATE_NAMES.index(state_name)
        # The UKF is predicted as the KF: one computation serves both rows.
        if event == "estimate":
            memo = (event, "KF" if algorithm == "UKF" else algorithm, state_name, condition)
            if memo not in computed:
                computed[memo] = estimate_prediction(
                    scenario, state, memo[1], condition, distribution_free
                )
        elif event == "regulate":
            memo = (event, algorithm, state_name, "KF" if condition == "UKF" else condition)
            if memo not in computed:
                computed[memo] = regulate_prediction(
                    scenario, state, algorithm, memo[3], distribution_free
                )
        else:
            continue
        predictions[key] = computed[memo]
    return predictions

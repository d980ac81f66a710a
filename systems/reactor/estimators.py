"""The reactor's state estimators as ``LeafSystem``s: moving average, linear Kalman filter
(``filterpy.kalman.KalmanFilter`` on the linearised model) and unscented Kalman filter
(``filterpy.kalman.UnscentedKalmanFilter`` on the nonlinear model).

Every estimator samples at the sensors' period. Ports: ``measurement`` ((y_TC, y_RTD), °C; the
readings of the sensors the configuration does not use are ignored) and ``heat`` (the Q̇ applied
over the last sample period, kJ/h) in; ``estimate`` out: (c_A mol/l, c_B mol/l, T_R °C, T_K °C,
T_in °C). The filters' state and covariance live in the context's discrete state; the filterpy
objects only compute each step.

The filters' model (:class:`FilterModel`) is the plant, the inlet temperature as a random walk
(so that an unknown inlet is estimated rather than left as an offset: c_A0's effect on T_R is
lumped into it), and per sensor used: the RTD's lag state s (the lag of the *clean* RTD; the
thermocouple's 3 s lag is neglected at a 30 s sample) and, when both sensors are used, the
thermocouple's offset b as a random walk (observable only beside the RTD). The state is
z = (c_A, c_B, T_R, T_K, T_in[, s][, b]); the measurements y_TC = T_R + b, y_RTD = a s + (1-a) T_R.

The moving average measures only T_R: the mean of the last ``window`` readings (the two sensors'
mean when both are used); the other entries of its estimate are the operating point's (T_K moved
by T̂_R's deviation) and the nominal inlet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from filterpy.kalman import KalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter
from pydrake.systems.framework import LeafSystem

from systems.reactor.plant import (
    OperatingPoint,
    ReactorFault,
    discretised,
    operating_point,
    rk4_points,
    steady_state,
)
from systems.reactor.scenario import ReactorScenario

SENSOR_SETS = ("TC", "RTD", "both")
"""Which sensors an estimator reads: the thermocouple, the RTD, or both."""
ESTIMATE_SIZE = 5
"""(c_A, c_B, T_R, T_K, T_in)."""


@dataclass(frozen=True)
class FilterTuning:
    """The filters' noise model (per sample of 30 s)."""

    state_sd: tuple[float, float, float, float] = (0.005, 0.005, 0.05, 0.1)
    """Process noise of (c_A, c_B, T_R, T_K): model error, mol/l and K per sample."""
    inlet_sd: float = 0.3
    """Random walk of T_in, K per sample."""
    offset_sd: float = 0.02
    """Random walk of the thermocouple's offset, K per sample."""
    initial_sd: tuple[float, ...] = (0.1, 0.05, 1.0, 1.5, 2.0, 1.0, 0.5)
    """Prior standard deviations of z (the unused entries dropped)."""


def estimator_operating_point(scenario: ReactorScenario) -> OperatingPoint:
    """The point the model-based estimators and controllers linearise at: the steady state under
    the observe window's heat and the nominal inlet."""
    op = scenario.operation
    return operating_point(
        op.feed,
        scenario.estimate.heat,
        op.inlet_concentration,
        op.inlet_temperature,
        scenario.plant,
    )


class FilterModel:
    """The Kalman filters' model of the plant and of the sensors of ``sensors`` (module
    docstring), linear (``transition``, ``heat_gain``, ``output``) and nonlinear (``fx``,
    ``hx``), with its noise covariances."""

    def __init__(
        self, scenario: ReactorScenario, sensors: str, tuning: FilterTuning | None = None
    ) -> None:
        if sensors not in SENSOR_SETS:
            raise ValueError(f"unknown sensor set {sensors!r} ({', '.join(SENSOR_SETS)})")
        self.scenario = scenario
        self.sensors = sensors
        self.tuning = tuning or FilterTuning()
        self.point = estimator_operating_point(scenario)
        self.uses_tc = sensors in ("TC", "both")
        self.uses_rtd = sensors in ("RTD", "both")
        self.lag = 5 if self.uses_rtd else None
        self.offset = (6 if self.uses_rtd else 5) if sensors == "both" else None
        self.size = 5 + self.uses_rtd + (sensors == "both")
        self.rtd_a = math.exp(-scenario.sample_period / scenario.rtd.lag)

    @cached_property
    def prior(self) -> np.ndarray:
        """z before the first sample: the steady state under the start heat, nominal inlet."""
        op = self.scenario.operation
        z = self.nominal.copy()
        z[:4] = steady_state(
            op.feed,
            op.start_heat,
            op.inlet_concentration,
            op.inlet_temperature,
            self.scenario.plant,
        )
        if self.lag is not None:
            z[self.lag] = z[2]
        return z

    @cached_property
    def nominal(self) -> np.ndarray:
        """z at the operating point."""
        z = np.zeros(self.size)
        z[:4] = self.point.state
        z[4] = self.point.inlet_temperature
        if self.lag is not None:
            z[self.lag] = self.point.state[2]
        return z

    @cached_property
    def _discrete_plant(self) -> tuple[np.ndarray, np.ndarray]:
        return discretised(self.point, self.scenario.sample_period)

    @cached_property
    def transition(self) -> np.ndarray:
        """Φ: δz_{k+1} = Φ δz_k + Γ δQ̇_k (deviations from :attr:`nominal`)."""
        phi = np.zeros((self.size, self.size))
        phi[:5, :5] = self._discrete_plant[0]
        if self.lag is not None:
            phi[self.lag, self.lag] = self.rtd_a
            phi[self.lag, 2] = 1.0 - self.rtd_a
        if self.offset is not None:
            phi[self.offset, self.offset] = 1.0
        return phi

    @cached_property
    def heat_gain(self) -> np.ndarray:
        """Γ (size x 1), per kJ/h."""
        gamma = np.zeros((self.size, 1))
        gamma[:5, 0] = self._discrete_plant[1]
        return gamma

    @cached_property
    def output(self) -> np.ndarray:
        """H: the measurements' rows (thermocouple first)."""
        rows = []
        if self.uses_tc:
            row = np.zeros(self.size)
            row[2] = 1.0
            if self.offset is not None:
                row[self.offset] = 1.0
            rows.append(row)
        if self.uses_rtd:
            row = np.zeros(self.size)
            row[2] = 1.0 - self.rtd_a
            row[self.lag] = self.rtd_a
            rows.append(row)
        return np.array(rows)

    @cached_property
    def process_noise(self) -> np.ndarray:
        t = self.tuning
        sd = [*t.state_sd, t.inlet_sd]
        if self.lag is not None:
            sd.append(1e-3)
        if self.offset is not None:
            sd.append(t.offset_sd)
        return np.diag(np.square(sd))

    @cached_property
    def measurement_noise(self) -> np.ndarray:
        """R: noise variance plus the quantisation's q²/12, per sensor used."""
        s = self.scenario
        variances = []
        if self.uses_tc:
            variances.append(s.thermocouple.noise**2 + s.thermocouple.quantum**2 / 12)
        if self.uses_rtd:
            variances.append(s.rtd.noise**2 + s.rtd.quantum**2 / 12)
        return np.diag(variances)

    @cached_property
    def initial_covariance(self) -> np.ndarray:
        sd = list(self.tuning.initial_sd[:5])
        if self.lag is not None:
            sd.append(self.tuning.initial_sd[5])
        if self.offset is not None:
            sd.append(self.tuning.initial_sd[6])
        return np.diag(np.square(sd))

    def measurements(self, readings: np.ndarray) -> np.ndarray:
        """The readings this configuration uses, from (y_TC, y_RTD)."""
        return readings[[i for i, used in enumerate((self.uses_tc, self.uses_rtd)) if used]]

    def fx(self, sigmas: np.ndarray, dt: float, heat: float) -> np.ndarray:
        """The nonlinear model over one sample (RK4 of the plant at the estimated T_in) of every
        row of ``sigmas`` (sigma points x z) at once."""
        z = np.asarray(sigmas, dtype=float)
        out = z.copy()
        out[:, :4] = rk4_points(
            z[:, :4],
            z[:, 4],
            self.point.feed,
            heat,
            self.point.inlet_concentration,
            self.scenario.plant,
            dt,
        )
        if self.lag is not None:
            out[:, self.lag] = self.rtd_a * z[:, self.lag] + (1.0 - self.rtd_a) * z[:, 2]
        return out

    def hx(self, z: np.ndarray) -> np.ndarray:
        return self.output @ z

    def estimate(self, z: np.ndarray) -> np.ndarray:
        """The estimate port's value from z."""
        return np.asarray(z[:ESTIMATE_SIZE], dtype=float)


class _SampledEstimator(LeafSystem):
    """The ports, the sampling and the fault checks shared by the estimators; a subclass gives
    its discrete state's initial value (:meth:`initial_state`) and its step (:meth:`step`)."""

    def __init__(self, scenario: ReactorScenario, sensors: str, state_size: int) -> None:
        super().__init__()
        self.scenario = scenario
        self.sensors = sensors
        self._measurement = self.DeclareVectorInputPort("measurement", 2)
        self._heat = self.DeclareVectorInputPort("heat", 1)
        # [started, filter state...]
        self._state = self.DeclareDiscreteState(1 + state_size)
        self.DeclarePeriodicDiscreteUpdateEvent(scenario.sample_period, 0.0, self._update)
        self.DeclareVectorOutputPort(
            "estimate",
            ESTIMATE_SIZE,
            self._calc_estimate,
            prerequisites_of_calc={self.xd_ticket()},
        )

    def initial_state(self) -> np.ndarray:
        raise NotImplementedError

    def step(self, state: np.ndarray, readings: np.ndarray, heat: float, started: bool):
        """The next filter state from the last one, this sample's readings and the heat applied
        over the last period (``started``: whether a sample has been taken before)."""
        raise NotImplementedError

    def estimate_of(self, state: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def reset(self, context) -> None:
        """The estimator before its first sample (the operating point, the prior covariance)."""
        context.SetDiscreteState(self._state, np.concatenate([[0.0], self.initial_state()]))

    def _update(self, context, discrete_state) -> None:
        values = context.get_discrete_state(self._state).get_value()
        readings = self._measurement.Eval(context)
        new = self.step(values[1:], readings, float(self._heat.Eval(context)[0]), values[0] > 0)
        if not np.all(np.isfinite(new)):
            raise ReactorFault(f"{type(self).__name__}: the estimate is not finite")
        discrete_state.get_mutable_vector(self._state).SetFromVector(np.concatenate([[1.0], new]))

    def _calc_estimate(self, context, output) -> None:
        values = context.get_discrete_state(self._state).get_value()
        output.SetFromVector(self.estimate_of(values[1:]))


class MovingAverageEstimator(_SampledEstimator):
    """T̂_R = the mean of the last ``window`` readings (of the two sensors' mean when both are
    used); the rest of the estimate at the operating point (module docstring)."""

    def __init__(self, scenario: ReactorScenario, sensors: str) -> None:
        self.window = scenario.estimate.window
        self.model = FilterModel(scenario, sensors)
        super().__init__(scenario, sensors, self.window + 1)  # [count, buffer...]

    def initial_state(self) -> np.ndarray:
        return np.zeros(self.window + 1)

    def step(self, state, readings, heat, started):
        reading = float(np.mean(self.model.measurements(np.asarray(readings))))
        count = min(int(state[0]) + 1, self.window)
        buffer = np.concatenate([[reading], state[1:-1]])
        return np.concatenate([[count], buffer])

    def estimate_of(self, state):
        point = self.model.point
        count = int(state[0])
        t_r = float(np.mean(state[1 : 1 + count])) if count else float(point.state[2])
        shift = t_r - point.state[2]
        return np.array(
            [point.state[0], point.state[1], t_r, point.state[3] + shift, point.inlet_temperature]
        )


class KalmanEstimator(_SampledEstimator):
    """The linear Kalman filter (``filterpy.kalman.KalmanFilter``) on :class:`FilterModel`'s
    linearisation, in deviations from the operating point."""

    def __init__(self, scenario: ReactorScenario, sensors: str) -> None:
        self.model = model = FilterModel(scenario, sensors)
        n, m = model.size, len(model.output)
        super().__init__(scenario, sensors, n + n * n)
        kf = KalmanFilter(dim_x=n, dim_z=m, dim_u=1)
        kf.F, kf.B, kf.H = model.transition, model.heat_gain, model.output
        kf.Q, kf.R = model.process_noise, model.measurement_noise
        self.filter = kf

    def initial_state(self) -> np.ndarray:
        model = self.model
        return np.concatenate([model.prior - model.nominal, model.initial_covariance.ravel()])

    def step(self, state, readings, heat, started):
        model, kf, n = self.model, self.filter, self.model.size
        kf.x = state[:n].copy()
        kf.P = state[n:].reshape(n, n).copy()
        if started:
            kf.predict(u=np.array([heat - model.point.heat]))
        kf.update(model.measurements(np.asarray(readings)) - model.hx(model.nominal))
        return np.concatenate([kf.x, kf.P.ravel()])

    def estimate_of(self, state):
        return self.model.estimate(self.model.nominal + state[: self.model.size])


class BatchSigmaPoints(MerweScaledSigmaPoints):
    """filterpy's Van der Merwe scaled sigma points (its weights, its order: the mean, then
    x + U_k, then x - U_k for the rows U_k of U, UᵀU = (λ + n) P), formed at once rather than row
    by row, U from numpy's Cholesky without scipy's input checks (LinAlgError when P is not
    positive definite)."""

    def sigma_points(self, x, P) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n,):
            raise ValueError(f"expected size(x) {self.n}, but size is {x.size}")
        n = self.n
        lambda_ = self.alpha**2 * (n + self.kappa) - n
        upper = np.linalg.cholesky((lambda_ + n) * np.asarray(P, dtype=float)).T
        return np.concatenate([x[None, :], x + upper, x - upper])


class BatchUnscentedKalmanFilter(UnscentedKalmanFilter):
    """filterpy's unscented Kalman filter whose process model ``fx`` takes all sigma points at
    once (an array of one sigma point per row) and whose cross covariance is one product: the
    filter of filterpy's own loops over the sigma points, vectorised through its methods (with
    :class:`BatchSigmaPoints`)."""

    def compute_process_sigmas(self, dt, fx=None, **fx_args) -> None:
        fx = self.fx if fx is None else fx
        self.sigmas_f = fx(self.points_fn.sigma_points(self.x, self.P), dt, **fx_args)

    def cross_variance(self, x, z, sigmas_f, sigmas_h) -> np.ndarray:
        return (sigmas_f - x).T @ (self.Wc[:, None] * (sigmas_h - z))


class UnscentedEstimator(_SampledEstimator):
    """The unscented Kalman filter (``filterpy.kalman.UnscentedKalmanFilter``, Van der Merwe's
    scaled sigma points) on :class:`FilterModel`'s nonlinear model."""

    def __init__(self, scenario: ReactorScenario, sensors: str) -> None:
        self.model = model = FilterModel(scenario, sensors)
        n, m = model.size, len(model.output)
        super().__init__(scenario, sensors, n + n * n)
        points = BatchSigmaPoints(n, alpha=1.0, beta=2.0, kappa=0.0)
        ukf = BatchUnscentedKalmanFilter(
            dim_x=n, dim_z=m, dt=scenario.sample_period, hx=model.hx, fx=model.fx, points=points
        )
        ukf.Q, ukf.R = model.process_noise, model.measurement_noise
        self.filter = ukf

    def initial_state(self) -> np.ndarray:
        return np.concatenate([self.model.prior, self.model.initial_covariance.ravel()])

    def step(self, state, readings, heat, started):
        ukf, n = self.filter, self.model.size
        ukf.x = state[:n].copy()
        ukf.P = state[n:].reshape(n, n).copy()
        try:
            if started:
                ukf.predict(heat=heat)
            else:
                ukf.sigmas_f = ukf.points_fn.sigma_points(ukf.x, ukf.P)
            ukf.update(self.model.measurements(np.asarray(readings)))
        except np.linalg.LinAlgError as error:
            raise ReactorFault(f"UKF: covariance not positive definite ({error})") from None
        return np.concatenate([ukf.x, ukf.P.ravel()])

    def estimate_of(self, state):
        return self.model.estimate(state[: self.model.size])


ESTIMATORS = {
    "MA": MovingAverageEstimator,
    "KF": KalmanEstimator,
    "UKF": UnscentedEstimator,
}
"""The estimate event's algorithms."""

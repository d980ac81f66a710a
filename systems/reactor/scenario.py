"""The reactor scenario: every spec and random law of the CSTR case study, in one dataclass.

:class:`ReactorScenario` is read by the simulation (``systems.reactor``) and by the model-based
analysis (``analysis.reactor``), so both use the same numbers. Time is in hours (the plant's
unit); the defaults:

========================  =====================================================================
what                      default (field)
========================  =====================================================================
operating point           F = 20 /h; Q̇ = -6000 kJ/h before the episode (T_R ≈ 131.9 °C);
                          nominal inlet c_A0 = 5.1 mol/l, T_in = 130 °C (``operation``)
sampling                  every sensor, estimator and controller at 30 s (``sample_period``)
observe window (estimate) 6 min with Q̇ stepped to -5000 kJ/h (known to the estimators); spec:
                          RMS(T̂_R - T_R) over its 12 samples <= 0.25 K (``estimate``)
relay (tune)              10 min, Q̇ = bias ± 1000 kJ/h switched on T̂_R crossing its start value
                          ± 0.05 K; spec: a full period after the first switch and T_R <= T_max
                          (``tune``)
regulate window           12 min: set point 135.0 °C, T_in steps +3 K at 6 min; spec: every
                          sample of the last 4 min within ±0.5 K of the set point, T_R <= 136.0 °C
                          throughout, c_B within [0.85, 1.0] mol/l over the last 4 min
                          (``regulate``); inputs limited to -8500 <= Q̇ <= 0 kJ/h
inlet, per episode        c_A0 ~ N(5.1, 0.2²) mol/l, T_in ~ N(130, 1²) °C (``randomness``)
start, per episode        the steady state of the episode's inlet at Q̇ = -6000 kJ/h
thermocouple (TC)         lag 3 s, noise 0.15 K, quantum 0.1 K; fouled: lag 20 s and an offset
                          ~ N(0.6, 0.15²) K (a deposit on the junction) (``thermocouple``)
RTD                       lag 120 s, noise 0.05 K, quantum 0.02 K, fouling-free (``rtd``)
========================  =====================================================================

The environment's states are ``clean`` and ``fouled``
(:data:`systems.reactor.primitive_specs.STATE_NAMES`): the thermocouple's lag and offset above.
The estimators and controllers are designed for the clean sensors; they are not told of the
fouling.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from systems.reactor.plant import CSTRParameters
from systems.scenario_files import overridden, read_overrides

SECONDS = 1.0 / 3600.0
"""One second in hours."""
MINUTES = 60.0 * SECONDS


@dataclass(frozen=True)
class Operation:
    """The operating point and the input limits."""

    feed: float = 20.0
    """F, 1/h (held constant: the controllers manipulate Q̇ only)."""
    start_heat: float = -6000.0
    """Q̇ (kJ/h) before the episode: the reactor starts at its steady state under it."""
    heat_range: tuple[float, float] = (-8500.0, 0.0)
    """Q̇ limits (kJ/h), do-mpc's."""
    inlet_concentration: float = 5.1
    """Nominal c_A0, mol/l (do-mpc's, the middle of 4.5..5.7)."""
    inlet_temperature: float = 130.0
    """Nominal T_in, °C (do-mpc's)."""


@dataclass(frozen=True)
class SensorParameters:
    """One temperature sensor: a first-order lag, Gaussian noise, quantisation, an offset."""

    lag: float
    """Time constant, h."""
    noise: float
    """Standard deviation of the white noise per sample, K."""
    quantum: float
    """Resolution of the reading, K."""
    fouled_lag: float
    """Time constant when fouled, h."""
    fouled_offset_mean: float = 0.0
    """Mean of the reading's offset when fouled, K (drawn per episode)."""
    fouled_offset_sd: float = 0.0
    """Its standard deviation, K."""


@dataclass(frozen=True)
class EstimateSpec:
    """The estimator's window and spec."""

    duration: float = 6 * MINUTES
    """Length of the observe window, h."""
    heat: float = -5000.0
    """Q̇ (kJ/h) over the window, stepped from ``Operation.start_heat`` at its start."""
    eps: float = 0.25
    """Largest RMS error of T̂_R over the window's samples, K."""
    window: int = 4
    """Samples the moving average averages."""


@dataclass(frozen=True)
class TuneSpec:
    """The relay experiment."""

    duration: float = 10 * MINUTES
    """Length, h."""
    amplitude: float = 1000.0
    """Relay amplitude d around the heat it starts from, kJ/h."""
    hysteresis: float = 0.05
    """Switching band around T̂_R at the start, K."""
    periods: int = 1
    """Full oscillation periods the spec needs after the first switch (which starts from rest)."""


@dataclass(frozen=True)
class RegulateSpec:
    """The regulation window and its spec."""

    duration: float = 12 * MINUTES
    """Length, h."""
    setpoint: float = 135.0
    """T_set, °C."""
    load_step: float = 3.0
    """Step of T_in, K, at the middle of the window (a load disturbance)."""
    final: float = 4 * MINUTES
    """The final window, h: every sample in it within ``tolerance`` of the set point."""
    tolerance: float = 0.5
    """ΔT, K."""
    safety_limit: float = 136.0
    """T_R must never exceed it, °C."""
    product_band: tuple[float, float] = (0.85, 1.0)
    """c_B over the final window, mol/l."""


@dataclass(frozen=True)
class Randomness:
    """The per-episode laws of the inlet (Gaussian; c_A0's ±3 sd stays in do-mpc's 4.5..5.7)."""

    inlet_concentration_sd: float = 0.2
    """mol/l."""
    inlet_temperature_sd: float = 1.0
    """K."""


@dataclass(frozen=True)
class ReactorScenario:
    """The reactor case study's parameters (see the module docstring for the values)."""

    plant: CSTRParameters = field(default_factory=CSTRParameters)
    operation: Operation = field(default_factory=Operation)
    sample_period: float = 30 * SECONDS
    """h."""
    thermocouple: SensorParameters = field(
        default_factory=lambda: SensorParameters(
            lag=3 * SECONDS,
            noise=0.15,
            quantum=0.1,
            fouled_lag=20 * SECONDS,
            fouled_offset_mean=0.6,
            fouled_offset_sd=0.15,
        )
    )
    rtd: SensorParameters = field(
        default_factory=lambda: SensorParameters(
            lag=120 * SECONDS, noise=0.05, quantum=0.02, fouled_lag=120 * SECONDS
        )
    )
    estimate: EstimateSpec = field(default_factory=EstimateSpec)
    tune: TuneSpec = field(default_factory=TuneSpec)
    regulate: RegulateSpec = field(default_factory=RegulateSpec)
    randomness: Randomness = field(default_factory=Randomness)

    def samples(self, duration: float) -> int:
        """Samples in a window of ``duration`` hours."""
        return int(round(duration / self.sample_period))


def load_scenario(path: str | Path) -> ReactorScenario:
    """The default scenario with the overrides of the TOML file ``path`` (tables and keys are
    the fields of :class:`ReactorScenario`, nested as its dataclasses are, e.g. ``[regulate]``
    ``tolerance = 1.0``; :mod:`systems.scenario_files`). Raises
    :class:`~systems.scenario_files.ScenarioError` naming the file and the field."""
    return overridden(ReactorScenario(), read_overrides(path), str(path))

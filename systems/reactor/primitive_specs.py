"""Each reactor primitive declared once (:class:`systems.specs.PrimitiveSpec`): the events of the
machine ``reactor-drake``, their algorithms, specs and executors, and the conditions (the machine
file's contexts) they depend on.

One task is one episode of the reactor. Its events run in order on the same world, the
:class:`ReactorContext` (the station diagram, once the estimator is chosen, and what earlier
events left):

- ``sense TC | RTD`` (one sensor) and ``sense-both TC+RTD`` (redundant sensors): which sensors the
  estimator reads. No spec of their own (they always succeed; the estimator pays for them).
- ``estimate MA | KF | UKF`` (condition: the sensor set): the observe window, Q̇ stepped to a known
  value; spec: RMS(T̂_R - T_R) over the window's samples <= eps (K).
- ``tune relay`` (condition: the estimator): the relay experiment; spec: at least ``periods``
  full oscillation periods found and T_R <= T_max throughout. It leaves K_u and P_u.
- ``regulate PI-fast | PI-slow | LQR | MPC`` and ``regulate-tuned PI-ZN | PI-TL`` (condition: the
  estimator): the regulation window, set point step and load step; spec: every sample of the
  final window within ±ΔT of T_set, T_R <= T_max throughout, c_B within its band over the final
  window. ``regulate-tuned`` uses the gains the relay left (no relay result: a fault).

A simulation fault (:class:`~systems.reactor.plant.ReactorFault`, a NaN, a solver failure) is the
primitive's failure; the world is then broken and later primitives of the episode fault too.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from im_drake.environment import Outcome
from systems.reactor.controllers import PI_TUNINGS, RelayResult, pi_from_relay
from systems.reactor.estimators import ESTIMATORS
from systems.reactor.plant import ReactorFault
from systems.reactor.scenario import ReactorScenario
from systems.reactor.station import PhaseLog, ReactorEpisode, ReactorStation
from systems.specs import Condition, PrimitiveSpec

STATE_NAMES = ("clean", "fouled")
"""The reactor's environment states, by index: the thermocouple clean, or fouled."""
CLEAN, FOULED = range(len(STATE_NAMES))

StationFactory = Callable[[str, str], ReactorStation]
"""``(sensor set, estimator) -> station``: built once per pair and re-used (the environment's)."""


@dataclass
class ReactorContext:
    """One episode's world, as it flows from event to event."""

    state: int
    episode: ReactorEpisode
    stations: StationFactory
    sensors: str | None = None
    """The sensor set the sensing event chose."""
    station: ReactorStation | None = None
    """The station of (sensors, estimator), once the estimator has run."""
    relay: RelayResult | None = None
    broken: str | None = None
    """The fault that broke the world (later primitives fault too)."""
    trace: list[tuple[str, str, Outcome]] = field(default_factory=list)


def _guarded(execute: Callable[[ReactorScenario, str, ReactorContext], Outcome]):
    """An executor whose faults are the primitive's failure and break the episode's world."""

    def run(scenario: ReactorScenario, algorithm: str, context: ReactorContext) -> Outcome:
        if context.broken is not None:
            return Outcome(success=False, fault=f"the episode's world is broken: {context.broken}")
        try:
            return execute(scenario, algorithm, context)
        except (ReactorFault, np.linalg.LinAlgError, RuntimeError, ValueError) as error:
            context.broken = f"{type(error).__name__}: {error}"
            return Outcome(success=False, fault=context.broken)

    run.__doc__ = execute.__doc__
    return run


def rms_error(log: PhaseLog) -> float:
    """RMS of T̂_R - T_R over a phase's samples, K."""
    return float(np.sqrt(np.mean((log.estimates[:, 2] - log.states[:, 2]) ** 2)))


# -- the executors --------------------------------------------------------------------------


def sense_one(scenario: ReactorScenario, algorithm: str, context: ReactorContext) -> Outcome:
    """sense: one sensor, the thermocouple or the RTD."""
    context.sensors = algorithm
    return Outcome(success=True, details={"sensors": algorithm})


def sense_both(scenario: ReactorScenario, algorithm: str, context: ReactorContext) -> Outcome:
    """sense-both: the thermocouple and the RTD."""
    context.sensors = "both"
    return Outcome(success=True, details={"sensors": "both"})


@_guarded
def estimate(scenario: ReactorScenario, algorithm: str, context: ReactorContext) -> Outcome:
    """estimate: the observe window with ``algorithm``; error: RMS(T̂_R - T_R) in K."""
    if context.sensors is None:
        raise ReactorFault("no sensor chosen before the estimator")
    station = context.stations(context.sensors, algorithm)
    station.start(context.episode)
    station.open_loop(scenario.estimate.heat)
    context.station = station
    error = rms_error(station.run(scenario.estimate.duration))
    return Outcome(success=error <= scenario.estimate.eps, error=error)


def _station(context: ReactorContext) -> ReactorStation:
    if context.station is None:
        raise ReactorFault("no estimator ran before this primitive")
    return context.station


@_guarded
def tune(scenario: ReactorScenario, algorithm: str, context: ReactorContext) -> Outcome:
    """tune: the relay experiment; error: the highest T_R over it, °C."""
    station = _station(context)
    station.start_relay()
    log = station.run(scenario.tune.duration)
    context.relay = result = station.relay_result()
    hottest = float(np.max(log.states[:, 2]))
    periods = 0 if result is None else result.periods
    success = periods >= scenario.tune.periods and hottest <= scenario.regulate.safety_limit
    details = {"periods": periods}
    if result is not None:
        details["ultimate_gain"] = result.ultimate_gain
        details["ultimate_period"] = result.ultimate_period
    return Outcome(success=success, error=hottest, details=details)


def run_regulation(scenario: ReactorScenario, station: ReactorStation) -> PhaseLog:
    """The regulation window on ``station`` under the controller it has: the inlet temperature
    steps by the load step half way."""
    spec = scenario.regulate
    samples = scenario.samples(spec.duration)
    return station.run(spec.duration, inlet_step_at=samples // 2, step=spec.load_step)


def regulation_outcome(scenario: ReactorScenario, log: PhaseLog) -> Outcome:
    """The regulation spec on a regulation window's log (regulate's and regulate-tuned's)."""
    spec = scenario.regulate
    final = log.states[-scenario.samples(spec.final) :]
    deviation = float(np.max(np.abs(final[:, 2] - spec.setpoint)))
    hottest = float(np.max(log.states[:, 2]))
    low, high = spec.product_band
    in_band = bool(np.all((final[:, 1] >= low) & (final[:, 1] <= high)))
    success = deviation <= spec.tolerance and hottest <= spec.safety_limit and in_band
    return Outcome(
        success=success,
        error=deviation,
        details={"hottest": hottest, "product_in_band": in_band},
    )


def _regulate(scenario: ReactorScenario, station: ReactorStation) -> Outcome:
    return regulation_outcome(scenario, run_regulation(scenario, station))


@_guarded
def regulate(scenario: ReactorScenario, algorithm: str, context: ReactorContext) -> Outcome:
    """regulate: the regulation window under ``algorithm``; error: the largest |T_R - T_set| over
    the final window, K."""
    station = _station(context)
    if algorithm in PI_TUNINGS:
        station.start_controller("PI", PI_TUNINGS[algorithm])
    else:
        station.start_controller(algorithm)
    return _regulate(scenario, station)


@_guarded
def regulate_tuned(scenario: ReactorScenario, algorithm: str, context: ReactorContext) -> Outcome:
    """regulate-tuned: PI with the relay's gains by ``algorithm``'s rule; error as regulate's."""
    station = _station(context)
    if context.relay is None:
        raise ReactorFault("no relay result to tune the PI with")
    relay = context.relay
    station.start_controller(
        "PI", pi_from_relay(TUNED[algorithm], relay.ultimate_gain, relay.ultimate_period)
    )
    return _regulate(scenario, station)


# -- the specs ------------------------------------------------------------------------------

TUNED = {"PI-ZN": "ZN", "PI-TL": "TL"}
"""regulate-tuned's algorithms and their tuning rules."""

SENSE = PrimitiveSpec(
    "sense",
    ("TC", "RTD"),
    spec="none of its own (always succeeds; the estimator pays for the sensor)",
    error_unit="-",
    execute=sense_one,
)
SENSE_BOTH = PrimitiveSpec(
    "sense-both",
    ("TC+RTD",),
    spec="none of its own (always succeeds; the estimator pays for the sensors)",
    error_unit="-",
    execute=sense_both,
)
SENSORS = Condition(
    "sensors",
    (("TC", ("sense", "TC")), ("RTD", ("sense", "RTD")), ("both", ("sense-both", "TC+RTD"))),
)
"""What an estimator reads: the last sensing event before it."""
ESTIMATE = PrimitiveSpec(
    "estimate",
    tuple(ESTIMATORS),
    spec="RMS(T̂_R - T_R) over the observe window's samples <= eps",
    error_unit="K",
    execute=estimate,
    condition=SENSORS,
    state_matters=True,
)
ESTIMATOR = Condition(
    "estimator",
    tuple((name, ("estimate", name)) for name in ESTIMATORS),
)
"""What a controller acts on: the estimator of the task."""
CONTROL_SETUP = (("sense-both", "TC+RTD"),)
"""A controller's trial reads the redundant sensors (the estimator its condition's)."""

SPECS: tuple[PrimitiveSpec, ...] = (
    SENSE,
    SENSE_BOTH,
    ESTIMATE,
    PrimitiveSpec(
        "tune",
        ("relay",),
        spec="relay: >= periods full oscillation periods and T_R <= T_max throughout",
        error_unit="°C (highest T_R)",
        execute=tune,
        condition=ESTIMATOR,
        setup=(),
        state_matters=True,
    ),
    PrimitiveSpec(
        "regulate",
        (*PI_TUNINGS, "LQR", "MPC"),
        spec="final window within ±ΔT of T_set, T_R <= T_max throughout, c_B in its band",
        error_unit="K",
        execute=regulate,
        condition=ESTIMATOR,
        state_matters=True,
    ),
    PrimitiveSpec(
        "regulate-tuned",
        tuple(TUNED),
        spec="as regulate, with the PI gains of the relay experiment",
        error_unit="K",
        execute=regulate_tuned,
        condition=ESTIMATOR,
        setup=(("tune", "relay"),),
        state_matters=True,
    ),
)
SPEC_OF: Mapping[str, PrimitiveSpec] = {spec.event: spec for spec in SPECS}
PRIMITIVES: Mapping[str, tuple[str, ...]] = {spec.event: spec.algorithms for spec in SPECS}
"""The (event, algorithm) pairs the reactor simulates."""


def trial_setup(event: str, condition: str) -> tuple[tuple[str, str], ...]:
    """What a trial of ``event`` after the condition value ``condition`` runs first: a
    controller's (or the relay's) trial senses with both sensors (:data:`CONTROL_SETUP`), then
    runs its estimator; an estimator's trial runs its sensing; then the spec's set-up."""
    spec = SPEC_OF[event]
    if spec.condition is None:
        return spec.setup
    first = spec.condition.execution(condition)
    prefix = (first,) if spec.condition is SENSORS else (*CONTROL_SETUP, first)
    return (*prefix, *spec.setup)

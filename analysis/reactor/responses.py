"""The reactor's trajectories, for the report (notebook 04) and the shortfall of the model's
rejected rows: what the station does in one episode under each estimator and each controller,
sample by sample, beside the success the primitive's spec gives it.

Every function runs the station phase by phase as the primitives do
(:mod:`systems.reactor.primitive_specs`: the observe window, the relay for a tuned PI, the
regulation window with its load step), on an episode drawn from ``seed``: the same draws for
every estimator or controller compared, so that the differences are theirs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from analysis.reactor.models import REGULATION_PARTS
from im_drake.environment import Outcome
from systems.reactor.controllers import PI_TUNINGS, pi_from_relay
from systems.reactor.estimators import ESTIMATORS, SENSOR_SETS
from systems.reactor.primitive_specs import (
    FOULED,
    TUNED,
    regulation_outcome,
    rms_error,
    run_regulation,
)
from systems.reactor.scenario import ReactorScenario
from systems.reactor.station import PhaseLog, ReactorStation, sample_episode

CONTROLLERS = (*PI_TUNINGS, "LQR", "MPC", *TUNED)
"""Every controller of the machine: regulate's, then regulate-tuned's (after the relay)."""


@dataclass(frozen=True)
class Response:
    """One controller's episode: its phases' logs and the regulation spec's outcome."""

    controller: str
    observe: PhaseLog
    tune: PhaseLog | None
    """The relay experiment (a tuned PI only)."""
    regulate: PhaseLog | None
    """None when the relay found no oscillation to tune with."""
    outcome: Outcome


class Stations:
    """The stations of (sensor set, estimator), built once each."""

    def __init__(self, scenario: ReactorScenario) -> None:
        self.scenario = scenario
        self._built: dict[tuple[str, str], ReactorStation] = {}

    def __call__(self, sensors: str, estimator: str) -> ReactorStation:
        key = (sensors, estimator)
        if key not in self._built:
            self._built[key] = ReactorStation(self.scenario, sensors, estimator)
        return self._built[key]


def observe(
    stations: Stations, state: int, seed, sensors: str, estimator: str
) -> tuple[ReactorStation, PhaseLog]:
    """A fresh episode of ``seed`` in ``state`` and its observe window (Q̇ open loop)."""
    scenario = stations.scenario
    station = stations(sensors, estimator)
    station.start(sample_episode(np.random.default_rng(seed), scenario, state == FOULED))
    station.open_loop(scenario.estimate.heat)
    return station, station.run(scenario.estimate.duration)


def estimator_logs(
    stations: Stations, state: int, seed: int
) -> dict[tuple[str, str], tuple[PhaseLog, float]]:
    """The observe window of every (sensor set, estimator) in the episode of ``seed``, with its
    RMS error of T̂_R (K), the estimate spec's measure."""
    logs = {}
    for sensors in SENSOR_SETS:
        for estimator in ESTIMATORS:
            _, log = observe(stations, state, seed, sensors, estimator)
            logs[(sensors, estimator)] = (log, rms_error(log))
    return logs


def controller_response(
    stations: Stations, state: int, seed, controller: str, estimator: str = "KF"
) -> Response:
    """``controller``'s episode of ``seed`` after ``estimator`` on both sensors (as a
    controller's Monte Carlo trial runs it)."""
    scenario = stations.scenario
    station, observed = observe(stations, state, seed, "both", estimator)
    tune = None
    if controller in TUNED:
        station.start_relay()
        tune = station.run(scenario.tune.duration)
        relay = station.relay_result()
        if relay is None:
            failed = Outcome(success=False, fault="the relay found no oscillation")
            return Response(controller, observed, tune, None, failed)
        tuning = pi_from_relay(TUNED[controller], relay.ultimate_gain, relay.ultimate_period)
        station.start_controller("PI", tuning)
    elif controller in PI_TUNINGS:
        station.start_controller("PI", PI_TUNINGS[controller])
    else:
        station.start_controller(controller)
    log = run_regulation(scenario, station)
    return Response(controller, observed, tune, log, regulation_outcome(scenario, log))


def regulation_parts(
    stations: Stations,
    state: int,
    seeds: Sequence,
    controller: str,
    estimator: str,
    sample: int,
) -> dict[str, float]:
    """The Drake side of :func:`analysis.reactor.models.regulation_parts` over the episodes of
    ``seeds`` (anything ``numpy.random.default_rng`` takes): the fraction of episodes meeting
    each of :data:`~analysis.reactor.models.REGULATION_PARTS` on its own, and T_R's ``"mean
    there"`` (°C) and ``"spread there"`` (its standard deviation over the episodes, K) at the
    regulation's sample ``sample``. An episode whose relay found no oscillation meets none."""
    scenario = stations.scenario
    spec = scenario.regulate
    final = scenario.samples(spec.final)
    met = {name: 0 for name in REGULATION_PARTS}
    trajectories = []
    for seed in seeds:
        log = controller_response(stations, state, seed, controller, estimator).regulate
        if log is None:
            continue
        t_r, c_b = log.states[:, 2], log.states[-final:, 1]
        met["final band"] += bool(np.all(np.abs(t_r[-final:] - spec.setpoint) <= spec.tolerance))
        met["safety limit"] += bool(np.max(t_r) <= spec.safety_limit)
        low, high = spec.product_band
        met["product band"] += bool(np.all((c_b >= low) & (c_b <= high)))
        trajectories.append(t_r)
    parts = {name: count / len(seeds) for name, count in met.items()}
    there = np.array(trajectories)[:, sample]
    parts["mean there"] = float(there.mean())
    parts["spread there"] = float(there.std(ddof=1))
    return parts

"""The reactor's primitive specs (systems.reactor.primitive_specs): what a trial runs first, the
estimate's and the regulation's specs on constructed logs, the relay's spec on a scripted station,
and a fault breaking the episode's world."""

from __future__ import annotations

import math

import pytest

from systems.reactor.controllers import RelayResult
from systems.reactor.primitive_specs import (
    CLEAN,
    ReactorContext,
    estimate,
    regulate_tuned,
    regulation_outcome,
    rms_error,
    trial_setup,
    tune,
)
from systems.reactor.scenario import ReactorScenario
from systems.reactor.station import PhaseLog
from tests.systems.reactor.episodes import phase_log

pytestmark = pytest.mark.drake

SCENARIO = ReactorScenario()


def _context() -> ReactorContext:
    return ReactorContext(state=CLEAN, episode=None, stations=None)


def test_a_trial_runs_the_sensing_for_an_estimator_and_sensors_and_estimator_for_a_controller():
    assert trial_setup("sense", "") == ()
    assert trial_setup("estimate", "RTD") == (("sense", "RTD"),)
    assert trial_setup("estimate", "both") == (("sense-both", "TC+RTD"),)
    assert trial_setup("regulate", "KF") == (("sense-both", "TC+RTD"), ("estimate", "KF"))
    assert trial_setup("tune", "MA") == (("sense-both", "TC+RTD"), ("estimate", "MA"))
    assert trial_setup("regulate-tuned", "UKF") == (
        ("sense-both", "TC+RTD"),
        ("estimate", "UKF"),
        ("tune", "relay"),
    )
    with pytest.raises(ValueError, match="unknown estimator 'PF'; expected one of MA, KF, UKF"):
        trial_setup("regulate", "PF")


def test_the_estimate_s_error_is_the_rms_of_the_estimate_s_error() -> None:
    log = phase_log([130.0, 131.0, 132.0, 133.0], t_r_hat=[133.0, 127.0, 132.0, 133.0])
    assert rms_error(log) == pytest.approx(math.sqrt((9.0 + 16.0) / 4))
    assert rms_error(phase_log([130.0, 131.0])) == 0.0


def _regulation(final_t_r: float, hottest: float, final_c_b: float) -> PhaseLog:
    """A regulation window: 135.9 °C and c_B 0.5 before the final window (where neither the
    final band nor the product band applies), ``hottest`` at its start, the final window at
    ``final_t_r`` and ``final_c_b``."""
    spec = SCENARIO.regulate
    samples, final = SCENARIO.samples(spec.duration), SCENARIO.samples(spec.final)
    t_r = [hottest] + [135.9] * (samples - final - 1) + [final_t_r] * final
    c_b = [0.5] * (samples - final) + [final_c_b] * final
    return phase_log(t_r, c_b)


def test_the_regulation_spec_holds_at_each_part_s_boundary_and_fails_past_it() -> None:
    spec = SCENARIO.regulate
    at_edges = regulation_outcome(
        SCENARIO, _regulation(spec.setpoint + spec.tolerance, spec.safety_limit, 0.85)
    )
    assert at_edges.success
    assert at_edges.error == pytest.approx(spec.tolerance)  # the final window's, not 0.9 before
    assert at_edges.details == {"hottest": spec.safety_limit, "product_in_band": True}
    for log in (
        _regulation(spec.setpoint - spec.tolerance - 0.01, 135.0, 0.9),
        _regulation(spec.setpoint, spec.safety_limit + 0.01, 0.9),
        _regulation(spec.setpoint, 135.0, 1.01),
        _regulation(spec.setpoint, 135.0, 0.84),
    ):
        assert not regulation_outcome(SCENARIO, log).success


class ScriptedRelay:
    """A station whose relay experiment logs ``hottest`` and finds ``result``."""

    def __init__(self, result: RelayResult | None, hottest: float) -> None:
        self.result, self.hottest, self.runs = result, hottest, []

    def start_relay(self) -> None:
        pass

    def run(self, duration: float) -> PhaseLog:
        self.runs.append(duration)
        return phase_log([135.0, self.hottest, 134.0])

    def relay_result(self) -> RelayResult | None:
        return self.result


@pytest.mark.parametrize(
    ("result", "hottest", "success", "periods"),
    [
        (RelayResult(2000.0, 0.1, 1), 136.0, True, 1),  # the periods and the limit, just
        (RelayResult(2000.0, 0.1, 0), 135.5, False, 0),  # no full period
        (RelayResult(2000.0, 0.1, 3), 136.01, False, 3),  # too hot
        (None, 135.5, False, 0),  # no oscillation at all
    ],
)
def test_the_relay_s_spec_needs_its_periods_below_the_safety_limit(
    result: RelayResult | None, hottest: float, success: bool, periods: int
) -> None:
    context = _context()
    context.station = ScriptedRelay(result, hottest)
    outcome = tune(SCENARIO, "relay", context)
    assert (outcome.success, outcome.error, outcome.details["periods"]) == (
        success,
        hottest,
        periods,
    )
    assert context.relay is result and context.station.runs == [SCENARIO.tune.duration]
    if result is not None:
        assert outcome.details["ultimate_gain"] == 2000.0
        assert outcome.details["ultimate_period"] == 0.1


def test_a_fault_is_the_primitive_s_failure_and_breaks_the_world() -> None:
    context = _context()
    outcome = estimate(SCENARIO, "KF", context)  # no sensor chosen
    fault = "ReactorFault: no sensor chosen before the estimator"
    assert (outcome.success, outcome.fault, context.broken) == (False, fault, fault)
    context.sensors = "both"  # too late: the world stays broken
    later = tune(SCENARIO, "relay", context)
    assert not later.success and later.fault == f"the episode's world is broken: {fault}"
    fresh = _context()
    fresh.station = ScriptedRelay(None, 135.0)
    outcome = regulate_tuned(SCENARIO, "PI-ZN", fresh)
    assert outcome.fault == "ReactorFault: no relay result to tune the PI with"


def test_a_fault_the_guard_does_not_know_is_raised() -> None:
    context = _context()
    context.station = ScriptedRelay(RelayResult(2000.0, 0.1, 1), 135.0)
    context.station.run = lambda duration: {}["no such log"]
    with pytest.raises(KeyError):
        tune(SCENARIO, "relay", context)
    assert context.broken is None

"""The reactor's controller responses for the report (analysis.reactor.responses): the phases the
primitives run, the regulation spec's parts counted over episodes, the stations built once, and a
tuned PI whose relay finds no oscillation."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.reactor import responses
from analysis.reactor.responses import Response, Stations, controller_response, regulation_parts
from systems.reactor.environment import ReactorEnvironment
from systems.reactor.primitive_specs import trial_setup
from systems.reactor.scenario import ReactorScenario
from systems.reactor.station import PhaseLog
from tests.systems.reactor.episodes import phase_log

pytestmark = pytest.mark.drake

SCENARIO = ReactorScenario()


def test_a_controller_response_is_the_primitive_s_episode() -> None:
    """The report's trajectories run the phases the primitives run: the same outcome as the
    environment's for the same seed, a tuned PI after its relay experiment."""
    stations, environment = Stations(SCENARIO), ReactorEnvironment(None, SCENARIO)
    for controller, event in (("LQR", "regulate"), ("PI-ZN", "regulate-tuned")):
        response = controller_response(stations, 1, 5, controller)
        context = environment.start_episode(1, None, np.random.default_rng(5))
        for setup_event, algorithm in trial_setup(event, "KF"):
            environment.execute(1, setup_event, algorithm, context)
        outcome = environment.execute(1, event, controller, context)
        assert (response.outcome.success, response.outcome.error) == (
            outcome.success,
            outcome.error,
        )
        assert (response.tune is not None) == (event == "regulate-tuned")


def _episode(t_r_at_3: float, final_t_r: float, final_c_b: float) -> PhaseLog:
    """A regulation window at 135 °C with T_R ``t_r_at_3`` at sample 3 and ``final_t_r`` over
    the final window; c_B ``final_c_b`` in the final window and below the band (0.5 mol/l)
    before it, where the product band does not apply."""
    spec = SCENARIO.regulate
    samples, final = SCENARIO.samples(spec.duration), SCENARIO.samples(spec.final)
    t_r = [135.0] * (samples - final) + [final_t_r] * final
    t_r[3] = t_r_at_3
    return phase_log(t_r, [0.5] * (samples - final) + [final_c_b] * final)


def test_the_regulation_parts_count_each_part_over_every_episode(monkeypatch) -> None:
    """Four episodes: A meets the three parts (each at its boundary: the final band's edge
    135.5 °C, c_B at the band's floor), B reaches the safety limit but fails the product band, C
    passes it as well, D's relay found no oscillation (meets none, and has no T_R at the sample);
    the fractions are over the four, the mean and spread at sample 3 over A, B and C."""
    logs = {
        "A": _episode(134.0, 135.5, 0.85),
        "B": _episode(136.0, 135.0, 1.01),
        "C": _episode(137.0, 135.0, 0.8),
        "D": None,
    }
    calls = []

    def response(stations, state, seed, controller, estimator):
        calls.append((state, seed, controller, estimator))
        return Response(controller, None, None, logs[seed], None)

    monkeypatch.setattr(responses, "controller_response", response)
    parts = regulation_parts(Stations(SCENARIO), 1, list(logs), "LQR", "KF", 3)
    assert calls == [(1, seed, "LQR", "KF") for seed in logs]
    assert {name: parts[name] for name in ("final band", "safety limit", "product band")} == {
        "final band": 0.75,
        "safety limit": 0.5,
        "product band": 0.25,
    }
    assert parts["mean there"] == pytest.approx((134.0 + 136.0 + 137.0) / 3)
    assert parts["spread there"] == pytest.approx(np.std([134.0, 136.0, 137.0], ddof=1))


def test_the_stations_are_built_once_per_sensor_set_and_estimator(monkeypatch) -> None:
    built = []
    monkeypatch.setattr(responses, "ReactorStation", lambda *key: built.append(key) or object())
    stations = Stations(SCENARIO)
    first = stations("both", "KF")
    assert stations("both", "KF") is first
    assert stations("TC", "KF") is not first and stations("both", "UKF") is not first
    assert built == [(SCENARIO, "both", "KF"), (SCENARIO, "TC", "KF"), (SCENARIO, "both", "UKF")]


class _RelayWithoutOscillation:
    """A station whose relay experiment finds no oscillation; it records what it is asked."""

    def __init__(self) -> None:
        self.asked: list[str] = []

    def start(self, episode) -> None:
        self.asked.append("start")

    def open_loop(self, heat: float) -> None:
        self.asked.append("open loop")

    def run(self, duration: float, *args) -> PhaseLog:
        self.asked.append(f"run {duration:.4f}")
        return phase_log([135.0], [0.9])

    def start_relay(self) -> None:
        self.asked.append("relay")

    def relay_result(self):
        return None

    def start_controller(self, *args) -> None:
        self.asked.append("controller")


def test_a_tuned_pi_whose_relay_finds_no_oscillation_fails_without_regulating(
    monkeypatch,
) -> None:
    station = _RelayWithoutOscillation()
    monkeypatch.setattr(responses, "ReactorStation", lambda *key: station)
    response = controller_response(Stations(SCENARIO), 0, 3, "PI-ZN")
    assert response.regulate is None and response.tune is not None
    assert response.outcome.success is False
    assert response.outcome.fault == "the relay found no oscillation"
    observe, tune = SCENARIO.estimate.duration, SCENARIO.tune.duration
    assert station.asked == ["start", "open loop", f"run {observe:.4f}", "relay", f"run {tune:.4f}"]

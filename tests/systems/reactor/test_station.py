"""The reactor's station (systems.reactor.station): an episode's draws (the same whether fouled or
not, the offset's and the inlet's laws), an episode starting at the steady state, the same episode
giving the same log whatever ran before, and a PI refused without a tuning."""

from __future__ import annotations

import numpy as np
import pytest

from systems.reactor.plant import steady_state
from systems.reactor.primitive_specs import CLEAN, FOULED
from systems.reactor.scenario import ReactorScenario
from systems.reactor.station import ReactorStation, episode_samples, sample_episode
from tests.systems.reactor.episodes import observe

pytestmark = pytest.mark.drake

SCENARIO = ReactorScenario()
DRAWS = 4000
"""Episodes drawn for the laws: a sample standard deviation within 5 % is > 4 standard errors."""


def test_an_episode_has_a_draw_per_sample_of_observe_tune_and_regulate_and_one_more() -> None:
    assert episode_samples(SCENARIO) == 12 + 20 + 24 + 1  # 6, 10 and 12 min at 30 s
    episode = sample_episode(np.random.default_rng(0), SCENARIO, True)
    assert episode.thermocouple_draws.shape == episode.rtd_draws.shape == (57,)


def test_the_same_generator_gives_the_same_draws_fouled_or_not() -> None:
    clean = sample_episode(np.random.default_rng(4), SCENARIO, False)
    fouled = sample_episode(np.random.default_rng(4), SCENARIO, True)
    assert (clean.fouled, fouled.fouled) == (False, True)
    assert clean.inlet_concentration == fouled.inlet_concentration
    assert clean.inlet_temperature == fouled.inlet_temperature
    np.testing.assert_array_equal(clean.thermocouple_draws, fouled.thermocouple_draws)
    np.testing.assert_array_equal(clean.rtd_draws, fouled.rtd_draws)
    assert clean.thermocouple_offset == 0.0 and fouled.thermocouple_offset != 0.0


def test_the_offset_and_the_inlet_follow_their_stated_laws() -> None:
    rng = np.random.default_rng(7)
    episodes = [sample_episode(rng, SCENARIO, True) for _ in range(DRAWS)]
    offsets = np.array([e.thermocouple_offset for e in episodes])
    temperatures = np.array([e.inlet_temperature for e in episodes])
    concentrations = np.array([e.inlet_concentration for e in episodes])
    tc, law, op = SCENARIO.thermocouple, SCENARIO.randomness, SCENARIO.operation
    for values, mean, sd in (
        (offsets, tc.fouled_offset_mean, tc.fouled_offset_sd),
        (temperatures, op.inlet_temperature, law.inlet_temperature_sd),
        (concentrations, op.inlet_concentration, law.inlet_concentration_sd),
    ):
        assert abs(values.mean() - mean) <= 4 * sd / np.sqrt(DRAWS)
        assert values.std(ddof=1) == pytest.approx(sd, rel=0.05)


@pytest.fixture(scope="module")
def station() -> ReactorStation:
    return ReactorStation(SCENARIO, "TC", "MA")


def test_an_episode_starts_at_the_steady_state_of_its_inlet_under_the_start_heat(
    station: ReactorStation,
) -> None:
    episode = sample_episode(np.random.default_rng(1), SCENARIO, False)
    station.start(episode)
    op = SCENARIO.operation
    expected = steady_state(
        op.feed, op.start_heat, episode.inlet_concentration, episode.inlet_temperature,
        SCENARIO.plant,
    )  # fmt: skip
    log = station.run(3 * SCENARIO.sample_period)
    assert log.states[0] == pytest.approx(expected, rel=1e-9)
    assert log.heat == pytest.approx([op.start_heat] * 3)
    assert np.max(np.abs(log.states - expected)) < 1e-6  # held there, open loop


def test_an_episode_s_log_does_not_depend_on_what_ran_before(station: ReactorStation) -> None:
    """The observe phase, then the LQR through the regulation window's load step: the step size
    the integrator ends an episode with (after a step of the inlet it is not the one it starts
    with) must not carry into the next episode (kept, the log moves by about 2e-5)."""
    regulate = SCENARIO.regulate
    samples = SCENARIO.samples(regulate.duration)

    def episode(seed: int, state: int):
        observed = observe(station, state, seed)
        station.start_controller("LQR")
        regulated = station.run(regulate.duration, samples // 2, regulate.load_step)
        return observed, regulated

    first = episode(2, CLEAN)
    episode(3, FOULED)  # another episode between
    again = episode(2, CLEAN)
    for log, log_again in zip(first, again, strict=True):
        np.testing.assert_array_equal(log.states, log_again.states)
        np.testing.assert_array_equal(log.estimates, log_again.estimates)
        np.testing.assert_array_equal(log.times, log_again.times)


def test_a_pi_without_a_tuning_is_refused(station: ReactorStation) -> None:
    station.start(sample_episode(np.random.default_rng(0), SCENARIO, False))
    with pytest.raises(ValueError, match="PI needs a tuning"):
        station.start_controller("PI")

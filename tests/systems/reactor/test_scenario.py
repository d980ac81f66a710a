"""The reactor scenario (systems.reactor.scenario): its windows in samples as its docstring states
them, a duration rounded to the nearest sample, and a scenario file's overrides nested as the
dataclasses are (the rest left at the defaults), an unknown field refused naming the file."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from systems.reactor.scenario import MINUTES, SECONDS, ReactorScenario, load_scenario
from systems.scenario_files import ScenarioError

pytestmark = pytest.mark.drake

SCENARIO = ReactorScenario()


def test_the_windows_are_the_documented_samples_of_30_s() -> None:
    assert SCENARIO.sample_period == pytest.approx(30 / 3600) and MINUTES == 60 * SECONDS
    assert SCENARIO.samples(SCENARIO.estimate.duration) == 12  # observe: 6 min
    assert SCENARIO.samples(SCENARIO.tune.duration) == 20  # relay: 10 min
    assert SCENARIO.samples(SCENARIO.regulate.duration) == 24  # regulate: 12 min
    assert SCENARIO.samples(SCENARIO.regulate.final) == 8  # its last 4 min


def test_a_duration_is_rounded_to_the_nearest_sample() -> None:
    assert SCENARIO.samples(6.2 * MINUTES) == 12
    assert SCENARIO.samples(6.3 * MINUTES) == 13
    assert SCENARIO.samples(0.2 * MINUTES) == 0
    assert replace(SCENARIO, sample_period=MINUTES).samples(6 * MINUTES) == 6


def test_a_scenario_file_overrides_nested_fields_and_keeps_the_rest(tmp_path: Path) -> None:
    path = tmp_path / "reactor.toml"
    path.write_text(
        "[thermocouple]\nnoise = 0.2\n[regulate]\nproduct_band = [0.8, 1.0]\ntolerance = 1.0\n"
    )
    loaded = load_scenario(path)
    assert loaded.thermocouple == replace(SCENARIO.thermocouple, noise=0.2)
    assert loaded.regulate == replace(SCENARIO.regulate, product_band=(0.8, 1.0), tolerance=1.0)
    assert (loaded.rtd, loaded.estimate, loaded.plant) == (
        SCENARIO.rtd,
        SCENARIO.estimate,
        SCENARIO.plant,
    )
    path.write_text("[regulate]\ntolerence = 1.0\n")
    with pytest.raises(ScenarioError, match=rf"^{path}: unknown field 'regulate.tolerence'"):
        load_scenario(path)

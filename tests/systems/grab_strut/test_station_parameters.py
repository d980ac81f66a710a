"""The station's parameters (systems.grab_strut.station_parameters): episodes drawn from the
generator and the stated intervals."""

from __future__ import annotations

import numpy as np
import pytest

from systems.grab_strut.contact import ContactStiffnessRange, sample_contact_stiffness
from systems.grab_strut.station import (
    GRASP_ALGORITHMS,
    EpisodeRandomness,
    StationParameters,
    sample_episode,
)

pytestmark = pytest.mark.drake


def test_episodes_are_drawn_from_the_generator_and_the_stated_intervals():
    parameters = StationParameters()
    randomness = EpisodeRandomness()
    first = sample_episode(np.random.default_rng(42), parameters, randomness)
    again = sample_episode(np.random.default_rng(42), parameters, randomness)
    assert first == again
    contact = ContactStiffnessRange()
    rng = np.random.default_rng(1)
    draws = [sample_contact_stiffness(rng, contact) for _ in range(500)]
    assert contact.stiffness_range[0] <= min(draws) and max(draws) <= contact.stiffness_range[1]
    assert set(GRASP_ALGORITHMS) == {"MSD1", "MSD2", "MSD3", "MSD4", "PI"}

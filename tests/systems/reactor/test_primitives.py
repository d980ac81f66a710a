"""The reactor's primitive trials (systems.reactor.primitives): the same seed gives the same
outcome, and the cases cover the machine's simulated primitives with every condition value."""

from __future__ import annotations

import numpy as np
import pytest

from im_drake.machine_file import load_machine
from systems.reactor.primitive_specs import FOULED
from systems.reactor.primitives import ReactorCase, ReactorTrials, all_cases

pytestmark = pytest.mark.drake


def test_the_same_seed_gives_the_same_outcome() -> None:
    trials = ReactorTrials()
    case = ReactorCase("regulate-tuned", "PI-ZN", FOULED, "UKF")
    first = trials(case, np.random.default_rng(9))
    again = trials(case, np.random.default_rng(9))
    assert (first.success, first.error) == (again.success, again.error)


def test_every_case_has_a_condition_and_the_cases_cover_the_machine() -> None:
    machine = load_machine("reactor-drake")
    cases = {(c.event, c.algorithm) for c in all_cases()}
    simulated = {(e.id, a.name) for e in machine.events for a in e.algorithms}
    assert cases == simulated - {("sense", "TC"), ("sense", "RTD"), ("sense-both", "TC+RTD")}
    for event in machine.events:
        if event.context is not None:
            spec_values = {c.condition for c in all_cases() if c.event == event.id}
            assert spec_values == set(event.context_values)

"""Grab-Strut's primitive trials (systems.grab_strut.primitives): a case is checked against the
specs, a trial is set up from its spec, runs its set-up then the primitive, and a faulty set-up step
fails it."""

from __future__ import annotations

import numpy as np
import pytest

from im_drake.environment import Outcome
from systems.grab_strut.primitive_specs import LIGHTS_OFF, LIGHTS_ON, PRIMITIVES
from systems.grab_strut.primitives import PrimitiveCase, PrimitiveTrials, all_cases

pytestmark = pytest.mark.drake


def test_a_case_is_checked_against_the_specs() -> None:
    with pytest.raises(ValueError, match="unknown primitive e3 M9"):
        PrimitiveCase("e3", "M9", LIGHTS_ON)
    with pytest.raises(ValueError, match="pose source among"):
        PrimitiveCase("e2", "MSD1", LIGHTS_ON)
    with pytest.raises(ValueError, match="does not take a pose source"):
        PrimitiveCase("e1", "PI", LIGHTS_ON, "M0")
    with pytest.raises(ValueError, match="lights state"):
        PrimitiveCase("e1", "PI", 2)


def test_a_trial_is_set_up_from_the_spec() -> None:
    assert PrimitiveCase("e0", "rough-prior", LIGHTS_ON).setup() == ()
    assert PrimitiveCase("e3", "M1", LIGHTS_OFF).setup() == ()
    assert PrimitiveCase("e4", "Paul", LIGHTS_ON).setup() == ()
    assert PrimitiveCase("e1", "PD", LIGHTS_ON).setup() == (("e4", "Paul"),)
    approach = (("e4", "Paul"), ("e1", "PI"))
    assert PrimitiveCase("e2", "MSD4", LIGHTS_ON, "M1").setup() == (("e3", "M1"), *approach)
    assert PrimitiveCase("e5", "PI", LIGHTS_ON, "prior").setup() == (
        ("e0", "rough-prior"),
        *approach,
    )
    for case in all_cases():
        for event, algorithm in case.setup():
            assert algorithm in PRIMITIVES[event]


@pytest.fixture(scope="module")
def trials() -> PrimitiveTrials:
    return PrimitiveTrials()


def _recording(trials: PrimitiveTrials, monkeypatch, faulty: str = "") -> list[tuple[str, str]]:
    """Record every execution of ``trials``' environment; ``faulty`` events return a fault."""
    executed: list[tuple[str, str]] = []
    execute = trials.environment.execute

    def recorded(state: int, event: str, algorithm: str, context) -> Outcome:
        executed.append((event, algorithm))
        if event == faulty:
            return Outcome(success=False, fault="IK: unreachable")
        return execute(state, event, algorithm, context)

    monkeypatch.setattr(trials.environment, "execute", recorded)
    return executed


def test_a_trial_runs_its_set_up_then_the_primitive(trials, monkeypatch) -> None:
    executed = _recording(trials, monkeypatch)
    case = PrimitiveCase("e2", "MSD4", LIGHTS_ON, "M0")
    outcome = trials(case, np.random.default_rng(3))
    assert executed == [("e3", "M0"), ("e4", "Paul"), ("e1", "PI"), ("e2", "MSD4")]
    assert outcome.details["source"] == "M0"


def test_a_faulty_set_up_step_fails_the_trial(trials, monkeypatch) -> None:
    executed = _recording(trials, monkeypatch, faulty="e4")
    outcome = trials(PrimitiveCase("e1", "PD", LIGHTS_ON), np.random.default_rng(3))
    assert executed == [("e4", "Paul")]
    assert not outcome.success and outcome.fault == "set-up: IK: unreachable"

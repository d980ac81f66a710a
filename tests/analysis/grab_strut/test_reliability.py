"""The Drake Grab-Strut analysis (analysis.grab_strut.reliability) reads the primitive specs: a
model per spec'd event, the cases' keys in the specs' state names, one prediction for cases the
lights do not enter."""

from __future__ import annotations

import pytest

from analysis.grab_strut.reliability import PREDICTORS, case_key, model_predictions
from systems.grab_strut.primitive_specs import LIGHTS_OFF, LIGHTS_ON, PRIMITIVES, STATE_NAMES
from systems.grab_strut.primitives import PrimitiveCase
from systems.grab_strut.scenario import GrabStrutScenario

pytestmark = pytest.mark.drake


def test_every_specd_event_has_a_model() -> None:
    assert PREDICTORS.keys() == PRIMITIVES.keys()


def test_cases_are_keyed_by_the_specs_state_names() -> None:
    case = PrimitiveCase("e2", "MSD1", LIGHTS_OFF, "M0")
    assert (
        case_key(case)
        == ("e2", "MSD1", STATE_NAMES[LIGHTS_OFF], "M0")
        == (
            "e2",
            "MSD1",
            "lights-off",
            "M0",
        )
    )


def test_a_prediction_is_shared_by_the_lights_states_only_where_the_lights_do_not_enter() -> None:
    cases = [PrimitiveCase(e, a, lights) for e, a in (("e0", "rough-prior"), ("e3", "M0"))
             for lights in (LIGHTS_ON, LIGHTS_OFF)]  # fmt: skip
    predictions = model_predictions(cases, GrabStrutScenario())
    prior_on, prior_off, stereo_on, stereo_off = (predictions[case_key(c)] for c in cases)
    assert prior_on is prior_off
    assert stereo_on is not stereo_off and stereo_on.point > stereo_off.point

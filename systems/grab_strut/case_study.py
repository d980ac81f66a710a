"""Grab-Strut's declaration as a case study of ``systems`` (:mod:`systems.case_study`)."""

from __future__ import annotations

from systems.case_study import CaseStudy
from systems.grab_strut.environment import DrakeEnvironment
from systems.grab_strut.primitive_specs import PRIMITIVES
from systems.grab_strut.scenario import GrabStrutScenario, load_scenario

CASE_STUDY = CaseStudy(
    name="Grab-Strut",
    package="grab_strut",
    primitives=PRIMITIVES,
    environment=DrakeEnvironment,
    scenario=GrabStrutScenario,
    load_scenario=load_scenario,
    default_machine="grab-strut-drake",
)

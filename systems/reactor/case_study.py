"""The reactor's declaration as a case study of ``systems`` (:mod:`systems.case_study`)."""

from __future__ import annotations

from systems.case_study import CaseStudy
from systems.reactor.environment import ReactorEnvironment
from systems.reactor.primitive_specs import PRIMITIVES
from systems.reactor.scenario import ReactorScenario, load_scenario

CASE_STUDY = CaseStudy(
    name="reactor",
    package="reactor",
    primitives=PRIMITIVES,
    environment=ReactorEnvironment,
    scenario=ReactorScenario,
    load_scenario=load_scenario,
    default_machine="reactor-drake",
)

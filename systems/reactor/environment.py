"""The reactor as an HLSA environment (``--env drake`` with the machine ``reactor-drake``): one
task is one episode of the CSTR in Drake.

:class:`ReactorEnvironment` implements :class:`im_drake.environment.Environment`. Its station
diagrams are built on first use, one per (sensor set, estimator), and re-used by every episode
(each episode resets the contexts). The primitives are declared in
:mod:`systems.reactor.primitive_specs`; :meth:`ReactorEnvironment.execute` runs the spec's
executor on the episode's :class:`~systems.reactor.primitive_specs.ReactorContext`.
"""

from __future__ import annotations

import numpy as np

from im_drake.environment import Outcome
from im_drake.machine import Machine, Task
from systems.case_study import check_machine as check_case_study_machine
from systems.reactor.primitive_specs import (
    FOULED,
    PRIMITIVES,
    SPEC_OF,
    STATE_NAMES,
    ReactorContext,
)
from systems.reactor.scenario import ReactorScenario
from systems.reactor.station import ReactorStation, sample_episode


def check_machine(machine: Machine) -> None:
    """Raise :class:`MachineError` naming any event or algorithm the reactor does not simulate,
    or a number of states other than the reactor's."""
    check_case_study_machine(machine, PRIMITIVES, STATE_NAMES, "reactor")


class ReactorEnvironment:
    """The Van de Vusse CSTR in Drake, as an HLSA environment."""

    name = "drake"

    def __init__(self, machine: Machine | None, scenario: ReactorScenario | None = None) -> None:
        if machine is not None:
            check_machine(machine)
        self.machine = machine
        self.scenario = scenario or ReactorScenario()
        self._stations: dict[tuple[str, str], ReactorStation] = {}

    def station(self, sensors: str, estimator: str) -> ReactorStation:
        """The station of (``sensors``, ``estimator``), built on first use."""
        key = (sensors, estimator)
        if key not in self._stations:
            self._stations[key] = ReactorStation(self.scenario, sensors, estimator)
        return self._stations[key]

    def start_episode(self, state: int, task: Task, rng: np.random.Generator) -> ReactorContext:
        episode = sample_episode(rng, self.scenario, state == FOULED)
        return ReactorContext(state, episode, self.station)

    def execute(self, state: int, event: str, algorithm: str, context: ReactorContext) -> Outcome:
        outcome = SPEC_OF[event].execute(self.scenario, algorithm, context)
        context.trace.append((event, algorithm, outcome))
        return outcome

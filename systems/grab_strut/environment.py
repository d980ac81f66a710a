"""Grab-Strut as an HLSA environment (``--env drake`` with the machine ``grab-strut-drake``;
:mod:`systems.environment` picks it by the machine): one task is one episode of the arm and the
strut.

:class:`DrakeEnvironment` implements :class:`im_drake.environment.Environment`. Its diagrams are
built once (per worker process) and every episode resets their contexts. The world state flows
from event to event through the episode's :class:`EpisodeContext`: the arm's joint state, the strut
pose the machine believes (the rough prior until a localisation replaces it), the last plan. So the
grasp uses the pose that the chosen localisation really produced, and its success or failure comes
from the error that pose really has.

The primitives (their algorithms, specs and executors) are declared in
:mod:`systems.grab_strut.primitive_specs`; :meth:`DrakeEnvironment.execute` runs the spec's
executor.
"""

from __future__ import annotations

import numpy as np

from im_drake.environment import Outcome
from im_drake.machine import Machine, Task
from systems.case_study import check_machine as check_case_study_machine
from systems.grab_strut.primitive_specs import PRIMITIVES, SPEC_OF, STATE_NAMES, EpisodeContext
from systems.grab_strut.scenario import GrabStrutScenario
from systems.grab_strut.scene import sample_prior_pose
from systems.grab_strut.station import GrabStrutStation, build_station
from systems.grab_strut.station_parameters import sample_episode


def check_machine(machine: Machine) -> None:
    """Raise :class:`MachineError` naming any event or algorithm with no Drake primitive, or a
    number of states other than the lights'."""
    check_case_study_machine(machine, PRIMITIVES, STATE_NAMES, "Drake")


class DrakeEnvironment:
    """Grab-Strut in Drake, as an HLSA environment (``--env drake``)."""

    name = "drake"

    def __init__(
        self,
        machine: Machine,
        scenario: GrabStrutScenario | None = None,
        station: GrabStrutStation | None = None,
    ) -> None:
        check_machine(machine)
        self.machine = machine
        self.scenario = scenario or GrabStrutScenario()
        self.station = station or build_station(self.scenario)

    # -- the Environment protocol -----------------------------------------------------------

    def start_episode(self, state: int, task: Task, rng: np.random.Generator) -> EpisodeContext:
        scenario = self.scenario
        episode = sample_episode(rng, scenario.station, scenario.randomness)
        prior = sample_prior_pose(rng, episode.strut_pose, scenario.prior)
        world = self.station.start_episode(episode)
        return EpisodeContext(state, rng, episode, world, prior, believed=prior)

    def execute(self, state: int, event: str, algorithm: str, context: EpisodeContext) -> Outcome:
        outcome = SPEC_OF[event].execute(self.station, self.scenario, algorithm, context)
        context.trace.append((event, algorithm, outcome))
        return outcome

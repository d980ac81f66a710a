"""The Drake environment of the HLSA: one task is one Grab-Strut episode in simulation.

:class:`DrakeEnvironment` implements :class:`im_drake.environment.Environment`. Its diagrams are
built once (per worker process) and every episode resets their contexts. The world state flows
from event to event through the episode's :class:`EpisodeContext`: the arm's joint state, the strut
pose the machine believes (the rough prior until a localisation replaces it), the last plan. So the
grasp uses the pose that the chosen localisation really produced, and its success or failure comes
from the error that pose really has.

The primitives (their algorithms, specs and executors) are declared in
:mod:`systems.primitive_specs`; :meth:`DrakeEnvironment.execute` runs the spec's executor.
"""

from __future__ import annotations

import numpy as np

from im_drake.environment import Outcome
from im_drake.machine import Machine, MachineError, Task
from systems.primitive_specs import PRIMITIVES, SPEC_OF, STATE_NAMES, EpisodeContext
from systems.scenario import GrabStrutScenario, load_scenario
from systems.scene import sample_prior_pose
from systems.station import GrabStrutStation, build_station
from systems.station_parameters import sample_episode


def check_machine(machine: Machine) -> None:
    """Raise :class:`MachineError` naming any event or algorithm with no Drake primitive."""
    for event in machine.events:
        known = PRIMITIVES.get(event.id)
        if known is None:
            raise MachineError(
                f"event {event.id!r} has no Drake primitive; the Drake environment simulates "
                f"{', '.join(PRIMITIVES)}"
            )
        for algorithm in event.algorithms:
            if algorithm.name not in known:
                raise MachineError(
                    f"[events.{event.id}.algorithms.{algorithm.name}] has no Drake primitive; "
                    f"{event.id} has {', '.join(known)}"
                )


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
        if len(machine.states) != len(STATE_NAMES):
            raise MachineError(
                f"the Drake environment has two states ({', '.join(STATE_NAMES)}); the machine "
                f"{machine.name!r} has {len(machine.states)}"
            )
        self.machine = machine
        self.scenario = scenario or GrabStrutScenario()
        self.station = station or build_station(self.scenario.station)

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


def make_drake_environment(
    machine: Machine, scenario: GrabStrutScenario | None = None
) -> DrakeEnvironment:
    """The entry point of ``--env drake``: the default scenario, or the one ``--scenario FILE``
    gave (read by :func:`systems.scenario.load_scenario`, the factory's ``load_scenario``)."""
    return DrakeEnvironment(machine, scenario)


make_drake_environment.name = "drake"  # type: ignore[attr-defined]
make_drake_environment.load_scenario = load_scenario  # type: ignore[attr-defined]

"""The Drake environment of the HLSA: one task is one episode in simulation, of the case study
whose primitives the machine's events are (:func:`case_study_of`: Grab-Strut's here, the
reactor's in :mod:`systems.reactor.environment`). The ``im_drake.environments`` entry point
``drake`` is :func:`make_drake_environment`.

For Grab-Strut, one task is one episode of the arm and the strut.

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

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from im_drake.environment import Environment, Outcome
from im_drake.machine import Machine, MachineError, Task
from systems.primitive_specs import PRIMITIVES, SPEC_OF, STATE_NAMES, EpisodeContext
from systems.scenario import GrabStrutScenario, load_scenario
from systems.scenario_files import read_overrides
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


@dataclass(frozen=True)
class CaseStudy:
    """A case study the ``drake`` environment simulates: the (event, algorithm) pairs it has,
    its environment class, its scenario dataclass and the loader of its scenario files."""

    name: str
    primitives: Mapping[str, tuple[str, ...]]
    environment: Callable[..., Environment]
    scenario: type
    load_scenario: Callable[[str | Path], object]


def case_studies() -> tuple[CaseStudy, ...]:
    """Every case study of ``systems``, Grab-Strut first (a new one adds its line here)."""
    from systems.reactor import environment as reactor
    from systems.reactor import primitive_specs as reactor_specs
    from systems.reactor import scenario as reactor_scenario

    return (
        CaseStudy("Grab-Strut", PRIMITIVES, DrakeEnvironment, GrabStrutScenario, load_scenario),
        CaseStudy(
            "reactor",
            reactor_specs.PRIMITIVES,
            reactor.ReactorEnvironment,
            reactor_scenario.ReactorScenario,
            reactor_scenario.load_scenario,
        ),
    )


def case_study_of(machine: Machine) -> CaseStudy:
    """The case study that simulates every event of ``machine`` (by event id); when none does,
    the one sharing the most events (its environment then names what it lacks)."""
    studies = case_studies()
    events = {event.id for event in machine.events}
    return max(studies, key=lambda study: len(events & study.primitives.keys()))


def make_drake_environment(machine: Machine, scenario: object | None = None) -> Environment:
    """The entry point of ``--env drake``: the environment of the machine's case study
    (:func:`case_study_of`), with its default scenario or the one ``--scenario FILE`` gave
    (read by :func:`load_any_scenario`, the factory's ``load_scenario``)."""
    study = case_study_of(machine)
    if scenario is not None and not isinstance(scenario, study.scenario):
        raise MachineError(
            f"--scenario: the file is a {type(scenario).__name__} scenario, but the machine "
            f"{machine.name!r} is a {study.name} machine: give a {study.scenario.__name__} file"
        )
    return study.environment(machine, scenario)


def load_any_scenario(path: str | Path) -> object:
    """The scenario of the file ``path``, read by the case study whose scenario has every
    top-level table and key of the file (the first such; Grab-Strut's when none has, so that
    its error names the unknown field)."""
    document = read_overrides(path)
    studies = case_studies()
    for study in studies:
        fields = {f.name for f in dataclasses.fields(study.scenario)}
        if document.keys() <= fields:
            return study.load_scenario(path)
    return studies[0].load_scenario(path)


make_drake_environment.name = "drake"  # type: ignore[attr-defined]
make_drake_environment.load_scenario = load_any_scenario  # type: ignore[attr-defined]

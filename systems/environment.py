"""The Drake environment of the HLSA: one task is one Grab-Strut episode in simulation.

:class:`DrakeEnvironment` implements :class:`im_drake.environment.Environment`. Its diagrams are
built once (per worker process) and every episode resets their contexts. The world state flows
from event to event through the episode's :class:`EpisodeContext`: the arm's joint state, the strut
pose the machine believes (the rough prior until a localisation replaces it), the last plan. So the
grasp uses the pose that the chosen localisation really produced, and its success or failure comes
from the error that pose really has.

The primitives, by event (the algorithm names of the machine file):

- ``e0 rough-prior``: keep the a-priori pose (no spec of its own; always succeeds);
- ``e3 M0 | M1``: stereo localisation averaging N0 | N1 frames; spec eps3 on the pose error;
- ``e4 Paul``: straight line to the pre-grasp pose above the believed strut (before the grasp) or
  up by the lift height (after it); spec: planned (IK succeeds within the joint limits);
- ``e1 PD | PI``: execute the last plan; spec eps1 on the palm position error;
- ``e2 MSD1..MSD4`` (PAC) and ``e5 PI`` (stiff grasp): press on the strut at its believed pose;
  spec eps2 on the steady-state force error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from im_drake.environment import Outcome
from im_drake.machine import Machine, MachineError, Task
from systems.planner import PlanResult
from systems.scenario import GrabStrutScenario, load_scenario
from systems.scene import StrutPose, sample_prior_pose
from systems.station import (
    Episode,
    GrabStrutStation,
    WorldState,
    build_station,
    grasp_palm_pose,
    offset_along_approach,
    sample_episode,
)
from systems.stereo import locate_strut

PRIMITIVES: dict[str, tuple[str, ...]] = {
    "e0": ("rough-prior",),
    "e1": ("PD", "PI"),
    "e2": ("MSD1", "MSD2", "MSD3", "MSD4"),
    "e3": ("M0", "M1"),
    "e4": ("Paul",),
    "e5": ("PI",),
}
"""The (event, algorithm) pairs the Drake scenario simulates."""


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


def stereo_pose(pose: StrutPose) -> RigidTransform:
    """X_WS in the stereo sensor's convention (strut axis along x_S)."""
    return RigidTransform(RotationMatrix.MakeZRotation(pose.yaw), [pose.x, pose.y, pose.z])


def horizontal_error(estimate: StrutPose, truth: StrutPose) -> float:
    """Distance (m) in the table plane between an estimated and the true strut centre."""
    return float(math.hypot(estimate.x - truth.x, estimate.y - truth.y))


@dataclass
class EpisodeContext:
    """One episode's world, as it flows from event to event."""

    lights: int
    rng: np.random.Generator
    episode: Episode
    world: WorldState
    prior: StrutPose
    believed: StrutPose
    """The strut pose the machine acts on: the prior until a localisation replaces it."""
    source: str = "prior"
    """Which primitive produced ``believed`` (``prior``, ``M0``, ``M1``)."""
    plan: PlanResult | None = None
    grasped: bool = False
    """Whether a grasp has been attempted (the next plan lifts instead of approaching)."""
    trace: list[tuple[str, str, Outcome]] = field(default_factory=list)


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
        if len(machine.states) != 2:
            raise MachineError(
                f"the Drake environment has two states (lights on, lights off); the machine "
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
        handler = getattr(self, f"_{event}")
        outcome = handler(algorithm, context)
        context.trace.append((event, algorithm, outcome))
        return outcome

    # -- the primitives ---------------------------------------------------------------------

    def _e0(self, algorithm: str, context: EpisodeContext) -> Outcome:
        context.believed, context.source = context.prior, "prior"
        error = horizontal_error(context.prior, context.episode.strut_pose)
        return Outcome(success=True, error=error, details={"source": "prior"})

    def _e3(self, algorithm: str, context: EpisodeContext) -> Outcome:
        truth = context.episode.strut_pose
        measurement = locate_strut(
            stereo_pose(truth), context.lights, algorithm, context.rng, self.scenario.stereo
        )
        if measurement.estimate is not None:
            centre = measurement.estimate.center_W
            context.believed = StrutPose(
                float(centre[0]), float(centre[1]), truth.z, float(measurement.estimate.yaw_rad)
            )
            context.source = algorithm
        return Outcome(
            success=measurement.success,
            error=measurement.normalised_error,
            fault=measurement.fault,
            details={"error_mm_mrad": measurement.error_mm_mrad.tolist()},
        )

    def _e4(self, algorithm: str, context: EpisodeContext) -> Outcome:
        station, scenario = self.station, self.scenario
        palm = station.palm_pose(context.world)
        if context.grasped:
            goal = palm.copy()
            goal[2, 3] += scenario.lift_height
        else:
            grasp = grasp_palm_pose(context.believed, scenario.station.scene, palm)
            goal = offset_along_approach(grasp, -scenario.pregrasp_height)
        context.plan = station.plan_move(context.world, goal)
        return Outcome(
            success=context.plan.success,
            error=context.plan.path_deviation,
            fault=None if context.plan.success else f"IK: {context.plan.failure}",
        )

    def _e1(self, algorithm: str, context: EpisodeContext) -> Outcome:
        if context.plan is None:
            return Outcome(success=False, fault="no plan to execute (e4 did not run)")
        result = self.station.move(context.world, context.plan, algorithm, self.scenario.move)
        context.world = result.state
        return Outcome(success=result.success, error=result.position_error, fault=result.fault)

    def _grasp(self, algorithm: str, context: EpisodeContext) -> Outcome:
        result = self.station.grasp(context.world, context.believed, algorithm, self.scenario.grasp)
        context.world = result.state
        context.grasped = True
        return Outcome(
            success=result.success,
            error=result.force_error,
            fault=result.fault,
            details={
                "source": context.source,
                "pose_error": horizontal_error(context.believed, context.episode.strut_pose),
            },
        )

    _e2 = _grasp
    _e5 = _grasp


def make_drake_environment(
    machine: Machine, scenario: GrabStrutScenario | None = None
) -> DrakeEnvironment:
    """The entry point of ``--env drake``: the default scenario, or the one ``--scenario FILE``
    gave (read by :func:`systems.scenario.load_scenario`, the factory's ``load_scenario``)."""
    return DrakeEnvironment(machine, scenario)


make_drake_environment.name = "drake"  # type: ignore[attr-defined]
make_drake_environment.load_scenario = load_scenario  # type: ignore[attr-defined]

"""Each Grab-Strut primitive declared once: one :class:`PrimitiveSpec` per event of the Drake
scenario, from which the event-keyed tables of ``systems`` are derived and which the analysis
reads for its conditioning.

A spec holds the event's id and its algorithms (the names of the machine file
``grab-strut-drake``), what its spec judges and the unit of ``Outcome.error``, how a trial of it
alone is set up (what it depends on from earlier in a task — the grasps' pose source — and the
primitives that run before it), whether the lights enter its outcome, and its executor: the
function that runs it in the Drake environment on the episode's :class:`EpisodeContext`.

Derived here: :data:`PRIMITIVES` (the algorithms per event), :data:`ERROR_UNITS`,
:data:`POSE_SOURCES` (the values of :data:`POSE_SOURCE`: the prior, or one per stereo algorithm),
:data:`GRASP_EVENTS` (the events conditional on the pose source). Also the environment's states,
the lights encoding (:data:`STATE_NAMES`, :data:`LIGHTS_ON`, :data:`LIGHTS_OFF`).

The primitives:

- ``e0 rough-prior``: keep the a-priori pose (no spec of its own; always succeeds);
- ``e1 PD | PI``: execute the last plan; spec eps1 on the palm position error;
- ``e2 MSD1..MSD4`` (PAC) and ``e5 PI`` (stiff grasp): press on the strut at its believed pose;
  spec eps2 on the steady-state force error;
- ``e3 M0 | M1``: stereo localisation averaging N0 | N1 frames; spec eps3 on the pose error;
- ``e4 Paul``: straight line to the pre-grasp pose above the believed strut (before the grasp) or
  up by the lift height (after it); spec: planned (IK succeeds within the joint limits).

Adding an algorithm or an event: see ``docs/drake-station.md``, "Adding a primitive".
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from im_drake.environment import Outcome
from systems.grab_strut.controllers import MSD_ADMITTANCES
from systems.grab_strut.planner import PlanResult
from systems.grab_strut.scenario import GrabStrutScenario
from systems.grab_strut.scene import StrutPose
from systems.grab_strut.station import GrabStrutStation, grasp_palm_pose, offset_along_approach
from systems.grab_strut.station_parameters import Episode, WorldState
from systems.grab_strut.stereo import STEREO_ALGORITHMS, locate_strut
from systems.grab_strut.trackers import TRACKERS
from systems.specs import Condition, PrimitiveSpec

STATE_NAMES = ("lights-on", "lights-off")
"""The Drake environment's states (the machine's ``states``), by index: the lights encoding."""
LIGHTS_STATES = tuple(range(len(STATE_NAMES)))
LIGHTS_ON, LIGHTS_OFF = LIGHTS_STATES
LIGHTS_NAMES: dict[str, int] = {
    **{str(index): index for index in LIGHTS_STATES},
    **{name: index for index, name in enumerate(STATE_NAMES)},
    **{name.removeprefix("lights-"): index for index, name in enumerate(STATE_NAMES)},
}
"""Every way the command line may name a lights state: ``0``, ``lights-on``, ``on``, ..."""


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
    """Which primitive produced ``believed`` (a value of :data:`POSE_SOURCE`)."""
    plan: PlanResult | None = None
    grasped: bool = False
    """Whether a grasp has been attempted (the next plan lifts instead of approaching)."""
    trace: list[tuple[str, str, Outcome]] = field(default_factory=list)


Executor = Callable[[GrabStrutStation, GrabStrutScenario, str, EpisodeContext], Outcome]
"""Runs one primitive: ``(station, scenario, algorithm, context) -> Outcome``, updating the
episode's ``context`` (world state, believed pose, plan)."""


def stereo_pose(pose: StrutPose) -> RigidTransform:
    """X_WS in the stereo sensor's convention (strut axis along x_S)."""
    return RigidTransform(RotationMatrix.MakeZRotation(pose.yaw), [pose.x, pose.y, pose.z])


def horizontal_error(estimate: StrutPose, truth: StrutPose) -> float:
    """Distance (m) in the table plane between an estimated and the true strut centre."""
    return float(math.hypot(estimate.x - truth.x, estimate.y - truth.y))


# -- the executors --------------------------------------------------------------------------


def keep_prior(
    station: GrabStrutStation, scenario: GrabStrutScenario, algorithm: str, context: EpisodeContext
) -> Outcome:
    """e0: act on the prior; the error is its horizontal distance (m) from the true centre."""
    context.believed, context.source = context.prior, "prior"
    error = horizontal_error(context.prior, context.episode.strut_pose)
    return Outcome(success=True, error=error, details={"source": "prior"})


def localise(
    station: GrabStrutStation, scenario: GrabStrutScenario, algorithm: str, context: EpisodeContext
) -> Outcome:
    """e3: the stereo measurement; its estimate (if any) becomes the believed pose."""
    truth = context.episode.strut_pose
    measurement = locate_strut(
        stereo_pose(truth), context.lights, algorithm, context.rng, scenario.stereo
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


def plan_path(
    station: GrabStrutStation, scenario: GrabStrutScenario, algorithm: str, context: EpisodeContext
) -> Outcome:
    """e4: Paul's straight line to the pre-grasp pose above the believed strut, or (after the
    grasp) up by the lift height; the error is the path's deviation (m)."""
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


def move(
    station: GrabStrutStation, scenario: GrabStrutScenario, algorithm: str, context: EpisodeContext
) -> Outcome:
    """e1: execute the last plan with the tracker ``algorithm``."""
    if context.plan is None:
        return Outcome(success=False, fault="no plan to execute (e4 did not run)")
    result = station.move(context.world, context.plan, algorithm, scenario.move)
    context.world = result.state
    return Outcome(success=result.success, error=result.position_error, fault=result.fault)


def grasp(
    station: GrabStrutStation, scenario: GrabStrutScenario, algorithm: str, context: EpisodeContext
) -> Outcome:
    """e2, e5: press on the strut at its believed pose with ``algorithm``."""
    result = station.grasp(context.world, context.believed, algorithm, scenario.grasp)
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


# -- the specs ------------------------------------------------------------------------------

PRIOR = PrimitiveSpec(
    "e0",
    ("rough-prior",),
    spec="none of its own (always succeeds; the grasp pays for the prior's error)",
    error_unit="m",
    execute=keep_prior,
)
STEREO = PrimitiveSpec(
    "e3",
    tuple(STEREO_ALGORITHMS),
    spec="eps3: the pose error inside its box (error over the box <= 1)",
    error_unit="(normalised)",
    execute=localise,
    state_matters=True,
)
POSE_SOURCE = Condition(
    "pose source",
    (
        ("prior", (PRIOR.event, PRIOR.algorithms[0])),
        *((algorithm, (STEREO.event, algorithm)) for algorithm in STEREO.algorithms),
    ),
)
"""The pose a grasp acts on: the last of e0 and e3 to run before it."""
APPROACH = (("e4", "Paul"), ("e1", "PI"))
"""A grasp's trial reaches the strut as a task would: plan to the pre-grasp pose, move there."""

SPECS: tuple[PrimitiveSpec, ...] = (
    PRIOR,
    PrimitiveSpec(
        "e1",
        tuple(TRACKERS),
        spec="eps1: the palm position error w.r.t. the set point at the window's end",
        error_unit="m",
        execute=move,
        setup=(("e4", "Paul"),),
    ),
    PrimitiveSpec(
        "e2",
        tuple(MSD_ADMITTANCES),
        spec="eps2: the mean contact force within eps2 of the desired force",
        error_unit="N",
        execute=grasp,
        setup=APPROACH,
        condition=POSE_SOURCE,
    ),
    STEREO,
    PrimitiveSpec(
        "e4",
        ("Paul",),
        spec="planned: every sample solved within the joint limits",
        error_unit="m",
        execute=plan_path,
    ),
    PrimitiveSpec(
        "e5",
        ("PI",),
        spec="eps2: the mean contact force within eps2 of the desired force",
        error_unit="N",
        execute=grasp,
        setup=APPROACH,
        condition=POSE_SOURCE,
    ),
)
"""Every primitive the Drake scenario simulates, in event order."""

SPEC_OF: Mapping[str, PrimitiveSpec] = {spec.event: spec for spec in SPECS}
PRIMITIVES: Mapping[str, tuple[str, ...]] = {spec.event: spec.algorithms for spec in SPECS}
"""The (event, algorithm) pairs the Drake scenario simulates."""
ERROR_UNITS: Mapping[str, str] = {spec.event: spec.error_unit for spec in SPECS}
"""What each event's ``Outcome.error`` measures."""
POSE_SOURCES = POSE_SOURCE.names
GRASP_EVENTS = tuple(spec.event for spec in SPECS if spec.condition is POSE_SOURCE)


def lights_matter(event: str, condition: str = "") -> bool:
    """Whether the lights state enters the outcome of ``event`` after the condition value
    ``condition`` (the pose source of a grasp): directly, or through the execution giving it."""
    spec = SPEC_OF[event]
    if spec.state_matters:
        return True
    if spec.condition is None or not condition:
        return False
    return SPEC_OF[spec.condition.execution(condition)[0]].state_matters

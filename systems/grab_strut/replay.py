"""Replays: one Grab-Strut task simulated in Drake, recorded into a self-contained HTML file.

:func:`record_episode` runs every event of one task (a *design*: the task's events with an
algorithm per event) through a :class:`~systems.grab_strut.environment.DrakeEnvironment` whose
station draws to a :class:`~pydrake.geometry.Meshcat`, records the drawing as a Meshcat animation
(``StartRecording`` / ``PublishRecording``) and writes ``Meshcat.StaticHtml()``: one HTML file with
meshcat's JavaScript and every command (geometry, animation) inlined as ``data:`` URLs, which a
browser plays offline (the only addresses left in it are links in comments and the WebXR
controller profiles meshcat's JavaScript would fetch when a VR session starts).

The timeline is continuous although each primitive restarts its simulated time at 0: before each
primitive the recording's start time is set to minus the time recorded so far
(``MeshcatAnimation.set_start_time``), which shifts the frames the visualizer writes by that
offset; the next primitive starts at the first frame after the previous one ended. Localisation
(e3), the prior (e0) and planning (e4) simulate no time and take none in the replay.

The carried strut: the station models the grasped strut as the tool's payload while its own body
stays in the fixture (``systems.grab_strut.scene``). The replay hides that body while a payload is
carried and draws a copy of its visual geometry at the pose the payload really has, X_WT(t)·X_TS,
keyed at each recorded frame from a simulator monitor (chained in front of the station's own runaway
monitor). A failed grasp carries nothing, and the lift leaves the strut on the table.

The view: the two ceiling cameras of e3 are drawn (a body and a lens along the optical axis at
their poses ``X_WC``), and Meshcat's default camera is pointed at the middle of what the episode
involves (the arm at home, the strut's placement area, the stereo cameras) from in front of the arm
and above, far enough that all of it fits the field of view (:func:`frame_view`).

Run ``python -m systems.grab_strut.replay replay.html`` (``--help`` for the seed, lights and
design).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import Box, Cylinder, Meshcat, Rgba
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context, EventStatus

from im_drake.environment import Outcome
from im_drake.machine import Machine, Task
from im_drake.machine_file import load_machine
from im_drake.publish import write_file
from systems.grab_strut.environment import DrakeEnvironment
from systems.grab_strut.puma560 import link_frames_in_world
from systems.grab_strut.scenario import GrabStrutScenario
from systems.grab_strut.station import Q_HOME, ArmDiagram, GrabStrutStation, build_station
from systems.grab_strut.stereo import StereoParams

DEFAULT_DESIGN = "e3:M0 e1:PI e2:MSD4"
"""The lights-on design e3(M0) e4 e1(PI) e2(MSD4) e4 e1(PI) (e4 has one algorithm: implied)."""

CARRIED_STRUT_PATH = "replay/carried_strut"
"""Meshcat path of the drawing of the carried strut."""

DRAKE_DEFAULT_DIFFUSE = Rgba(0.9, 0.9, 0.9, 1.0)
"""The colour Drake draws a visual geometry with when it gives none."""

CAMERAS_PATH = "replay/cameras"
"""Meshcat path of the drawings of the stereo cameras."""

VIEW_DIRECTION = np.array([0.5, -1.0, 0.3])
"""Direction (world frame W, not normalised) from the view's target to Meshcat's camera: in front
of the arm (-y; the arm reaches along +x), a little behind the strut, and above it."""

MESHCAT_FOV_Y_RAD = math.radians(75.0)
"""Vertical field of view of Meshcat's default perspective camera."""

VIEW_ASPECT = 1.25
"""Width over height of the narrowest browser window the view is framed for."""


@dataclass(frozen=True)
class ReplayEvent:
    """One executed event: its algorithm and outcome, and where it lies in the recording.

    ``start`` is the event's start in the recording (s from its beginning), ``duration`` the time
    it simulated (s; 0 for events that simulate nothing).
    """

    event: str
    algorithm: str
    outcome: Outcome
    start: float
    duration: float


def parse_design(text: str, machine: Machine | None = None) -> dict[str, str]:
    """Parse a design string such as ``"e3:M0 e1:PI e2:MSD4"`` into ``{event: algorithm}``.

    Tokens are ``event:algorithm``, separated by white space; an event with a single algorithm may
    be written bare (``e0``, ``e4``), and ``e4`` (in every task, one algorithm) left out. Events,
    algorithms and the task (:func:`resolve_design`) are checked against ``machine`` (the paper's
    Grab-Strut machine by default). Raises :class:`ValueError` naming the offending token.
    """
    machine = machine if machine is not None else load_machine()
    tokens = text.split()
    if not tokens:
        raise ValueError(f"empty design {text!r}: write it as e.g. {DEFAULT_DESIGN!r}")
    design: dict[str, str] = {}
    for token in tokens:
        event_id, colon, algorithm = token.partition(":")
        if not event_id or (colon and not algorithm) or ":" in algorithm:
            raise ValueError(f"design {text!r}: {token!r} is not of the form event:algorithm")
        try:
            event = machine.event(event_id)
            if not colon:
                if len(event.algorithms) != 1:
                    known = ", ".join(f"{event_id}:{a.name}" for a in event.algorithms)
                    raise ValueError(f"event {event_id!r} needs an algorithm ({known})")
                algorithm = event.algorithms[0].name
            event.algorithm_index(algorithm)
        except ValueError as error:
            raise ValueError(f"design {text!r}: {token!r}: {error}") from None
        if design.setdefault(event_id, algorithm) != algorithm:
            raise ValueError(
                f"design {text!r}: event {event_id!r} is given twice ({design[event_id]!r} and "
                f"{algorithm!r}); a design has one algorithm per event"
            )
    try:
        resolve_design(machine, design)
    except ValueError as error:
        raise ValueError(f"design {text!r}: {error}") from None
    return design


def resolve_design(machine: Machine, design: Mapping[str, str]) -> tuple[Task, tuple[str, ...]]:
    """The task a design translates and the algorithm of each of its event occurrences.

    The task is the derivation of the grammar whose events are exactly the design's, plus the
    events that every task has and that have a single algorithm (``e4``: implied). Raises
    :class:`ValueError` naming an unknown event or algorithm, or the events no single task has.
    """
    for event_id, algorithm in design.items():
        machine.event(event_id).algorithm_index(algorithm)
    tasks = machine.grammar.tasks()
    implied = {
        event_id
        for event_id in set.intersection(*(set(task.events) for task in tasks))
        if len(machine.event(event_id).algorithms) == 1
    }
    wanted = set(design) | implied
    matches = [task for task in tasks if set(task.events) == wanted]
    if len(matches) != 1:
        known = "; ".join(str(task) for task in tasks)
        if matches:
            problem = "several tasks of the grammar have"
        else:
            problem = "no task of the grammar has"
        missing = {
            " and ".join(sorted(set(task.events) - wanted))
            for task in tasks
            if set(task.events) > wanted
        }
        hint = f"; add {' or '.join(sorted(missing))}" if missing else ""
        raise ValueError(
            f"{problem} exactly the events {', '.join(sorted(wanted))}{hint} (tasks: {known})"
        )
    task = matches[0]
    algorithms = tuple(
        design.get(event_id, machine.event(event_id).algorithms[0].name) for event_id in task.events
    )
    return task, algorithms


def record_episode(
    out_path: str | Path,
    seed: int,
    lights_state: int | str,
    design: Mapping[str, str] | str,
    *,
    machine: Machine | None = None,
    scenario: GrabStrutScenario | None = None,
) -> list[ReplayEvent]:
    """Simulate one full task of ``design`` and write its replay to ``out_path`` (HTML).

    ``seed`` seeds the episode (strut pose, arm dynamics, contact stiffness, prior, pixel noise);
    ``lights_state`` is a state index (0 lights on, 1 off) or name; ``design`` a mapping
    ``{event: algorithm}`` or a string for :func:`parse_design`. Every event of the task runs,
    in order, also after a failure (as in the HLSA). Returns one :class:`ReplayEvent` per event.
    """
    machine = machine if machine is not None else load_machine()
    if isinstance(design, str):
        design = parse_design(design, machine)
    task, algorithms = resolve_design(machine, design)
    state = machine.state_index(lights_state)
    meshcat = Meshcat()
    scenario = scenario if scenario is not None else GrabStrutScenario()
    station = build_station(scenario, meshcat)
    assert scenario.stereo is not None  # set by GrabStrutScenario.__post_init__
    cameras = draw_cameras(meshcat, scenario.stereo)
    frame_view(meshcat, np.vstack([_scene_points(scenario), cameras]))
    environment = DrakeEnvironment(machine, scenario, station)
    context = environment.start_episode(state, task, np.random.default_rng(seed))
    meshcat.StartRecording()
    timeline = _Timeline(meshcat, station)
    home = station.diagrams["PI"]
    home.diagram.ForcedPublish(home.context)
    replay = []
    for event_id, algorithm in zip(task.events, algorithms, strict=True):
        start = timeline.begin(context.world.payload)
        outcome = environment.execute(state, event_id, algorithm, context)
        replay.append(ReplayEvent(event_id, algorithm, outcome, start, timeline.end()))
    meshcat.StopRecording()
    meshcat.PublishRecording()
    # Written beside out and renamed over it (im_drake.publish.write_file): never half a file.
    write_file(Path(out_path), meshcat.StaticHtml().encode("utf-8"))
    return replay


def draw_cameras(meshcat: Meshcat, stereo: StereoParams) -> np.ndarray:
    """Draw e3's two cameras at their poses X_WC (a dark body and a lens along C z, the optical
    axis); returns their optical centres ``(2, 3)`` in W (m)."""
    centres = []
    for name, X_WC in zip(("left", "right"), stereo.camera_poses(), strict=True):
        path = f"{CAMERAS_PATH}/{name}"
        meshcat.SetObject(f"{path}/body", Box(0.10, 0.07, 0.06), Rgba(0.18, 0.18, 0.22, 1.0))
        meshcat.SetObject(f"{path}/lens", Cylinder(0.022, 0.05), Rgba(0.05, 0.05, 0.05, 1.0))
        meshcat.SetTransform(f"{path}/lens", RigidTransform([0.0, 0.0, 0.055]))
        meshcat.SetTransform(path, X_WC)
        centres.append(X_WC.translation())
    return np.array(centres)


def _scene_points(scenario: GrabStrutScenario) -> np.ndarray:
    """Points (m, W) the view must show: the arm's link frames at home and the corners of the
    strut's placement area on the table."""
    scene = scenario.station.scene
    links = np.array([frame[:3, 3] for frame in link_frames_in_world(Q_HOME, scene.arm)])
    placement, (cx, cy) = scenario.randomness.placement, scene.table.top_center
    corners = np.array(
        [
            (cx + x, cy + y, scene.table.top_height + scene.strut.radius)
            for x in placement.x_range
            for y in placement.y_range
        ]
    )
    return np.vstack([links, corners])


def frame_view(meshcat: Meshcat, points_W: np.ndarray, margin: float = 0.9) -> None:
    """Point Meshcat's default camera at the centre of the points' bounding box from
    :data:`VIEW_DIRECTION`, at the least distance (m) where every point lies within ``margin``
    of the half field of view, vertically and (for a :data:`VIEW_ASPECT` window) horizontally."""
    target = 0.5 * (points_W.min(axis=0) + points_W.max(axis=0))
    backward = VIEW_DIRECTION / np.linalg.norm(VIEW_DIRECTION)
    right = np.cross([0.0, 0.0, 1.0], backward)
    right /= np.linalg.norm(right)
    up = np.cross(backward, right)
    offsets = points_W - target
    depth_beyond_target = -offsets @ backward
    tan_y = margin * math.tan(0.5 * MESHCAT_FOV_Y_RAD)
    distance = max(
        float(np.max(np.abs(offsets @ up) / tan_y - depth_beyond_target)),
        float(np.max(np.abs(offsets @ right) / (tan_y * VIEW_ASPECT) - depth_beyond_target)),
    )
    meshcat.SetCameraPose(target + distance * backward, target)


class _Timeline:
    """Lays the primitives' frames end to end in the recording and draws the carried strut."""

    def __init__(self, meshcat: Meshcat, station: GrabStrutStation) -> None:
        self.meshcat = meshcat
        self.recording = meshcat.get_mutable_recording()
        self.offset = 0.0
        """Start (s) of the current primitive in the recording."""
        self.latest: float | None = None
        """Latest simulated time (s) of the current primitive; None while it simulates nothing."""
        self.payload: RigidTransform | None = None
        self.last_frame = -1
        arm_diagram = station.diagrams["PI"]
        plant, strut = arm_diagram.plant, arm_diagram.scene.strut
        self.strut_path = (
            f"visualizer/{plant.GetModelInstanceName(strut.model_instance())}/{strut.name()}"
        )
        query = plant.get_geometry_query_input_port().Eval(arm_diagram.plant_context())
        inspector = query.inspector()
        for index, geometry in enumerate(plant.GetVisualGeometriesForBody(strut)):
            diffuse = inspector.GetIllustrationProperties(geometry).GetPropertyOrDefault(
                "phong", "diffuse", DRAKE_DEFAULT_DIFFUSE
            )
            path = f"{CARRIED_STRUT_PATH}/{index}"
            meshcat.SetObject(path, inspector.GetShape(geometry), diffuse)
            meshcat.SetTransform(path, inspector.GetPoseInFrame(geometry))
        self._show_carried(False)
        for diagram in station.diagrams.values():
            simulator = diagram.simulator
            simulator.set_monitor(self._monitor(diagram, simulator.get_monitor()))

    def begin(self, payload: RigidTransform | None) -> float:
        """Start a primitive that begins with ``payload`` (X_TS, or None); returns its start (s)."""
        self.recording.set_start_time(-self.offset)
        if (payload is None) != (self.payload is None):
            self._show_carried(payload is not None)
        self.payload = payload
        self.latest = None
        return self.offset

    def end(self) -> float:
        """End the primitive: returns the time it simulated (s); the next starts one frame on."""
        if self.latest is None:
            return 0.0
        fps = self.recording.frames_per_second()
        self.offset = (math.floor((self.offset + self.latest) * fps) + 1) / fps
        return self.latest

    def _show_carried(self, carried: bool) -> None:
        """Key, at the current primitive's start, which of the two strut drawings is visible."""
        self.meshcat.SetProperty(self.strut_path, "visible", not carried, 0.0)
        self.meshcat.SetProperty(CARRIED_STRUT_PATH, "visible", carried, 0.0)

    def _monitor(
        self, arm_diagram: ArmDiagram, station_monitor: Callable[[Context], EventStatus]
    ) -> Callable[[Context], EventStatus]:
        """A monitor that notes the simulated time and keys the carried strut at each new frame,
        then returns the station's monitor's verdict."""
        plant, tool = arm_diagram.plant, arm_diagram.scene.arm.tool

        def monitor(root_context: Context) -> EventStatus:
            time = root_context.get_time()
            self.latest = time if self.latest is None else max(self.latest, time)
            if self.payload is not None and self.recording.frame(time) != self.last_frame:
                X_WT = plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(root_context), tool)
                self.meshcat.SetTransform(CARRIED_STRUT_PATH, X_WT @ self.payload, time)
                self.last_frame = self.recording.frame(time)
            return station_monitor(root_context)

        return monitor

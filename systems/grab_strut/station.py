"""The Grab-Strut station: one Drake diagram a joint controller plugs into, and the primitives'
diagrams assembled from it, built once and re-used per episode.

:func:`make_station` gives the station (:class:`StationDiagram`, as
``manipulation.station.MakeHardwareStation`` gives one): the arm in a continuous plant with the
pad–strut spring–damper contact, the wrist force sensor and the stereo cameras, with exported ports
``actuation`` in and ``measured_state``, ``wrist_force``, ``contact_force``, ``image`` and
``body_poses`` out. :func:`make_arm_diagram` connects a joint tracker (a
:class:`~systems.grab_strut.trackers.JointTracker`: e1's PD or PI from
:data:`~systems.grab_strut.trackers.TRACKERS`, or a user's own LeafSystem) to it, following a
joint trajectory, optionally behind the PAC admittance, integrated by error-controlled RK3.
:class:`GrabStrutStation` holds one such diagram per tracker and one for the PAC (e2 MSD1..MSD4),
resets their contexts for an episode (:meth:`GrabStrutStation.start_episode`) and runs the
primitives from a :class:`WorldState`, which each primitive returns updated so that the next one
starts where it ended:

- :meth:`~GrabStrutStation.plan_move` (e4): Paul's straight line to a palm pose;
- :meth:`~GrabStrutStation.move` (e1): execute a plan with a tracker; spec: palm position error
  w.r.t. the set point at the end of the motion window below ``eps1``;
- :meth:`~GrabStrutStation.grasp` (e2 ``MSD1``..``MSD4``, e5 ``PI``): approach the strut from its
  estimated pose and press on it; spec: mean normal contact force over the end of the grasp window
  within ``eps2`` of F_des.

A simulation fault (integrator failure, NaN) or a planning failure is returned as the primitive's
failure (``fault`` says which), never raised. The parameter and result dataclasses
(:class:`StationParameters`, :class:`WorldState`, :class:`GraspParameters`, ...) live in
:mod:`systems.grab_strut.station_parameters`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialVelocity
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import (
    Context,
    Diagram,
    DiagramBuilder,
    EventStatus,
    System,
)
from pydrake.systems.primitives import MatrixGain
from pydrake.trajectories import PiecewisePolynomial

from systems.grab_strut.contact import PadStrutContact, WristForceSensor
from systems.grab_strut.controllers import (
    MSD_ADMITTANCES,
    JointTrajectory,
    JointTrajectorySource,
    PositionAccommodationController,
)
from systems.grab_strut.planner import PlanResult, plan_straight_line
from systems.grab_strut.puma560 import (
    apply_arm_dynamics,
    complete_arm_handles,
    palm_pose,
    tool_inertia,
)
from systems.grab_strut.scenario import GrabStrutScenario
from systems.grab_strut.scene import SceneHandles, SceneParameters, StrutPose, add_grab_strut_scene
from systems.grab_strut.station_parameters import (
    Episode,
    EpisodeRandomness,
    GraspParameters,
    GraspResult,
    IntegratorParameters,
    MoveParameters,
    MoveResult,
    StationParameters,
    WorldState,
    sample_episode,
)
from systems.grab_strut.stereo import StereoCameras
from systems.grab_strut.trackers import GRASP_TRACKER, TRACKERS, JointTracker, Tracker

__all__ = [
    "GRASP_ALGORITHMS",
    "Q_HOME",
    "ArmDiagram",
    "Episode",
    "EpisodeRandomness",
    "PAC",
    "GrabStrutStation",
    "StationDiagram",
    "GraspParameters",
    "GraspResult",
    "IntegratorParameters",
    "MoveParameters",
    "MoveResult",
    "StationParameters",
    "WorldState",
    "build_station",
    "fresh_integrator",
    "grasp_palm_pose",
    "make_arm_diagram",
    "make_station",
    "offset_along_approach",
    "sample_episode",
]
"""The station's names; its parameter and result dataclasses live in
:mod:`systems.grab_strut.station_parameters` and are importable from here as well."""

Q_HOME = np.array([0.0, 0.84, -3.28, 0.0, -0.70, np.pi])
"""Arm configuration at the start of an episode (rad): palm facing down above the table."""

PAC = "PAC"
"""The key of the grasps' diagram behind the PAC admittance in :attr:`GrabStrutStation.diagrams`."""
GRASP_ALGORITHMS = (*MSD_ADMITTANCES, "PI")
"""e2's MSD1..MSD4 (PAC) and e5's PI (position grasp)."""


class StationDiagram(Diagram):
    """The Grab-Strut station as one Drake diagram (:func:`make_station`): the arm and gripper in
    a continuous ``MultibodyPlant`` with its ``SceneGraph``, the pad–strut contact, the wrist force
    sensor and the stereo cameras, with exported ports:

    - input ``actuation`` (n = 8: the six arm joints then the two finger slides; N·m, N): the
      commanded joint torques and forces, a joint controller's output;
    - output ``measured_state`` (2 n: q then v of the same joints; rad, m, rad/s, m/s);
    - output ``wrist_force`` (3, N, world axes): the wrist sensor's reading of the force the
      gripper exerts on the environment (tool weight tared at its nominal mass);
    - output ``contact_force`` (3, N, world axes): the pad's true contact force on the strut;
    - output ``image`` (4 M, px): the strut's M point features in the left then the right camera
      (:class:`~systems.grab_strut.stereo.StereoCameras`);
    - output ``body_poses`` (abstract): the plant's body poses in W.

    Its parts are kept as attributes for the primitives that set up their contexts.
    """

    def __init__(self, scenario: GrabStrutScenario, meshcat: Meshcat | None = None) -> None:
        super().__init__()
        parameters = scenario.station
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
        scene = add_grab_strut_scene(plant, parameters.scene)
        plant.Finalize()
        if meshcat is not None:
            MeshcatVisualizer.AddToBuilder(
                builder,
                scene_graph,
                meshcat,
                MeshcatVisualizerParams(delete_on_initialization_event=False),
            )
        complete_arm_handles(plant, scene.arm)
        joints = scene.arm.actuated_joints
        selector = builder.AddNamedSystem(
            "state_selector",
            MatrixGain(plant.MakeStateSelectorMatrix([j.index() for j in joints])),
        )
        builder.Connect(plant.get_state_output_port(), selector.get_input_port())
        contact = builder.AddNamedSystem(
            "contact",
            PadStrutContact(
                plant, scene, parameters.contact.nominal_stiffness, parameters.contact.damping
            ),
        )
        sensor = builder.AddNamedSystem("wrist_sensor", WristForceSensor(plant, scene))
        assert scenario.stereo is not None  # set by GrabStrutScenario.__post_init__
        cameras = builder.AddNamedSystem(
            "cameras", StereoCameras(scenario.stereo, plant, scene.strut)
        )
        poses = plant.get_body_poses_output_port()
        builder.Connect(poses, contact.GetInputPort("body_poses"))
        builder.Connect(
            plant.get_body_spatial_velocities_output_port(),
            contact.GetInputPort("body_spatial_velocities"),
        )
        builder.Connect(
            contact.GetOutputPort("spatial_forces"), plant.get_applied_spatial_force_input_port()
        )
        builder.Connect(
            plant.get_reaction_forces_output_port(), sensor.GetInputPort("reaction_forces")
        )
        builder.Connect(poses, sensor.GetInputPort("body_poses"))
        builder.Connect(poses, cameras.GetInputPort("body_poses"))
        builder.ExportInput(plant.get_actuation_input_port(), "actuation")
        builder.ExportOutput(selector.get_output_port(), "measured_state")
        builder.ExportOutput(sensor.GetOutputPort("wrist_force"), "wrist_force")
        builder.ExportOutput(contact.GetOutputPort("contact_force"), "contact_force")
        builder.ExportOutput(cameras.GetOutputPort("image"), "image")
        builder.ExportOutput(poses, "body_poses")
        builder.BuildInto(self)
        self.set_name("grab_strut_station")
        self.plant = plant
        self.scene = scene
        self.contact = contact
        self.sensor = sensor
        self.cameras = cameras

    @property
    def num_joints(self) -> int:
        """n, the actuated joints (arm then fingers)."""
        return len(self.scene.arm.actuated_joints)


def make_station(
    scenario: GrabStrutScenario | None = None, meshcat: Meshcat | None = None
) -> StationDiagram:
    """The station diagram of ``scenario`` (default: the shipped one), into which a joint
    controller plugs (:class:`StationDiagram` lists its ports), as
    ``manipulation.station.MakeHardwareStation(scenario)`` gives one. With ``meshcat`` the scene is
    drawn there while simulating."""
    return StationDiagram(scenario if scenario is not None else GrabStrutScenario(), meshcat)


@dataclass
class ArmDiagram:
    """A primitive's diagram: the station, its joint tracker (optionally behind the PAC
    admittance) following a joint trajectory, and its simulator."""

    diagram: Diagram
    simulator: Simulator
    station: StationDiagram
    source: JointTrajectorySource
    tracker: JointTracker
    pac: PositionAccommodationController | None
    default_context: Context

    @property
    def plant(self) -> MultibodyPlant:
        return self.station.plant

    @property
    def scene(self) -> SceneHandles:
        return self.station.scene

    @property
    def contact(self) -> PadStrutContact:
        return self.station.contact

    @property
    def sensor(self) -> WristForceSensor:
        return self.station.sensor

    @property
    def context(self) -> Context:
        """The simulator's (root) context."""
        return self.simulator.get_mutable_context()

    def plant_context(self) -> Context:
        return self.plant.GetMyMutableContextFromRoot(self.context)

    def subsystem_context(self, system: System) -> Context:
        return system.GetMyMutableContextFromRoot(self.context)


def make_arm_diagram(
    scenario: GrabStrutScenario,
    tracker: JointTracker,
    with_pac: bool,
    meshcat: Meshcat | None = None,
    name: str = "tracker",
) -> ArmDiagram:
    """A primitive's diagram from :func:`make_station`: ``tracker`` (a :class:`JointTracker`)
    closes the loop on the station's ``measured_state`` and drives its ``actuation``, following a
    :class:`JointTrajectorySource`, optionally through the PAC admittance (which reads the
    station's ``wrist_force``); and its RK3 simulator.

    With ``meshcat`` the scene is drawn there while simulating (one primitive after another:
    each starts its own time at 0 and keeps the drawing of the previous one).
    """
    parameters = scenario.station
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", make_station(scenario, meshcat))
    builder.AddNamedSystem("tracker", tracker)
    source = builder.AddNamedSystem("trajectory", JointTrajectorySource(station.num_joints))
    builder.Connect(
        station.GetOutputPort("measured_state"), tracker.GetInputPort("estimated_state")
    )
    builder.Connect(tracker.get_actuation_output_port(), station.GetInputPort("actuation"))
    desired = source.GetOutputPort("desired_state")
    pac = None
    if with_pac:
        pac = builder.AddNamedSystem(
            "pac",
            PositionAccommodationController(
                parameters.scene.arm, parameters.scene.gripper, station.num_joints
            ),
        )
        builder.Connect(desired, pac.GetInputPort("nominal_state"))
        builder.Connect(station.GetOutputPort("wrist_force"), pac.GetInputPort("wrist_force"))
        desired = pac.GetOutputPort("desired_state")
    builder.Connect(desired, tracker.GetInputPort("desired_state"))
    diagram = builder.Build()
    diagram.set_name(f"grab_strut_{name}" + ("_pac" if with_pac else ""))
    simulator = Simulator(diagram)
    fresh_integrator(simulator, parameters.integrator)
    simulator.set_monitor(
        _runaway_monitor(diagram, station.plant, parameters.integrator.runaway_speed)
    )
    return ArmDiagram(
        diagram=diagram,
        simulator=simulator,
        station=station,
        source=source,
        tracker=tracker,
        pac=pac,
        default_context=simulator.get_context().Clone(),
    )


def fresh_integrator(simulator: Simulator, parameters: IntegratorParameters) -> None:
    """Give ``simulator`` a new RK3 integrator: one that remembers no step size from an earlier
    simulation, so that a primitive's numbers do not depend on what ran before it."""
    integrator = ResetIntegratorFromFlags(simulator, "runge_kutta3", parameters.max_step)
    integrator.set_target_accuracy(parameters.accuracy)
    integrator.set_requested_minimum_step_size(parameters.min_step)
    integrator.set_throw_on_minimum_step_size_violation(True)


def _runaway_monitor(diagram: Diagram, plant: MultibodyPlant, speed_limit: float):
    """A simulator monitor that fails the simulation when the plant's speeds blow up."""

    nothing = EventStatus.DidNothing()

    def monitor(root_context) -> EventStatus:
        velocities = plant.GetVelocities(plant.GetMyContextFromRoot(root_context))
        # Written so that a NaN speed fails too (every comparison with NaN is false).
        if not np.abs(velocities).max() <= speed_limit:
            return EventStatus.Failed(diagram, f"runaway: a joint speed exceeds {speed_limit}")
        return nothing

    return monitor


def grasp_palm_pose(
    strut_estimate: StrutPose, scene: SceneParameters, current_palm: np.ndarray
) -> np.ndarray:
    """The palm pose X_WP (4×4) with the pad's tip on the crest of the estimated strut.

    The strut lies on the table, whose height is known: only the estimate's horizontal centre
    and yaw are used (its z is not), the crest is at table top + 2 r. The approach axis (tool z)
    points straight down, the fingers (tool x) close across the strut's axis; of the two tool
    yaws that do this, the one nearer ``current_palm``'s is taken.
    """
    axis = np.array([np.cos(strut_estimate.yaw), np.sin(strut_estimate.yaw), 0.0])
    z_tool = np.array([0.0, 0.0, -1.0])
    y_tool = axis if axis @ current_palm[:3, 1] >= 0.0 else -axis
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([np.cross(y_tool, z_tool), y_tool, z_tool])
    pose[:3, 3] = [
        strut_estimate.x,
        strut_estimate.y,
        scene.table.top_height + 2.0 * scene.strut.radius,
    ]
    return pose


def offset_along_approach(pose: np.ndarray, distance: float) -> np.ndarray:
    """``pose`` moved ``distance`` (m) along its own z axis (the approach axis)."""
    moved = pose.copy()
    moved[:3, 3] += distance * pose[:3, 2]
    return moved


class GrabStrutStation:
    """The primitives' diagrams (:func:`make_arm_diagram`, each from :func:`make_station`), built
    once; episodes reset their contexts.

    ``trackers`` (default :data:`systems.grab_strut.trackers.TRACKERS`) gives e1's algorithms; the
    one named :data:`~systems.grab_strut.trackers.GRASP_TRACKER` also runs the grasps (e5 alone,
    e2 behind the PAC admittance). A user's joint controller replaces one by giving its
    :class:`~systems.grab_strut.trackers.Tracker` under that name.
    """

    def __init__(
        self,
        scenario: GrabStrutScenario,
        meshcat: Meshcat | None = None,
        trackers: Mapping[str, Tracker] = TRACKERS,
    ) -> None:
        if GRASP_TRACKER not in trackers:
            raise ValueError(f"the trackers must include the grasps' {GRASP_TRACKER!r}")
        self.scenario = scenario
        self.parameters = scenario.station
        self.trackers = tuple(trackers)
        self.diagrams = {
            name: make_arm_diagram(scenario, entry.make(self.parameters), False, meshcat, name)
            for name, entry in trackers.items()
        }
        grasp_tracker = trackers[GRASP_TRACKER].make(self.parameters)
        self.diagrams[PAC] = make_arm_diagram(scenario, grasp_tracker, True, meshcat, GRASP_TRACKER)
        self.episode: Episode | None = None

    # ------------------------------------------------------------------ episodes

    def start_episode(self, episode: Episode) -> WorldState:
        """Reset every diagram's context to its default and write ``episode`` into it.

        Returns the episode's initial world state: the arm at rest at :data:`Q_HOME`, fingers
        open, its actuators holding it against gravity, nothing grasped.
        """
        self.episode = episode
        for arm_diagram in self.diagrams.values():
            arm_diagram.context.SetTimeStateAndParametersFrom(arm_diagram.default_context)
            plant_context = arm_diagram.plant_context()
            apply_arm_dynamics(plant_context, arm_diagram.scene.arm, episode.arm_dynamics)
            arm_diagram.contact.set_contact(
                arm_diagram.subsystem_context(arm_diagram.contact),
                episode.contact_stiffness,
                self.parameters.contact.damping,
            )
        finger = self.parameters.finger_open
        q = np.concatenate([Q_HOME, [finger, finger]])
        arm_diagram = self.diagrams[PAC]
        self._set_plant_state(arm_diagram, q, np.zeros(8), payload=None)
        gravity = arm_diagram.plant.CalcGravityGeneralizedForces(arm_diagram.plant_context())
        joints = arm_diagram.scene.arm.actuated_joints
        holding = -np.array([gravity[joint.velocity_start()] for joint in joints])
        return WorldState(q=q, v=np.zeros(8), actuation=holding)

    def palm_pose(self, state: WorldState) -> np.ndarray:
        """X_WP (4×4) of the palm at ``state``."""
        scene = self.parameters.scene
        return palm_pose(state.q[:6], scene.arm, scene.gripper)

    # ------------------------------------------------------------------ primitives

    def preload_depth(self, parameters: GraspParameters) -> float:
        """The depth (m) beyond the estimated contact that the grasp's nominal path reaches."""
        stiffness = parameters.preload_stiffness
        if stiffness is None:
            stiffness = self.parameters.contact.nominal_stiffness
        return parameters.desired_force / stiffness

    def plan_move(
        self, state: WorldState, X_goal: np.ndarray, duration: float | None = None
    ) -> PlanResult:
        """e4: Paul's straight line of the palm from ``state`` to ``X_goal`` (4×4, world)."""
        scene = self.parameters.scene
        return plan_straight_line(
            state.q[:6], X_goal, scene.arm, scene.gripper, self.parameters.planner, duration
        )

    def move(
        self,
        state: WorldState,
        plan: PlanResult,
        tracker: str,
        parameters: MoveParameters | None = None,
    ) -> MoveResult:
        """e1: track ``plan`` with ``tracker`` (a name of the station's trackers) from ``state``.

        The fingers hold their current opening. A failed plan is a failed move (``fault``).
        ``parameters`` default to :class:`MoveParameters`'s.
        """
        parameters = MoveParameters() if parameters is None else parameters
        if tracker not in self.trackers:
            raise ValueError(f"unknown tracker {tracker!r}; expected one of {self.trackers}")
        if not plan.success:
            return MoveResult(False, math.inf, state, fault=f"no plan: {plan.failure}")
        started = time.perf_counter()
        arm_diagram = self.diagrams[tracker]
        fingers = PiecewisePolynomial(state.q[6:, None])
        window = plan.duration + parameters.settle_time
        self._prepare(arm_diagram, state, JointTrajectory((plan.trajectory, fingers)))
        fault = self._simulate(arm_diagram, window, initialize=True)
        final = self._state(arm_diagram, state.payload)
        error = float(np.linalg.norm(self.palm_pose(final)[:3, 3] - plan.goal[:3, 3]))
        return MoveResult(
            success=fault is None and error < parameters.eps1,
            position_error=error if fault is None else math.inf,
            state=final,
            fault=fault,
            simulated_time=arm_diagram.context.get_time(),
            wall_time=time.perf_counter() - started,
        )

    def grasp(
        self,
        state: WorldState,
        strut_estimate: StrutPose,
        algorithm: str,
        parameters: GraspParameters | None = None,
    ) -> GraspResult:
        """e2 (``MSD1``..``MSD4``) or e5 (``PI``): press on the strut at its estimated pose.

        ``strut_estimate`` is the pose the localisation (or the prior) gives (centre and yaw,
        the axis direction (cos yaw, sin yaw, 0)); the contact happens where the true strut is.
        On success the strut becomes the gripper's payload in the returned state (its true pose
        relative to the tool). ``parameters`` default to :class:`GraspParameters`'s.
        """
        parameters = GraspParameters() if parameters is None else parameters
        if algorithm not in GRASP_ALGORITHMS:
            raise ValueError(f"unknown grasp {algorithm!r}; expected one of {GRASP_ALGORITHMS}")
        started = time.perf_counter()
        target = offset_along_approach(
            grasp_palm_pose(strut_estimate, self.parameters.scene, self.palm_pose(state)),
            self.preload_depth(parameters),
        )
        plan = self.plan_move(state, target, duration=parameters.approach_time)
        if not plan.success:
            return GraspResult(
                False, math.inf, 0.0, 0.0, state, fault=f"no approach plan: {plan.failure}"
            )
        arm_diagram = self.diagrams[GRASP_TRACKER if algorithm == "PI" else PAC]
        window = parameters.approach_time + parameters.hold_time
        closed = self.parameters.scene.strut.radius + parameters.finger_clearance
        fingers = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
            [parameters.approach_time, parameters.approach_time + parameters.finger_close_time],
            np.column_stack([state.q[6:], [closed, closed]]),
            np.zeros(2),
            np.zeros(2),
        )
        self._prepare(arm_diagram, state, JointTrajectory((plan.trajectory, fingers)))
        if arm_diagram.pac is not None:
            arm_diagram.pac.configure(
                arm_diagram.subsystem_context(arm_diagram.pac),
                MSD_ADMITTANCES[algorithm],
                parameters.desired_force,
                target[:3, 2],
            )
        contact_context = arm_diagram.subsystem_context(arm_diagram.contact)
        fault = self._simulate(arm_diagram, window - parameters.measure_time, initialize=True)
        impulse_start = arm_diagram.contact.impulse(contact_context)
        if fault is None:
            fault = self._simulate(arm_diagram, window)
        approach_axis = target[:3, 2]
        impulse = arm_diagram.contact.impulse(contact_context) - impulse_start
        mean_force = float(-impulse @ approach_axis) / parameters.measure_time
        measured = float(
            -arm_diagram.sensor.GetOutputPort("wrist_force").Eval(
                arm_diagram.subsystem_context(arm_diagram.sensor)
            )
            @ approach_axis
        )
        error = mean_force - parameters.desired_force
        success = fault is None and abs(error) < parameters.eps2
        payload = self._payload_pose(arm_diagram) if success else state.payload
        return GraspResult(
            success=success,
            force_error=error if fault is None else math.inf,
            mean_force=mean_force,
            measured_force=measured,
            state=self._state(arm_diagram, payload),
            fault=fault,
            simulated_time=arm_diagram.context.get_time(),
            wall_time=time.perf_counter() - started,
        )

    # ------------------------------------------------------------------ internals

    def _set_plant_state(
        self, arm_diagram: ArmDiagram, q: np.ndarray, v: np.ndarray, payload: RigidTransform | None
    ) -> None:
        """Arm, fingers, strut (at its episode pose, at rest) and tool inertia in the plant."""
        assert self.episode is not None, "start_episode() first"
        plant, plant_context = arm_diagram.plant, arm_diagram.plant_context()
        arm = arm_diagram.scene.arm
        positions = plant.GetPositions(plant_context)
        velocities = plant.GetVelocities(plant_context)
        for joint, position, velocity in zip(arm.actuated_joints, q, v, strict=True):
            positions[joint.position_start()] = position
            velocities[joint.velocity_start()] = velocity
        plant.SetPositions(plant_context, positions)
        plant.SetVelocities(plant_context, velocities)
        strut = arm_diagram.scene.strut
        plant.SetFreeBodyPose(plant_context, strut, self.episode.strut_pose.transform())
        plant.SetFreeBodySpatialVelocity(plant_context, strut, SpatialVelocity.Zero())
        payload_inertia = None
        if payload is not None:
            payload_inertia = (
                strut.default_spatial_inertia()
                .ReExpress(payload.rotation())
                .Shift(-payload.translation())
            )
        arm.tool.SetSpatialInertiaInBodyFrame(
            plant_context,
            tool_inertia(arm, self.episode.arm_dynamics.gripper_mass_scale, payload_inertia),
        )

    def _prepare(
        self, arm_diagram: ArmDiagram, state: WorldState, trajectory: JointTrajectory
    ) -> None:
        """Put ``state`` and ``trajectory`` into the diagram's context at t = 0."""
        arm_diagram.context.SetTime(0.0)
        self._set_plant_state(arm_diagram, state.q, state.v, state.payload)
        arm_diagram.source.set_trajectory(
            arm_diagram.subsystem_context(arm_diagram.source), trajectory
        )
        arm_diagram.contact.reset_impulse(arm_diagram.subsystem_context(arm_diagram.contact))
        if arm_diagram.pac is not None:
            arm_diagram.pac.reset_offset(arm_diagram.subsystem_context(arm_diagram.pac))
        arm_diagram.tracker.start_bumpless(
            arm_diagram.subsystem_context(arm_diagram.tracker), state.actuation
        )

    def _simulate(
        self, arm_diagram: ArmDiagram, until: float, initialize: bool = False
    ) -> str | None:
        """Simulate to ``until`` (s), first initializing the simulator if asked (a primitive's
        first call); a fault is returned as text, never raised."""
        try:
            if initialize:
                fresh_integrator(arm_diagram.simulator, self.parameters.integrator)
                arm_diagram.simulator.Initialize()
            arm_diagram.simulator.AdvanceTo(until)
        except RuntimeError as error:
            return f"simulation failed: {error}"
        state = arm_diagram.context.get_continuous_state_vector().CopyToVector()
        if not np.all(np.isfinite(state)):
            return "non-finite state"
        return None

    def _state(self, arm_diagram: ArmDiagram, payload: RigidTransform | None) -> WorldState:
        plant, plant_context = arm_diagram.plant, arm_diagram.plant_context()
        positions = plant.GetPositions(plant_context)
        velocities = plant.GetVelocities(plant_context)
        joints = arm_diagram.scene.arm.actuated_joints
        actuation = arm_diagram.tracker.get_actuation_output_port().Eval(
            arm_diagram.subsystem_context(arm_diagram.tracker)
        )
        return WorldState(
            q=np.array([positions[j.position_start()] for j in joints]),
            v=np.array([velocities[j.velocity_start()] for j in joints]),
            actuation=np.array(actuation),
            payload=payload,
        )

    def _payload_pose(self, arm_diagram: ArmDiagram) -> RigidTransform:
        """X_TS of the (true) strut relative to the tool now."""
        plant, plant_context = arm_diagram.plant, arm_diagram.plant_context()
        return plant.CalcRelativeTransform(
            plant_context,
            arm_diagram.scene.arm.tool.body_frame(),
            arm_diagram.scene.strut.body_frame(),
        )


def build_station(
    scenario: GrabStrutScenario | None = None,
    meshcat: Meshcat | None = None,
    trackers: Mapping[str, Tracker] = TRACKERS,
) -> GrabStrutStation:
    """Build the primitives' diagrams once (per worker process); re-use them for every episode.

    ``meshcat`` (optional) draws every primitive's simulation there, e.g. to record a replay;
    ``trackers`` see :class:`GrabStrutStation`.
    """
    return GrabStrutStation(
        scenario if scenario is not None else GrabStrutScenario(), meshcat, trackers
    )

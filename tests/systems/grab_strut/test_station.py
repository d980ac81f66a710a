"""The Grab-Strut station (systems.grab_strut.station): the diagram's (make_station) exported ports
read what the plant, the contact, the wrist sensor and the cameras compute, a joint controller
written by a user plugs into it and grasps as the station's own trackers do; the e2 PAC and e5
position grasps' steady-state forces against their analytic values."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, Context, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from systems.grab_strut.contact import ContactStiffnessRange
from systems.grab_strut.controllers import MSD_ADMITTANCES, JointPIGains
from systems.grab_strut.primitive_specs import stereo_pose
from systems.grab_strut.puma560 import ArmDynamicsSample, palm_jacobian
from systems.grab_strut.scenario import GrabStrutScenario
from systems.grab_strut.scene import StrutPose
from systems.grab_strut.station import (
    Q_HOME,
    Episode,
    GraspParameters,
    MoveParameters,
    build_station,
    grasp_palm_pose,
    make_station,
    offset_along_approach,
)
from systems.grab_strut.stereo import stereo_rig
from systems.grab_strut.trackers import TRACKERS, Tracker

pytestmark = pytest.mark.drake

SCENARIO = GrabStrutScenario()
STRUT = StrutPose(0.55, -0.15, 0.315, np.pi / 2)
EPISODE = Episode(STRUT, ArmDynamicsSample(), 5000.0)
HOLD_TOLERANCE = 1e-3
"""rad: how far a held joint may drift under a controller with integral action in 1 s."""
SAME_FORCE = 0.01
"""N: a user's controller with the same law as the station's PI gives the same grasp force to
well within eps2 (0.6 N); only the integration (Python against C++) differs."""


class UserPI(LeafSystem):
    """A user's joint controller, written from scratch: u = Kp e + Ki z + Kd ė, ż = e, with
    e = q_d - q (the law of the station's PI, not its code)."""

    def __init__(self, gains: JointPIGains) -> None:
        super().__init__()
        self._kp, self._ki, self._kd = (
            np.asarray(g, dtype=float) for g in (gains.kp, gains.ki, gains.kd)
        )
        n = self._n = len(self._kp)
        self._estimated = self.DeclareVectorInputPort("estimated_state", 2 * n)
        self._desired = self.DeclareVectorInputPort("desired_state", 2 * n)
        self.DeclareContinuousState(n)
        self._actuation = self.DeclareVectorOutputPort("actuation", n, self._calc_actuation)

    def get_actuation_output_port(self):
        return self._actuation

    def start_bumpless(self, context: Context, actuation: np.ndarray) -> None:
        error = self._desired.Eval(context) - self._estimated.Eval(context)
        held = np.asarray(actuation) - self._kp * error[: self._n] - self._kd * error[self._n :]
        integral = np.zeros(self._n)
        acting = self._ki > 0.0  # the fingers have no integral action
        integral[acting] = held[acting] / self._ki[acting]
        context.get_mutable_continuous_state_vector().SetFromVector(integral)

    def DoCalcTimeDerivatives(self, context: Context, derivatives) -> None:
        error = self._desired.Eval(context) - self._estimated.Eval(context)
        derivatives.get_mutable_vector().SetFromVector(error[: self._n])

    def _calc_actuation(self, context: Context, output: BasicVector) -> None:
        error = self._desired.Eval(context) - self._estimated.Eval(context)
        integral = context.get_continuous_state_vector().CopyToVector()
        output.SetFromVector(
            self._kp * error[: self._n] + self._ki * integral + self._kd * error[self._n :]
        )


def _set_arm(station, context: Context, q: np.ndarray) -> None:
    plant = station.plant
    plant_context = plant.GetMyMutableContextFromRoot(context)
    positions = plant.GetPositions(plant_context)
    for joint, value in zip(station.scene.arm.actuated_joints, q, strict=True):
        positions[joint.position_start()] = value
    plant.SetPositions(plant_context, positions)
    plant.SetFreeBodyPose(plant_context, station.scene.strut, STRUT.transform())


def test_the_station_exports_the_commanded_and_measured_ports() -> None:
    station = make_station(SCENARIO)
    inputs = {station.get_input_port(i).get_name() for i in range(station.num_input_ports())}
    outputs = {station.get_output_port(i).get_name() for i in range(station.num_output_ports())}
    assert inputs == {"actuation"}
    assert outputs == {"measured_state", "wrist_force", "contact_force", "image", "body_poses"}
    context = station.CreateDefaultContext()
    q = np.concatenate([Q_HOME, [0.03, 0.04]])
    _set_arm(station, context, q)
    station.GetInputPort("actuation").FixValue(context, np.zeros(8))
    np.testing.assert_array_equal(
        station.GetOutputPort("measured_state").Eval(context), np.concatenate([q, np.zeros(8)])
    )
    # Far from the strut: no contact force.
    np.testing.assert_array_equal(station.GetOutputPort("contact_force").Eval(context), 0.0)
    # The image is the rig's projection of the strut's features at the plant's strut pose.
    rig = stereo_rig(SCENARIO.stereo)
    expected, _ = rig.project(rig.feature_points_W(stereo_pose(STRUT)))
    np.testing.assert_allclose(
        station.GetOutputPort("image").Eval(context), expected.ravel(), atol=1e-9
    )


def test_a_user_controller_holds_the_arm_through_the_station_ports() -> None:
    """Wired by hand as a Drake user would: the station's measured state into the controller, its
    actuation back into the station, a constant set point: the arm holds Q_HOME under gravity."""
    builder = DiagramBuilder()
    station = builder.AddSystem(make_station(SCENARIO))
    controller = builder.AddSystem(UserPI(SCENARIO.station.pi_gains))
    q = np.concatenate([Q_HOME, [0.045, 0.045]])
    set_point = builder.AddSystem(ConstantVectorSource(np.concatenate([q, np.zeros(8)])))
    builder.Connect(
        station.GetOutputPort("measured_state"), controller.GetInputPort("estimated_state")
    )
    builder.Connect(set_point.get_output_port(), controller.GetInputPort("desired_state"))
    builder.Connect(controller.get_actuation_output_port(), station.GetInputPort("actuation"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    _set_arm(station, context, q)
    simulator.AdvanceTo(1.0)
    measured = station.GetOutputPort("measured_state").Eval(station.GetMyContextFromRoot(context))
    assert np.abs(measured[:6] - Q_HOME).max() < HOLD_TOLERANCE
    # The untouched arm falls without it: the controller is what holds it.
    assert np.abs(measured[:6] - Q_HOME).max() < 0.1 * _fall_without_control()


def _fall_without_control() -> float:
    station = make_station(SCENARIO)
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    _set_arm(
        station, station.GetMyMutableContextFromRoot(context), np.concatenate([Q_HOME, [0.045] * 2])
    )
    station.GetInputPort("actuation").FixValue(
        station.GetMyMutableContextFromRoot(context), np.zeros(8)
    )
    simulator.AdvanceTo(0.1)
    measured = station.GetOutputPort("measured_state").Eval(station.GetMyContextFromRoot(context))
    return float(np.abs(measured[:6] - Q_HOME).max())


def _approach_and_grasp(station, algorithm: str):
    state = station.start_episode(EPISODE)
    goal = offset_along_approach(
        grasp_palm_pose(STRUT, station.parameters.scene, station.palm_pose(state)), -0.05
    )
    move = station.move(state, station.plan_move(state, goal), "PI")
    assert move.success
    return station.grasp(move.state, STRUT, algorithm)


@pytest.mark.parametrize("algorithm", ["PI", "MSD3"])
def test_a_user_controller_runs_the_station_s_grasps(algorithm: str) -> None:
    """The user's PI replaces the station's (e1 PI, e5's position grasp, the PAC's inner loop):
    the grasp meets eps2 with the force the station's own PI gives."""
    own = _approach_and_grasp(build_station(SCENARIO), algorithm)
    user_pi = Tracker("PI", lambda parameters: UserPI(parameters.pi_gains), TRACKERS["PI"].law)
    trackers = {**TRACKERS, "PI": user_pi}
    station = build_station(SCENARIO, trackers=trackers)
    assert all(isinstance(station.diagrams[name].tracker, UserPI) for name in ("PI", "PAC"))
    user = _approach_and_grasp(station, algorithm)
    assert user.success and own.success
    assert abs(user.force_error) < SCENARIO.grasp.eps2
    assert user.mean_force == pytest.approx(own.mean_force, abs=SAME_FORCE)


K_ENV = 5000.0
"""The stated pad stiffness of these tests (N/m)."""


LONG_HOLD = 4.0
"""s: long enough for the joint PI's slowest mode, so that the window measures the steady state."""


FORCE_TOLERANCE = 0.05
"""N: 0.5 % of F_des, the steady-state agreement required from the simulation."""


@pytest.fixture(scope="module")
def station():
    return build_station()


def _at_pregrasp(station, gripper_mass_scale=1.0, stiffness=K_ENV):
    state = station.start_episode(
        Episode(STRUT, ArmDynamicsSample(gripper_mass_scale=gripper_mass_scale), stiffness)
    )
    goal = offset_along_approach(
        grasp_palm_pose(STRUT, station.parameters.scene, station.palm_pose(state)), -0.05
    )
    move = station.move(state, station.plan_move(state, goal), "PI")
    assert move.success
    return move.state


@pytest.mark.parametrize("algorithm", list(MSD_ADMITTANCES))
def test_pac_steady_state_force_error_is_k_fdes_over_k_plus_kenv(station, algorithm):
    """Nominal on the strut's surface (no preload), exact sensor: F - F_des = -K F_des/(K + k)."""
    spec = GraspParameters(preload_stiffness=math.inf, hold_time=LONG_HOLD)
    result = station.grasp(_at_pregrasp(station), STRUT, algorithm, spec)
    stiffness = MSD_ADMITTANCES[algorithm].stiffness
    predicted = -stiffness * spec.desired_force / (stiffness + K_ENV)
    assert result.fault is None
    assert result.simulated_time == pytest.approx(spec.approach_time + spec.hold_time)
    assert result.force_error == pytest.approx(predicted, abs=FORCE_TOLERANCE)
    # The wrist sensor (nominal gripper mass) reads the contact force.
    assert result.measured_force == pytest.approx(result.mean_force, abs=FORCE_TOLERANCE)


def test_wrist_sensor_reads_the_contact_force_vector_at_rest(station):
    """Reaction of the wrist weld, rotated to the world, tool weight removed: it equals the
    pad's contact force once the arm has settled (exactly so at zero acceleration)."""
    spec = GraspParameters(hold_time=LONG_HOLD)
    result = station.grasp(_at_pregrasp(station), STRUT, "MSD3", spec)
    assert result.success
    arm_diagram = station.diagrams["PAC"]
    wrist = arm_diagram.sensor.GetOutputPort("wrist_force").Eval(
        arm_diagram.subsystem_context(arm_diagram.sensor)
    )
    contact = arm_diagram.contact.GetOutputPort("contact_force").Eval(
        arm_diagram.subsystem_context(arm_diagram.contact)
    )
    assert np.linalg.norm(contact) == pytest.approx(spec.desired_force, abs=2.0)
    np.testing.assert_allclose(wrist, contact, atol=0.01)


def test_preload_and_sensor_bias_enter_as_the_analytic_model_says(station):
    """Preload δ0 = F_des / 5000 N/m (the nominal stiffness) against the stiffest pad of the
    stated interval (5250 N/m), a gripper 10 % heavier than the sensor's tare (bias b = -0.1 m g):
    F - F_des = (K (k δ0 - F_des) - k b) / (K + k); the position grasp gives k δ0 - F_des."""
    stiffness = ContactStiffnessRange().stiffness_range[1]
    state = _at_pregrasp(station, gripper_mass_scale=1.1, stiffness=stiffness)
    spec = GraspParameters(hold_time=LONG_HOLD)
    bias = -0.1 * station.parameters.scene.gripper.subtree_mass * 9.81
    position_error = stiffness * station.preload_depth(spec) - spec.desired_force
    for algorithm in ("MSD2", "MSD4", "PI"):
        result = station.grasp(state, STRUT, algorithm, spec)
        if algorithm == "PI":
            predicted = position_error
        else:
            gain = MSD_ADMITTANCES[algorithm].stiffness
            predicted = (gain * position_error - stiffness * bias) / (gain + stiffness)
        assert result.force_error == pytest.approx(predicted, abs=FORCE_TOLERANCE), algorithm
        assert result.measured_force - result.mean_force == pytest.approx(bias, abs=0.02)


def test_in_the_default_window_the_admittances_have_settled_and_the_position_grasp_has_not(
    station,
):
    """e5 has no force loop: its force comes only as fast as the joint PI's integral removes the
    arm's deflection under the contact load, so at the end of the default window it is still
    short of its steady state, while the admittances' force loops have settled (MSD4, a position
    grasp for half, carries a little of the PI's deficit)."""
    state = _at_pregrasp(station)
    window, steady = GraspParameters(), GraspParameters(hold_time=LONG_HOLD)
    for algorithm, tolerance in (("MSD1", 0.05), ("MSD2", 0.05), ("MSD3", 0.05), ("MSD4", 0.15)):
        settled = station.grasp(state, STRUT, algorithm, steady).force_error
        in_window = station.grasp(state, STRUT, algorithm, window).force_error
        assert in_window == pytest.approx(settled, abs=tolerance), algorithm
    settled = station.grasp(state, STRUT, "PI", steady).force_error
    in_window = station.grasp(state, STRUT, "PI", window).force_error
    assert settled == pytest.approx(0.0, abs=FORCE_TOLERANCE)  # k = the nominal stiffness
    assert in_window < settled - 0.3


def test_a_lateral_pose_error_lowers_the_position_grasps_force(station):
    """Off the crest by e the pad meets the round strut lower and at a slant: with h = r + R - δ0
    the pad centre's height over the axis, depth = r + R - sqrt(e² + h²) and the position
    grasp's force along the approach axis is k·depth·h / sqrt(e² + h²)."""
    state = _at_pregrasp(station)
    spec = GraspParameters(hold_time=LONG_HOLD)
    scene = station.parameters.scene
    reach = scene.strut.radius + scene.gripper.pad_radius
    offset = 0.006
    estimate = StrutPose(STRUT.x + offset, STRUT.y, STRUT.z, STRUT.yaw)
    result = station.grasp(state, estimate, "PI", spec)
    height = reach - station.preload_depth(spec)
    distance = math.hypot(offset, height)
    predicted = K_ENV * (reach - distance) * height / distance
    assert result.mean_force == pytest.approx(predicted, abs=FORCE_TOLERANCE)
    assert result.mean_force < 0.8 * spec.desired_force


def test_a_missed_strut_is_a_failed_grasp_with_the_whole_force_missing(station):
    state = _at_pregrasp(station)
    estimate = StrutPose(STRUT.x + 0.05, STRUT.y, STRUT.z, STRUT.yaw)
    spec = GraspParameters()
    result = station.grasp(state, estimate, "MSD4", spec)
    assert result.fault is None and not result.success
    assert result.force_error == pytest.approx(-spec.desired_force, abs=1e-9)
    assert result.state.payload is None


def test_a_grasped_strut_is_carried_and_loads_the_next_move(station):
    """After a successful grasp the strut's weight W sags the PD-held palm by about
    J Kp⁻¹ Jᵀ W (W as a wrench at the palm)."""
    state = _at_pregrasp(station)
    grasp = station.grasp(state, STRUT, "MSD3")
    assert grasp.success, grasp.force_error
    payload = grasp.state.payload
    assert payload is not None
    lift = station.palm_pose(grasp.state)
    lift[2, 3] += 0.15
    plan = station.plan_move(grasp.state, lift)
    settle = MoveParameters(settle_time=3.0)
    carrying = station.move(grasp.state, plan, "PD", settle)
    empty = station.move(replace(grasp.state, payload=None), plan, "PD", settle)
    sag = station.palm_pose(carrying.state)[:3, 3] - station.palm_pose(empty.state)[:3, 3]

    scene = station.parameters.scene
    weight = np.array([0.0, 0.0, -scene.strut.mass * 9.81])
    palm = station.palm_pose(carrying.state)
    lever = palm[:3, :3] @ (payload.translation() - [0.0, 0.0, scene.gripper.tool_length])
    wrench = np.concatenate([np.cross(lever, weight), weight])
    jacobian = palm_jacobian(plan.joint_samples[-1], scene.arm, scene.gripper)
    kp = np.diag(station.parameters.pd_gains.kp[:6])
    predicted = (jacobian @ np.linalg.solve(kp, jacobian.T @ wrench))[3:]
    # Kp alone neglects the gravity stiffness ∂τ_g/∂q (about 8 % of it here): 15 % agreement.
    assert np.linalg.norm(sag - predicted) < 0.15 * np.linalg.norm(predicted)
    assert carrying.position_error > empty.position_error

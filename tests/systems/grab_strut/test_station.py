"""The station diagram (make_station): its exported ports read what the plant, the contact, the
wrist sensor and the cameras compute, and a joint controller written by a user plugs into it and
grasps as the station's own trackers do."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, Context, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from systems.grab_strut.controllers import JointPIGains
from systems.grab_strut.primitive_specs import stereo_pose
from systems.grab_strut.puma560 import ArmDynamicsSample
from systems.grab_strut.scenario import GrabStrutScenario
from systems.grab_strut.scene import StrutPose
from systems.grab_strut.station import (
    Q_HOME,
    Episode,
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

"""e1's controllers (systems.grab_strut.controllers): the joint PD leaves the gravity error the
linearisation predicts; the PI removes it."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from systems.grab_strut.controllers import (
    MSD_ADMITTANCES,
    Admittance,
    JointPD,
    JointPDGains,
    JointPI,
    JointPIGains,
    JointTrajectory,
    PositionAccommodationController,
)
from systems.grab_strut.puma560 import (
    ArmDynamicsSample,
    GripperParameters,
    Puma560Parameters,
    palm_pose,
)
from systems.grab_strut.scenario import GrabStrutScenario
from systems.grab_strut.scene import StrutPose
from systems.grab_strut.station import (
    Episode,
    MoveParameters,
    StationParameters,
    WorldState,
    build_station,
    grasp_palm_pose,
    offset_along_approach,
)

pytestmark = pytest.mark.drake

STRUT = StrutPose(0.55, -0.15, 0.315, np.pi / 2)


@pytest.fixture(scope="module")
def station():
    return build_station()


@pytest.fixture(scope="module")
def pregrasp(station):
    """An episode at nominal dynamics and the planned move from home to above the strut."""
    state = station.start_episode(Episode(STRUT, ArmDynamicsSample(), 5000.0))
    goal = offset_along_approach(
        grasp_palm_pose(STRUT, station.parameters.scene, station.palm_pose(state)),
        -0.05,
    )
    plan = station.plan_move(state, goal)
    assert plan.success
    return state, plan


def _gravity_load(station, q_arm):
    """τ_g(q): the arm torques (N·m) that hold the arm, gripper included, at ``q_arm``."""
    arm_diagram = station.diagrams["PD"]
    plant, context = arm_diagram.plant, arm_diagram.plant.CreateDefaultContext()
    positions = plant.GetPositions(context)
    for joint, q in zip(arm_diagram.scene.arm.arm_joints, q_arm, strict=True):
        positions[joint.position_start()] = q
    plant.SetPositions(context, positions)
    gravity = plant.CalcGravityGeneralizedForces(context)
    return -np.array([gravity[j.velocity_start()] for j in arm_diagram.scene.arm.arm_joints])


def test_pd_steady_state_error_matches_the_linearised_gravity_prediction(station, pregrasp):
    """Holding a set point q_d, PD settles where Kp e = τ_g(q_d - e) (e = q_d - q, τ_g the
    holding torque); linearised, e_ss = (Kp + ∂τ_g/∂q)⁻¹ τ_g(q_d)."""
    state, plan = pregrasp
    q_set = plan.joint_samples[-1]
    step = 1e-6
    gravity_stiffness = np.column_stack(
        [
            (
                _gravity_load(station, q_set + step * unit)
                - _gravity_load(station, q_set - step * unit)
            )
            / (2 * step)
            for unit in np.eye(6)
        ]
    )
    kp = np.diag(station.parameters.pd_gains.kp[:6])
    predicted = np.linalg.solve(kp + gravity_stiffness, _gravity_load(station, q_set))

    start = WorldState(q=np.concatenate([q_set, state.q[6:]]), v=np.zeros(8), actuation=np.zeros(8))
    hold = station.plan_move(start, station.palm_pose(start))
    result = station.move(start, hold, "PD", MoveParameters(settle_time=3.0))
    measured = q_set - result.state.q[:6]
    assert np.max(np.abs(measured)) > 5e-3  # gravity leaves a visible error (rad)
    # The linearisation neglects O(e²) terms: agreement within 3 % of the error's size.
    np.testing.assert_allclose(measured, predicted, atol=0.03 * np.max(np.abs(predicted)))
    print("PD e_ss (rad):", measured, "predicted:", predicted)


def test_pi_removes_the_gravity_error_within_the_motion_window(station, pregrasp):
    """A 5 mm spec on the palm position at the end of the window: PD fails it by its gravity
    error, PI meets it with margin."""
    state, plan = pregrasp
    spec = MoveParameters(eps1=0.005)
    pd = station.move(state, plan, "PD", spec)
    pi = station.move(state, plan, "PI", spec)
    assert pd.fault is None and pi.fault is None
    assert pd.position_error > 2 * spec.eps1 and not pd.success
    assert pi.position_error < spec.eps1 / 10 and pi.success
    palm = palm_pose(pi.state.q[:6], Puma560Parameters(), GripperParameters())
    assert np.linalg.norm(palm[:3, 3] - plan.goal[:3, 3]) == pytest.approx(pi.position_error)


def test_pi_tracker_takes_over_without_a_bump():
    gains = JointPIGains()
    tracker = JointPI(gains)
    context = tracker.CreateDefaultContext()
    q = np.linspace(0.1, 0.8, 8)
    tracker.GetInputPort("estimated_state").FixValue(context, np.concatenate([q, np.zeros(8)]))
    tracker.GetInputPort("desired_state").FixValue(context, np.concatenate([q + 1e-3, np.zeros(8)]))
    previous = np.array([5.0, 30.0, 6.0, 0.1, 0.2, 0.0, 0.0, 0.0])
    tracker.start_bumpless(context, previous)
    expected = previous.copy()
    no_integral = np.array(gains.ki) == 0.0
    expected[no_integral] = (np.array(gains.kp) * 1e-3)[no_integral]
    np.testing.assert_allclose(
        tracker.get_actuation_output_port().Eval(context), expected, atol=1e-12
    )


def test_pd_output_is_proportional_and_derivative_only():
    gains = JointPDGains()
    tracker = JointPD(gains)
    context = tracker.CreateDefaultContext()
    rng = np.random.default_rng(2)
    estimated, desired = rng.normal(size=16), rng.normal(size=16)
    tracker.GetInputPort("estimated_state").FixValue(context, estimated)
    tracker.GetInputPort("desired_state").FixValue(context, desired)
    expected = np.array(gains.kp) * (desired[:8] - estimated[:8]) + np.array(gains.kd) * (
        desired[8:] - estimated[8:]
    )
    np.testing.assert_allclose(tracker.GetOutputPort("actuation").Eval(context), expected)


def test_trajectory_reference_holds_each_block_with_zero_velocity_outside_its_span():
    from pydrake.trajectories import PiecewisePolynomial

    arm = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
        [0.0, 1.0, 2.0], np.array([[0.0, 1.0, 3.0]]), np.zeros(1), np.zeros(1)
    )
    fingers = PiecewisePolynomial.FirstOrderHold([1.5, 2.5], np.array([[0.04, 0.02]]))
    trajectory = JointTrajectory((arm, fingers))
    np.testing.assert_allclose(trajectory.desired_state(-1.0), [0.0, 0.04, 0.0, 0.0])
    np.testing.assert_allclose(trajectory.desired_state(5.0), [3.0, 0.02, 0.0, 0.0])
    at_one = trajectory.desired_state(1.0)
    assert at_one[1] == 0.04 and at_one[2] > 0.0 and at_one[3] == 0.0
    np.testing.assert_allclose(trajectory.desired_state(2.0)[[1, 3]], [0.03, -0.02])
    constant = JointTrajectory.constant(np.array([0.5, 0.6]))
    np.testing.assert_allclose(constant.desired_state(123.0), [0.5, 0.6, 0.0, 0.0])


def test_pac_offset_settles_at_force_error_over_stiffness_and_moves_the_palm_along_the_axis():
    """With F_meas held constant the admittance settles at x = (F_meas - F_des) / K and the
    reference palm moves by -x·u with its orientation unchanged."""
    arm, gripper = Puma560Parameters(), GripperParameters()
    pac = PositionAccommodationController(arm, gripper, num_joints=8)
    context = pac.CreateDefaultContext()
    q_nominal = np.array([0.0, 0.6, -3.2, 0.0, -0.5, np.pi, 0.03, 0.03])
    axis = np.array([0.0, 0.0, -1.0])
    admittance = Admittance(mass=4.0, damping=400.0, stiffness=1000.0)
    pac.configure(context, admittance, desired_force=10.0, approach_axis=axis)
    pac.GetInputPort("nominal_state").FixValue(context, np.concatenate([q_nominal, np.zeros(8)]))
    pac.GetInputPort("wrist_force").FixValue(context, -14.0 * axis)  # F_meas = 14 N
    simulator = Simulator(pac, context)
    simulator.AdvanceTo(8.0)  # 20 time constants B/K
    x, x_dot = pac.offset(context)
    assert x == pytest.approx(4.0 / admittance.stiffness, rel=1e-4)
    assert abs(x_dot) < 1e-4  # m/s: at rest up to the integrator's error
    desired = pac.GetOutputPort("desired_state").Eval(context)
    nominal_palm = palm_pose(q_nominal[:6], arm, gripper)
    shifted_palm = palm_pose(desired[:6], arm, gripper)
    # J⁻¹ maps the 4 mm offset to first order: the second-order residual stays below 1.5 %
    # of it (60 µm) and the orientation within 1e-4 rad.
    np.testing.assert_allclose(shifted_palm[:3, 3], nominal_palm[:3, 3] - x * axis, atol=6e-5)
    np.testing.assert_allclose(shifted_palm[:3, :3], nominal_palm[:3, :3], atol=1e-4)
    np.testing.assert_allclose(desired[6:8], q_nominal[6:8])


def test_pac_correction_follows_each_new_nominal_configuration_and_axis():
    """The PAC keeps its last J⁻¹ solve: a new nominal configuration or approach axis must give
    what a fresh controller gives, not the previous correction."""
    arm, gripper = Puma560Parameters(), GripperParameters()

    def desired(pac, context, q_nominal, axis):
        pac.configure(context, MSD_ADMITTANCES["MSD2"], desired_force=10.0, approach_axis=axis)
        pac.GetInputPort("nominal_state").FixValue(
            context, np.concatenate([q_nominal, np.full(8, 0.1)])
        )
        pac.GetInputPort("wrist_force").FixValue(context, np.zeros(3))
        context.get_mutable_continuous_state_vector().SetFromVector([0.004, 0.02])
        return pac.GetOutputPort("desired_state").Eval(context)

    first_q = np.array([0.0, 0.6, -3.2, 0.0, -0.5, np.pi, 0.03, 0.03])
    moved_q = first_q + np.array([0.1, -0.05, 0.1, 0.2, 0.1, -0.1, 0.0, 0.0])
    cases = [  # each differs from the previous in the axis or in the configuration only
        (first_q, np.array([0.0, 0.0, -1.0])),
        (first_q, np.array([0.6, 0.0, -0.8])),
        (moved_q, np.array([0.6, 0.0, -0.8])),
    ]
    kept = PositionAccommodationController(arm, gripper, num_joints=8)
    kept_context = kept.CreateDefaultContext()
    outputs = []
    for q_nominal, axis in cases:
        fresh = PositionAccommodationController(arm, gripper, num_joints=8)
        expected = desired(fresh, fresh.CreateDefaultContext(), q_nominal, axis)
        outputs.append(desired(kept, kept_context, q_nominal, axis))
        np.testing.assert_array_equal(outputs[-1], expected)
    corrections = [output[:6] - q[:6] for output, (q, _) in zip(outputs, cases, strict=True)]
    assert not np.allclose(corrections[0], corrections[1])
    assert not np.allclose(corrections[1], corrections[2])


def test_a_diverging_simulation_is_a_reported_fault_not_an_exception():
    unstable = StationParameters(
        pd_gains=JointPDGains(kp=tuple(-k for k in JointPDGains().kp), kd=JointPDGains().kd)
    )
    station = build_station(GrabStrutScenario(station=unstable))
    state = station.start_episode(Episode(STRUT, ArmDynamicsSample(), 5000.0))
    goal = station.palm_pose(state)
    goal[:3, 3] += [0.0, 0.0, -0.02]
    result = station.move(state, station.plan_move(state, goal), "PD")
    assert not result.success
    assert (
        result.fault is not None
        or not math.isfinite(result.position_error)
        or result.position_error > 0.1
    )


def test_a_station_can_draw_its_primitives_in_meshcat():
    from pydrake.geometry import Meshcat

    meshcat = Meshcat()
    station = build_station(meshcat=meshcat)
    state = station.start_episode(Episode(STRUT, ArmDynamicsSample(), 5000.0))
    goal = station.palm_pose(state)
    goal[2, 3] -= 0.02
    result = station.move(state, station.plan_move(state, goal), "PI")
    assert result.success
    assert meshcat.HasPath("/drake/visualizer/puma560/link6")
    assert meshcat.HasPath("/drake/visualizer/strut")

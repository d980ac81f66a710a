"""e4's planner (systems.grab_strut.planner): Paul's straight line, sampled and solved by IK; IK
failure is e4's failure."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from systems.grab_strut.planner import PlannerParameters, plan_straight_line
from systems.grab_strut.puma560 import GripperParameters, Puma560Parameters, palm_pose
from systems.grab_strut.station import Q_HOME

pytestmark = pytest.mark.drake

ARM = Puma560Parameters()
GRIPPER = GripperParameters()
PARAMETERS = PlannerParameters()


def _goal_from_home(translation, rotation_vector):
    start = palm_pose(Q_HOME, ARM, GRIPPER)
    goal = start.copy()
    goal[:3, 3] += translation
    goal[:3, :3] = start[:3, :3] @ Rotation.from_rotvec(rotation_vector).as_matrix()
    return start, goal


def test_planned_path_follows_the_straight_line_and_the_angle_axis_rotation():
    start, goal = _goal_from_home([0.05, -0.15, -0.2], [0.0, 0.0, 0.6])
    plan = plan_straight_line(Q_HOME, goal, ARM, GRIPPER, PARAMETERS)
    assert plan.success, plan.failure
    direction = goal[:3, 3] - start[:3, 3]
    rotation = Rotation.from_matrix(start[:3, :3].T @ goal[:3, :3]).as_rotvec()
    for q, target in zip(plan.joint_samples, plan.palm_samples, strict=True):
        reached = palm_pose(q, ARM, GRIPPER)
        # Each sample is on the segment, solved to the IK tolerance (10 µm, 1e-4 rad).
        offset = reached[:3, 3] - start[:3, 3]
        s = offset @ direction / (direction @ direction)
        assert -1e-9 <= s <= 1 + 1e-9
        assert np.linalg.norm(offset - s * direction) < PARAMETERS.position_tolerance
        turned = Rotation.from_matrix(start[:3, :3].T @ reached[:3, :3]).as_rotvec()
        assert np.linalg.norm(turned - s * rotation) < 2 * PARAMETERS.orientation_tolerance
        np.testing.assert_allclose(
            reached[:3, 3], target[:3, 3], atol=PARAMETERS.position_tolerance
        )
        assert np.all(q >= ARM.q_lower) and np.all(q <= ARM.q_upper)
    # Between samples (≤ 2 cm apart) the joint spline stays within 1 mm of the segment.
    assert plan.path_deviation < 1e-3
    np.testing.assert_allclose(plan.trajectory.value(plan.duration)[:, 0], plan.joint_samples[-1])
    np.testing.assert_allclose(plan.trajectory.EvalDerivative(0.0, 1)[:, 0], 0.0, atol=1e-12)
    assert plan.duration == pytest.approx(np.linalg.norm(direction) / PARAMETERS.mean_speed)


def test_an_unreachable_target_is_an_ik_failure_not_an_exception():
    _, goal = _goal_from_home([1.5, 0.0, 0.0], [0.0, 0.0, 0.0])
    plan = plan_straight_line(Q_HOME, goal, ARM, GRIPPER, PARAMETERS)
    assert not plan.success
    assert "IK did not converge" in plan.failure
    assert plan.trajectory is None


def test_a_line_that_needs_a_joint_beyond_its_limit_fails():
    """Turning the wrist from q5 = -1.6 rad to -1.9 rad crosses joint 5's -100° limit (the flipped
    wrist would need +1.9 rad, beyond +100°): e4 fails; short of the limit it succeeds."""
    start = Q_HOME.copy()
    start[4] = -1.6
    for q5, reachable in ((-1.7, True), (-1.9, False)):
        end = start.copy()
        end[4] = q5
        plan = plan_straight_line(start, palm_pose(end, ARM, GRIPPER), ARM, GRIPPER, PARAMETERS)
        assert plan.success is reachable, plan.failure
        if reachable:
            np.testing.assert_allclose(plan.joint_samples[-1], end, atol=1e-6)
        else:
            assert "joint limits" in plan.failure


def test_a_start_configuration_is_wrapped_into_the_joint_limits():
    from systems.grab_strut.puma560 import QN

    assert QN[2] > ARM.q_upper[2]  # the toolbox's qn has q3 = pi, outside [-225°, 45°]
    goal = palm_pose(QN, ARM, GRIPPER)
    goal[2, 3] -= 0.05
    plan = plan_straight_line(QN, goal, ARM, GRIPPER, PARAMETERS)
    assert plan.success, plan.failure
    assert plan.joint_samples[0][2] == pytest.approx(QN[2] - 2 * np.pi)

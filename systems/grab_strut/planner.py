"""e4: Paul's straight-line Cartesian path, sampled and mapped to joints by inverse kinematics.

The palm P moves on the straight segment from its start to its goal position while its orientation
turns about one fixed axis (angle-axis interpolation of R_start⁻¹·R_goal), both following the same
quintic time scaling s(t) (zero velocity and acceleration at both ends). The path is sampled at
uniform times; each sample is solved by damped least squares on the palm Jacobian, warm-started
from the previous sample, with the joint limits enforced by an active set (a joint that would
leave its range is clamped and removed from the step). The samples are joined by a cubic spline
with zero end velocities.

IK failure is e4's failure: :func:`plan_straight_line` never raises for an unreachable or
discontinuous path; it returns a :class:`PlanResult` with ``success=False`` and the reason.
Kinematics are the DH product of ``systems.grab_strut.puma560`` (equal to the Drake plant's).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.trajectories import PiecewisePolynomial
from scipy.spatial.transform import Rotation

from systems.grab_strut.puma560 import (
    GripperParameters,
    Puma560Parameters,
    palm_jacobian,
    palm_pose,
)


@dataclass(frozen=True)
class PlannerParameters:
    """Sampling, timing and IK settings.

    The duration is the largest of ``min_duration``, length / ``mean_speed`` and
    angle / ``mean_angular_speed`` (s; m/s; rad/s). The path is cut into at least one sample per
    ``sample_spacing`` (m) and per ``angle_spacing`` (rad). A sample is solved when the palm is
    within ``position_tolerance`` (m) and ``orientation_tolerance`` (rad) of it; ``damping`` is
    the DLS damping λ; two consecutive samples may differ by at most ``max_joint_step`` (rad) on
    any joint (more means a branch flip or a singularity).
    """

    mean_speed: float = 0.15
    mean_angular_speed: float = 0.8
    min_duration: float = 0.5
    sample_spacing: float = 0.02
    angle_spacing: float = 0.1
    position_tolerance: float = 1e-5
    orientation_tolerance: float = 1e-4
    damping: float = 1e-3
    max_iterations: int = 100
    max_joint_step: float = 0.3


@dataclass(frozen=True, eq=False)
class PlanResult:
    """A planned straight-line move of the palm, or why it could not be planned.

    ``trajectory`` (6 rows, rad, t in [0, ``duration``] s) and ``joint_samples`` (k × 6) are the
    arm joints; ``palm_samples`` (k × 4 × 4) the Cartesian samples X_WP they solve; ``goal`` the
    goal X_WP. ``path_deviation`` (m) is the largest distance of the spline's palm position from
    the straight segment, checked between every two samples.
    """

    success: bool
    goal: np.ndarray
    failure: str | None = None
    trajectory: PiecewisePolynomial | None = None
    duration: float = 0.0
    sample_times: np.ndarray | None = None
    joint_samples: np.ndarray | None = None
    palm_samples: np.ndarray | None = None
    path_deviation: float = float("nan")


def _rotation_error(R_target: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Rotation vector (world frame, rad) taking R to R_target."""
    return Rotation.from_matrix(R_target @ R.T).as_rotvec()


def wrap_into_limits(q: np.ndarray, arm: Puma560Parameters) -> np.ndarray:
    """Add multiples of 2π to each joint angle to bring it inside its limits where possible."""
    lower, upper = arm.q_lower, arm.q_upper
    wrapped = np.array(q, dtype=float)
    for i in range(len(wrapped)):
        for shift in (0.0, -2 * np.pi, 2 * np.pi):
            if lower[i] <= wrapped[i] + shift <= upper[i]:
                wrapped[i] += shift
                break
    return wrapped


def solve_ik(
    X_target: np.ndarray,
    q_seed: np.ndarray,
    arm: Puma560Parameters,
    gripper: GripperParameters,
    parameters: PlannerParameters,
) -> tuple[np.ndarray, bool]:
    """Damped-least-squares IK of the palm pose ``X_target`` (4×4) within the joint limits.

    Returns (q, converged).
    """
    lower, upper = arm.q_lower, arm.q_upper
    q = np.clip(q_seed, lower, upper)
    damping2 = parameters.damping**2
    for _ in range(parameters.max_iterations):
        X = palm_pose(q, arm, gripper)
        error = np.concatenate(
            [_rotation_error(X_target[:3, :3], X[:3, :3]), X_target[:3, 3] - X[:3, 3]]
        )
        if (
            np.linalg.norm(error[3:]) < parameters.position_tolerance
            and np.linalg.norm(error[:3]) < parameters.orientation_tolerance
        ):
            return q, True
        jacobian = palm_jacobian(q, arm, gripper)
        free = np.ones(6, dtype=bool)
        for _active_set_pass in range(6):
            columns = jacobian[:, free]
            step = np.zeros(6)
            step[free] = columns.T @ np.linalg.solve(
                columns @ columns.T + damping2 * np.eye(6), error
            )
            candidate = q + step
            leaving = free & ((candidate < lower) | (candidate > upper))
            if not leaving.any():
                break
            free &= ~leaving
            if not free.any():
                return q, False
        q = np.clip(candidate, lower, upper)
    return q, False


def _quintic(tau: np.ndarray) -> np.ndarray:
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def _distance_to_segment(points: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    direction = end - start
    length2 = float(direction @ direction)
    if length2 == 0.0:
        return np.linalg.norm(points - start, axis=1)
    s = np.clip((points - start) @ direction / length2, 0.0, 1.0)
    return np.linalg.norm(points - (start + s[:, None] * direction), axis=1)


def plan_straight_line(
    q_start: np.ndarray,
    X_goal: np.ndarray,
    arm: Puma560Parameters,
    gripper: GripperParameters,
    parameters: PlannerParameters = PlannerParameters(),
    duration: float | None = None,
) -> PlanResult:
    """Plan the palm's straight line from its pose at ``q_start`` (rad) to ``X_goal`` (4×4, W).

    ``duration`` (s) overrides the one derived from ``parameters``.
    """
    q_start = wrap_into_limits(np.asarray(q_start, dtype=float), arm)
    if np.any(q_start < arm.q_lower) or np.any(q_start > arm.q_upper):
        return PlanResult(False, X_goal, failure="start configuration outside the joint limits")
    X_start = palm_pose(q_start, arm, gripper)
    p_start, p_goal = X_start[:3, 3], X_goal[:3, 3]
    rotation = Rotation.from_matrix(X_start[:3, :3].T @ X_goal[:3, :3]).as_rotvec()
    length = float(np.linalg.norm(p_goal - p_start))
    angle = float(np.linalg.norm(rotation))
    if duration is None:
        duration = max(
            parameters.min_duration,
            length / parameters.mean_speed,
            angle / parameters.mean_angular_speed,
        )
    count = 1 + max(
        2,
        int(np.ceil(length / parameters.sample_spacing)),
        int(np.ceil(angle / parameters.angle_spacing)),
    )
    times = np.linspace(0.0, duration, count)
    progress = _quintic(times / duration)
    palm_samples = np.empty((count, 4, 4))
    joint_samples = np.empty((count, 6))
    q = q_start
    for k, s in enumerate(progress):
        X = np.eye(4)
        X[:3, :3] = X_start[:3, :3] @ Rotation.from_rotvec(s * rotation).as_matrix()
        X[:3, 3] = p_start + s * (p_goal - p_start)
        q_next, converged = solve_ik(X, q, arm, gripper, parameters)
        if not converged:
            return PlanResult(
                False,
                X_goal,
                failure=f"IK did not converge at sample {k} of {count} (target unreachable "
                f"within the joint limits), palm target {np.round(X[:3, 3], 4).tolist()} m",
            )
        if k > 0 and np.max(np.abs(q_next - q)) > parameters.max_joint_step:
            return PlanResult(
                False,
                X_goal,
                failure=f"joint jump of {np.max(np.abs(q_next - q)):.3f} rad at sample {k} "
                "(singularity or configuration flip)",
            )
        palm_samples[k], joint_samples[k], q = X, q_next, q_next
    trajectory = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
        times, joint_samples.T, np.zeros(6), np.zeros(6)
    )
    midpoints = 0.5 * (times[:-1] + times[1:])
    palm_midpoints = np.array(
        [palm_pose(trajectory.value(t)[:, 0], arm, gripper)[:3, 3] for t in midpoints]
    )
    deviation = float(np.max(_distance_to_segment(palm_midpoints, p_start, p_goal)))
    return PlanResult(
        success=True,
        goal=X_goal,
        trajectory=trajectory,
        duration=duration,
        sample_times=times,
        joint_samples=joint_samples,
        palm_samples=palm_samples,
        path_deviation=deviation,
    )

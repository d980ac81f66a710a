"""Model-based reliability of the grasps: e2 (PAC admittances MSD1..MSD4), e5 (PI position grasp).

The spec (``GraspParameters``): |mean contact force along the approach axis over the last
``measure_time`` of the window - F_des| < eps2. The model predicts that force error from three
random inputs of an episode and integrates over their laws by a seeded Monte Carlo *of the model*
(vectorised numpy, no Drake):

- the contact stiffness k, uniform in ``station.contact.stiffness_range``;
- the gripper mass factor s, uniform in [1 - r, 1 + r] (``randomness.manipulator.gripper_mass``):
  the wrist sensor subtracts the nominal weight, so it reads F_meas = F + b with the bias
  b = -(s - 1) m_grip g (a heavier gripper pulls the sensor down);
- the offset d of the palm from the true strut axis across the axis (horizontal, m): the pose
  error's component along n = (-sin yaw, cos yaw). Prior: N(0, sigma_xy^2). Stereo (M0/M1): the
  x-y block of :func:`analysis.stereo_reliability.pose_error_covariance` projected on n, a mixture
  over seeded strut poses of the placement.

Geometry (crest): the pad is a sphere of radius R on the palm; the strut a cylinder of radius r.
With the pad centre at height h above the strut axis and offset d across it, the penetration is
(r + R) - sqrt(h^2 + d^2) and the normal tilts by theta, sin theta = d / (r + R). The contact point
is lower than the crest by (r + R) - sqrt((r + R)^2 - d^2) (the brief's r - sqrt(r^2 - d^2) with
the pad's radius added, as ``systems.contact`` implements it), and the force along the approach
axis is the normal force times h / sqrt(h^2 + d^2).

Steady state (exact geometry, joint PI at its reference):

- e5 (PI): the palm reference is delta_nom = F_des / k_nom below the estimated crest, so
  F = phi(delta_nom), phi(p) = k [(r+R) - rho(p)]^+ (r+R-p) / rho(p), rho = sqrt((r+R-p)^2 + d^2);
  at d = 0 the error is F_des (k / k_nom - 1);
- e2 (PAC): M x'' + B x' + K x = F + b - F_des with the palm at delta_nom - x, so the equilibrium
  solves phi(delta_nom - x) + b - F_des = K x (bisection, phi decreasing in x); at d = 0 the error
  is (K (k delta_nom - F_des) - k b) / (K + k) (``PositionAccommodationController``'s formula).

In-window transient: the joint PI's integral is the slow mode (the arm deflects under the contact
load through Kp, the integral removes it). A reduced linear model — six decoupled joints
m_i y'' + Kd y' + Kp y + Ki int y = -a_i F (m_i the gains' nominal joint inertias, a = J_v^T u the
palm Jacobian at the nominal grasp configuration projected on the approach axis u), the contact
F = k_eff p + c p' (k_eff = k cos^2 theta the vertical stiffness off the crest, c the pad damping)
engaged from the end of the approach as a step of the reference, and the admittance for e2 —
gives the window-mean force and its steady state; their difference (linear in delta, b, F_des for
a given k) is added to the exact steady state. It is tabulated on a grid of k and interpolated.

Numbers: ``point`` = P(|error| < eps2) over the three laws; ``bound`` = the reliability at the
worst stiffness of the interval (min over a grid of k, the other two laws integrated): the answer
if k were adversarial instead of uniform. No cvxpy bound: the error is a monotone function of k
(for fixed d, b) and the other two inputs are integrated exactly enough by sampling; a moment bound
would be vacuous at these reliabilities (R < 0.9).

Left out (say so in the table): the approach phase itself (contact starts earlier than the end of
the approach, and for the PAC the admittance advances in free space at up to F_des / B), the arm's
inertial coupling and joint friction, the lateral force of the tilted normal (it deflects the arm
sideways, moving d), the PI tracker's residual move error (< 0.15 mm) and the yaw error (the pad
is a sphere at the estimated centre: the yaw only turns the fingers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from scipy.linalg import expm

from analysis.agreement import ModelPrediction
from analysis.stereo_reliability import pose_error_covariance
from systems.controllers import MSD_ADMITTANCES
from systems.planner import plan_straight_line
from systems.puma560 import palm_jacobian, palm_pose
from systems.scenario import GrabStrutScenario
from systems.scene import StrutPose, sample_strut_pose
from systems.station import GRASP_ALGORITHMS, Q_HOME, grasp_palm_pose, offset_along_approach

GRAVITY = 9.81
JOINT_INERTIAS = (4.0, 5.0, 1.2, 0.2, 0.2, 0.2)
"""Nominal joint inertias (kg m^2, with the reflected rotor inertia) the PI gains were placed for
(``JointPDGains``): the reduced transient model's joint masses."""
POSE_SOURCES = ("prior", "M0", "M1")


# --------------------------------------------------------------------------- closed forms


def contact_distance(scenario: GrabStrutScenario) -> float:
    """r + R (m): strut radius plus pad radius."""
    scene = scenario.station.scene
    return scene.strut.radius + scene.gripper.pad_radius


def crest_drop(offset: np.ndarray | float, distance: float) -> np.ndarray:
    """How much lower (m) the contact is than the crest for an offset ``offset`` across the axis:
    distance - sqrt(distance^2 - d^2) (distance = r + R)."""
    offset = np.minimum(np.abs(np.asarray(offset, dtype=float)), distance)
    return distance - np.sqrt(distance**2 - offset**2)


def vertical_force(
    penetration: np.ndarray, offset: np.ndarray, stiffness: np.ndarray, distance: float
) -> np.ndarray:
    """phi(p): the contact force along the approach axis (N) with the pad centre ``penetration``
    (m) below the crest height and ``offset`` (m) across the axis (static, no damping)."""
    height = distance - np.asarray(penetration, dtype=float)
    rho = np.sqrt(height**2 + np.asarray(offset, dtype=float) ** 2)
    normal = stiffness * np.maximum(distance - rho, 0.0)
    return normal * height / rho


def pi_steady_error(k, offset, scenario: GrabStrutScenario) -> np.ndarray:
    """e5's steady-state force error (N): F(delta_nom) - F_des."""
    grasp = scenario.grasp
    delta = grasp.desired_force / scenario.station.contact.nominal_stiffness
    return vertical_force(delta, offset, k, contact_distance(scenario)) - grasp.desired_force


def pac_steady_error(
    stiffness_K: float, k, offset, bias, scenario: GrabStrutScenario, iterations: int = 60
) -> np.ndarray:
    """e2's steady-state force error (N): solve phi(delta_nom - x) + b - F_des = K x for x."""
    grasp = scenario.grasp
    f_des = grasp.desired_force
    delta = f_des / scenario.station.contact.nominal_stiffness
    distance = contact_distance(scenario)
    k, offset, bias = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (k, offset, bias)))
    # x in [delta - (r+R)/2, delta + (r+R)/2]: penetration below half the contact distance,
    # where phi is decreasing in x (beyond, the pad's centre would pass the axis' height)
    low = np.full(k.shape, delta - 0.5 * distance)
    high = np.full(k.shape, delta + 0.5 * distance)
    for _ in range(iterations):
        mid = 0.5 * (low + high)
        residual = (
            vertical_force(delta - mid, offset, k, distance) + bias - f_des - stiffness_K * mid
        )
        positive = residual > 0.0
        low = np.where(positive, mid, low)
        high = np.where(positive, high, mid)
    x = 0.5 * (low + high)
    return vertical_force(delta - x, offset, k, distance) - f_des


def pac_linear_steady_error(stiffness_K: float, k, bias, scenario: GrabStrutScenario, drop=0.0):
    """(K (k delta - F_des) - k b) / (K + k) with delta = delta_nom - drop (N), the crest-free
    linear steady state of the PAC (``PositionAccommodationController``)."""
    f_des = scenario.grasp.desired_force
    delta = f_des / scenario.station.contact.nominal_stiffness - drop
    return (stiffness_K * (k * delta - f_des) - k * bias) / (stiffness_K + k)


# --------------------------------------------------------------------------- transient model


def grasp_configuration(scenario: GrabStrutScenario) -> np.ndarray:
    """Arm joints (rad) at the grasp pose over the nominal strut (centre of the placement)."""
    scene, placement = scenario.station.scene, scenario.randomness.placement
    cx, cy = scene.table.top_center
    nominal = StrutPose(
        x=cx + sum(placement.x_range) / 2,
        y=cy + sum(placement.y_range) / 2,
        z=scene.table.top_height + scene.strut.radius,
        yaw=sum(placement.yaw_range) / 2,
    )
    home = palm_pose(Q_HOME, scene.arm, scene.gripper)
    goal = grasp_palm_pose(nominal, scene, home)
    pregrasp = offset_along_approach(goal, -scenario.pregrasp_height)
    planner = scenario.station.planner
    first = plan_straight_line(Q_HOME, pregrasp, scene.arm, scene.gripper, planner)
    if not first.success:
        raise RuntimeError(f"no plan to the nominal pre-grasp pose: {first.failure}")
    q_pre = first.trajectory.value(first.trajectory.end_time())[:, 0]
    second = plan_straight_line(q_pre, goal, scene.arm, scene.gripper, planner)
    if not second.success:
        raise RuntimeError(f"no plan to the nominal grasp pose: {second.failure}")
    return second.trajectory.value(second.trajectory.end_time())[:, 0]


@dataclass(frozen=True)
class LinearGraspModel:
    """The reduced linear model's data: a = J_v^T u (m/rad) and the joint gains."""

    lever: np.ndarray
    inertia: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    ki: np.ndarray


@lru_cache(maxsize=4)
def _linear_model_cached(scenario: GrabStrutScenario) -> LinearGraspModel:
    scene = scenario.station.scene
    q = grasp_configuration(scenario)
    jacobian = palm_jacobian(q, scene.arm, scene.gripper)[3:]
    axis = np.array([0.0, 0.0, -1.0])
    gains = scenario.station.pi_gains
    return LinearGraspModel(
        lever=jacobian.T @ axis,
        inertia=np.array(JOINT_INERTIAS),
        kp=np.array(gains.kp[:6]),
        kd=np.array(gains.kd[:6]),
        ki=np.array(gains.ki[:6]),
    )


def linear_model(scenario: GrabStrutScenario) -> LinearGraspModel:
    return _linear_model_cached(scenario)


def window_gains(
    algorithm: str, k: float, scenario: GrabStrutScenario, samples: int = 51
) -> np.ndarray:
    """The window-mean minus the steady state of the linear model's force, per unit input:
    (dF/d delta (N/m), dF/d b, dF/d F_des) — the in-window transient residual, linear in them.

    States: per joint [y, y', z] (z = int y), then for e2 the admittance [x, x']. Inputs enter
    as a step at the end of the approach from rest (y = z = x = 0): the reference penetration
    delta (e5) or delta_nom - x (e2), the bias b and F_des in the admittance.
    """
    model = linear_model(scenario)
    grasp = scenario.grasp
    c = scenario.station.contact.damping
    n = 6
    pac = algorithm != "PI"
    size = 3 * n + (2 if pac else 0)
    A = np.zeros((size, size))
    Bu = np.zeros((size, 3))  # inputs: delta, b, F_des
    lever = model.lever
    # penetration p = delta_ref + a.y (the joint deviation moves the palm along u), delta_ref =
    # delta - x (e2); F = k p + c p'. Row vectors of p and p' in the state:
    p_state = np.zeros(size)
    pdot_state = np.zeros(size)
    for i in range(n):
        p_state[3 * i] = lever[i]
        pdot_state[3 * i + 1] = lever[i]
    if pac:
        p_state[3 * n] = -1.0
        pdot_state[3 * n + 1] = -1.0
    force_state = k * p_state + c * pdot_state
    force_input = np.array([k, 0.0, 0.0])
    for i in range(n):
        y, v, z = 3 * i, 3 * i + 1, 3 * i + 2
        m = model.inertia[i]
        A[y, v] = 1.0
        A[z, y] = 1.0
        A[v, y] -= model.kp[i] / m
        A[v, v] -= model.kd[i] / m
        A[v, z] -= model.ki[i] / m
        A[v] -= lever[i] * force_state / m
        Bu[v] -= lever[i] * force_input / m
    if pac:
        adm = MSD_ADMITTANCES[algorithm]
        x, xd = 3 * n, 3 * n + 1
        A[x, xd] = 1.0
        A[xd] += force_state / adm.mass
        A[xd, x] -= adm.stiffness / adm.mass
        A[xd, xd] -= adm.damping / adm.mass
        Bu[xd] += (force_input + np.array([0.0, 1.0, -1.0])) / adm.mass
    # Step response: s(t) = A^-1 (e^{At} - I) Bu; F = force_state s + force_input.
    start = grasp.hold_time - grasp.measure_time
    times = np.linspace(start, grasp.hold_time, samples)
    A_inv_B = np.linalg.solve(A, Bu)
    step = expm(A * (times[1] - times[0]))
    state = expm(A * start)
    forces = []
    for _ in times:
        forces.append(force_state @ (state @ A_inv_B - A_inv_B) + force_input)
        state = step @ state
    forces = np.array(forces)
    weights = np.ones(samples)
    weights[[0, -1]] = 0.5
    mean = weights @ forces / weights.sum()
    steady = force_state @ (-A_inv_B) + force_input
    return mean - steady


@lru_cache(maxsize=64)
def _gain_table(algorithm: str, scenario: GrabStrutScenario, points: int = 9):
    low, high = scenario.station.contact.stiffness_range
    grid = np.linspace(0.5 * low, high, points)  # k cos^2 theta can fall below the interval
    return grid, np.array([window_gains(algorithm, k, scenario) for k in grid])


def transient_residual(algorithm, k_eff, delta, bias, scenario: GrabStrutScenario) -> np.ndarray:
    """Window-mean minus steady-state force (N) of the linear model, interpolated in k."""
    grid, table = _gain_table(algorithm, scenario)
    gains = [np.interp(k_eff, grid, table[:, j]) for j in range(3)]
    return gains[0] * delta + gains[1] * bias + gains[2] * scenario.grasp.desired_force


def force_error(algorithm, k, offset, bias, scenario: GrabStrutScenario, transient=True):
    """The model's window-mean force error (N) per sample of (k, d, b) (arrays broadcast)."""
    k, offset, bias = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (k, offset, bias)))
    distance = contact_distance(scenario)
    if algorithm == "PI":
        error = pi_steady_error(k, offset, scenario)
    elif algorithm in MSD_ADMITTANCES:
        error = pac_steady_error(MSD_ADMITTANCES[algorithm].stiffness, k, offset, bias, scenario)
    else:
        raise ValueError(f"unknown grasp {algorithm!r}; expected one of {GRASP_ALGORITHMS}")
    if transient:
        cos_sq = 1.0 - np.minimum(offset / distance, 1.0) ** 2
        delta = scenario.grasp.desired_force / scenario.station.contact.nominal_stiffness
        delta_eff = delta - crest_drop(offset, distance)
        error = error + transient_residual(algorithm, k * cos_sq, delta_eff, bias, scenario)
    return error


# --------------------------------------------------------------------------- input laws


def offset_sigmas(
    pose_source: str, lights: int, scenario: GrabStrutScenario, poses: int = 12, seed: int = 0
) -> np.ndarray:
    """Standard deviations (m) of the cross-axis offset d: one (prior) or one per seeded strut
    pose (stereo, the mixture's components)."""
    if pose_source == "prior":
        return np.array([scenario.prior.sigma_xy])
    if pose_source not in ("M0", "M1"):
        raise ValueError(f"pose source must be one of {POSE_SOURCES}, got {pose_source!r}")
    rng = np.random.default_rng(seed)
    frames = scenario.stereo.frames(pose_source)
    sigmas = []
    for _ in range(poses):
        pose = sample_strut_pose(rng, scenario.station.scene, scenario.randomness.placement)
        X_WS = RigidTransform(RotationMatrix.MakeZRotation(pose.yaw), [pose.x, pose.y, pose.z])
        covariance = pose_error_covariance(scenario.stereo, lights, frames, X_WS)[:2, :2] * 1e-6
        normal = np.array([-math.sin(pose.yaw), math.cos(pose.yaw)])
        sigmas.append(math.sqrt(normal @ covariance @ normal))
    return np.array(sigmas)


def sample_inputs(
    pose_source: str, lights: int, scenario: GrabStrutScenario, samples: int, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Seeded draws of (k, d, b) from their laws (module docstring)."""
    rng = np.random.default_rng(seed)
    k = rng.uniform(*scenario.station.contact.stiffness_range, size=samples)
    sigmas = offset_sigmas(pose_source, lights, scenario)
    offset = rng.normal(size=samples) * sigmas[rng.integers(len(sigmas), size=samples)]
    bias = gripper_bias(rng.uniform(-1.0, 1.0, size=samples), scenario)
    return k, offset, bias


def gripper_bias(unit: np.ndarray, scenario: GrabStrutScenario) -> np.ndarray:
    """b = -(s - 1) m g (N) for s = 1 + r * unit, unit in [-1, 1]."""
    mass = scenario.station.scene.gripper.subtree_mass
    return -scenario.randomness.manipulator.gripper_mass * np.asarray(unit) * mass * GRAVITY


# --------------------------------------------------------------------------- reliability


@dataclass(frozen=True)
class GraspReliability:
    """P(|error| < eps2) over the laws (``point``), at the worst k (``worst``, ``worst_k``), and
    the model's mean force error (N)."""

    point: float
    worst: float
    worst_k: float
    mean_error: float


def grasp_reliability(
    algorithm: str,
    pose_source: str,
    lights: int,
    scenario: GrabStrutScenario | None = None,
    samples: int = 40000,
    seed: int = 0,
    stiffness_points: int = 9,
    transient: bool = True,
) -> GraspReliability:
    scenario = scenario or GrabStrutScenario()
    eps2 = scenario.grasp.eps2
    k, offset, bias = sample_inputs(pose_source, lights, scenario, samples, seed)
    error = force_error(algorithm, k, offset, bias, scenario, transient)
    point = float(np.mean(np.abs(error) < eps2))
    worst, worst_k = 1.0, math.nan
    sub = slice(0, max(samples // 4, 1000))
    for k_grid in np.linspace(*scenario.station.contact.stiffness_range, stiffness_points):
        fixed = force_error(algorithm, k_grid, offset[sub], bias[sub], scenario, transient)
        value = float(np.mean(np.abs(fixed) < eps2))
        if value < worst:
            worst, worst_k = value, float(k_grid)
    return GraspReliability(point, worst, worst_k, float(np.mean(error)))


def model_prediction(
    event: str,
    algorithm: str,
    lights: int,
    scenario: GrabStrutScenario | None = None,
    pose_source: str = "prior",
    samples: int = 40000,
    seed: int = 0,
) -> ModelPrediction:
    """The agreement table's model row for a grasp (e2 MSD1..4, e5 PI) after ``pose_source``."""
    if event == "e2" and algorithm not in MSD_ADMITTANCES or event == "e5" and algorithm != "PI":
        raise ValueError(f"this model covers e2 MSD1..MSD4 and e5 PI, not {event} {algorithm}")
    if event not in ("e2", "e5"):
        raise ValueError(f"this model covers e2 and e5, not {event}")
    if lights not in (0, 1):
        raise ValueError(f"lights state must be 0 or 1, got {lights}")
    result = grasp_reliability(algorithm, pose_source, lights, scenario, samples, seed)
    return ModelPrediction(
        point=float(np.clip(result.point, 0.0, 1.0)),
        bound=float(np.clip(min(result.worst, result.point), 0.0, 1.0)),
        method=(
            f"steady-state force error with crest geometry + reduced linear joint-PI transient, "
            f"seeded model Monte Carlo ({samples}) over k, gripper mass and the {pose_source} "
            "offset; bound: reliability at the worst k of the interval"
        ),
        note=(
            f"model mean force error {result.mean_error:+.2f} N; worst k {result.worst_k:.0f} N/m; "
            "left out: the approach phase (contact before the approach ends, PAC free-space "
            "advance), inertial coupling and friction, the tilted normal's lateral deflection"
        ),
    )

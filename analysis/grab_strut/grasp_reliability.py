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
  x-y block of :func:`analysis.grab_strut.stereo_reliability.pose_error_covariance` projected on n,
  a mixture over seeded strut poses of the placement.

Geometry (crest): the pad is a sphere of radius R on the palm; the strut a cylinder of radius r.
With the pad centre at height h above the strut axis and offset d across it, the penetration is
(r + R) - sqrt(h^2 + d^2) and the normal tilts by theta, sin theta = d / (r + R). The contact point
is lower than the crest by (r + R) - sqrt((r + R)^2 - d^2) (the brief's r - sqrt(r^2 - d^2) with
the pad's radius added, as ``systems.grab_strut.contact`` implements it), and the force along the
approach axis is the normal force times h / sqrt(h^2 + d^2).

Steady state (exact geometry, joint PI at its reference):

- e5 (PI): the palm reference is delta_nom = F_des / k_nom below the estimated crest, so
  F = phi(delta_nom), phi(p) = k [(r+R) - rho(p)]^+ (r+R-p) / rho(p), rho = sqrt((r+R-p)^2 + d^2);
  at d = 0 the error is F_des (k / k_nom - 1);
- e2 (PAC): M x'' + B x' + K x = F + b - F_des with the palm at delta_nom - x, so the equilibrium
  solves phi(delta_nom - x) + b - F_des = K x (bisection, phi decreasing in x); at d = 0 the error
  is (K (k delta_nom - F_des) - k b) / (K + k) (``PositionAccommodationController``'s formula).

In-window transient, e5: the joint PI's integral is the slow mode (the arm deflects under the
contact load through Kp, the integral removes it). A reduced linear model — six decoupled joints
m_i y'' + Kd y' + Kp y + Ki int y = -a_i F (m_i the gains' nominal joint inertias, a = J_v^T u the
palm Jacobian at the nominal grasp configuration projected on the approach axis u), the contact
F = k_eff p + c p' (k_eff = k cos^2 theta the vertical stiffness off the crest, c the pad damping)
engaged from the end of the approach as a step of the reference — gives the window-mean force and
its steady state; their difference (linear in delta, b, F_des for a given k) is added to the exact
steady state. It is tabulated on a grid of k and interpolated.

Approach model, e2 (see the section's comment): the admittance advances in free space from the
start of the window, so the PAC meets the strut during the approach, with an impact whose
tilted normal pushes the arm sideways — offsets of 8-10 mm slide off the flank (MSD1). A reduced
nonlinear model (the arm linearised at the grasp configuration with its mass matrix, friction and
gravity stiffness, the PI, the admittance with the wrist sensor's inertial term, the exact
pad-cylinder contact in the plane across the axis, the planned quintic approach) is integrated
from the pre-grasp pose; its window-mean error minus the exact steady state is tabulated over
signed d, b, k at a few strut poses and added to the exact steady state.

Numbers: ``point`` = P(|error| < eps2) over the three laws (and, for e2, a uniform mixture over
the table's strut poses); ``bound`` = :func:`certified_grasp_bound`, the exact probability of a
union of input cells certified inside the success set (a lower bound on the model's reliability,
the success set being no convex set: two bands |error| < eps2 in (k, b, d)); the reliability at
the worst stiffness of the interval (and, for e2, the worst table pose), the answer if k and the
arm were adversarial instead of random, is stated in the note. No moment bound: it would be
vacuous at these reliabilities (R < 0.9).

Left out (say so in the table): e5's approach phase and lateral deflection (the linear transient
starts the contact at the end of the approach), the arm's nonlinearity and its link-mass and
friction draws, the PI tracker's residual move error (< 0.15 mm) and the yaw error (the pad is a
sphere at the estimated centre: the yaw only turns the fingers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from scipy import stats
from scipy.linalg import expm

from analysis.agreement import ModelPrediction
from analysis.grab_strut.stereo_reliability import pose_error_covariance
from systems.grab_strut.controllers import MSD_ADMITTANCES
from systems.grab_strut.planner import plan_straight_line
from systems.grab_strut.primitive_specs import GRASP_EVENTS, POSE_SOURCES, STEREO
from systems.grab_strut.puma560 import palm_jacobian, palm_pose
from systems.grab_strut.scenario import GrabStrutScenario
from systems.grab_strut.scene import StrutPose, sample_strut_pose
from systems.grab_strut.station import (
    GRASP_ALGORITHMS,
    Q_HOME,
    grasp_palm_pose,
    offset_along_approach,
)

GRAVITY = 9.81
JOINT_INERTIAS = (4.0, 5.0, 1.2, 0.2, 0.2, 0.2)
"""Nominal joint inertias (kg m^2, with the reflected rotor inertia) the PI gains were placed for
(``JointPDGains``): the reduced transient model's joint masses."""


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


def nominal_strut_pose(scenario: GrabStrutScenario) -> StrutPose:
    """The centre of the placement, at the middle of the yaw range."""
    scene, placement = scenario.station.scene, scenario.randomness.placement
    cx, cy = scene.table.top_center
    return StrutPose(
        x=cx + sum(placement.x_range) / 2,
        y=cy + sum(placement.y_range) / 2,
        z=scene.table.top_height + scene.strut.radius,
        yaw=sum(placement.yaw_range) / 2,
    )


def grasp_configuration(scenario: GrabStrutScenario, pose: StrutPose | None = None) -> np.ndarray:
    """Arm joints (rad) at the grasp pose over ``pose`` (default: the nominal strut, centre of
    the placement), reached as a trial does: home -> pre-grasp -> grasp pose."""
    scene = scenario.station.scene
    nominal = pose if pose is not None else nominal_strut_pose(scenario)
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


def force_error(
    algorithm, k, offset, bias, scenario: GrabStrutScenario, transient=True, pose_index=0
):
    """The model's window-mean force error (N) per sample of (k, d, b) (arrays broadcast).

    e5: exact steady state + the linear joint-PI transient. e2: exact steady state + the
    approach model's residual at the table's pose ``pose_index`` (0: the nominal strut pose);
    ``transient=False``: the steady state alone.
    """
    k, offset, bias = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (k, offset, bias)))
    distance = contact_distance(scenario)
    if algorithm == "PI":
        error = pi_steady_error(k, offset, scenario)
    elif algorithm in MSD_ADMITTANCES:
        error = pac_steady_error(MSD_ADMITTANCES[algorithm].stiffness, k, offset, bias, scenario)
        if transient:
            return error + approach_residual(algorithm, k, offset, bias, scenario, pose_index)
        return error
    else:
        raise ValueError(f"unknown grasp {algorithm!r}; expected one of {GRASP_ALGORITHMS}")
    if transient:
        cos_sq = 1.0 - np.minimum(offset / distance, 1.0) ** 2
        delta = scenario.grasp.desired_force / scenario.station.contact.nominal_stiffness
        delta_eff = delta - crest_drop(offset, distance)
        error = error + transient_residual(algorithm, k * cos_sq, delta_eff, bias, scenario)
    return error


# --------------------------------------------------------------------------- approach model (e2)
#
# Why (measured against Drake, MSD1 after the prior, the report's 600 trials of seed 0): the
# admittance runs from the start of the grasp window, so in free space it advances the palm by
# -F_des / K (1 - exp(-K t / B)) — 24 mm by t = 0.5 s for MSD1 (K = 250), 8 mm for MSD2, 2 mm for
# MSD4. The pad therefore meets the strut about 0.5 s before the approach ends, at ~8 cm/s, and
# the nominal path still descends ~20 mm: the impact overshoots (15-20 N) while the tilted
# normal's lateral force F tan(theta) pushes the arm sideways through the PI's compliance. An
# offset of 8-10 mm grows to ~15 mm during the impact and the pad slides down the flank (zero
# force in the window: 38 of the 600 trials, all |d| > 7.8 mm); smaller offsets leave a force
# deficit still settling in the window, worse for one sign of d (-0.25 N at d = -6..-8 mm). The
# steady state + linear transient above sees none of it (it starts the contact at the end of
# the approach, on the crest).
#
# Model (no constant fitted to Drake; every number is the scenario's): the arm linearised at the
# grasp configuration over the (estimated) strut — joint deviations e from the reference,
#   M e'' = -M q_ref'' - D q_ref' - (D + Kd) e' - (Kp + G) e + Ki w + J_C^T f,   w' = -e,
# M the mass matrix (rotor inertias included), D the joints' viscous friction, G the gravity
# stiffness (nominal link masses and friction), J_C the pad centre's Jacobian, w the PI
# integral's deviation from the holding torque; the reference is the planned straight line
# (quintic time scaling from the pre-grasp pose, ``pregrasp_height`` + delta_nom in
# ``approach_time``) shifted by the admittance exactly along the approach axis, q_ref =
# q_nom - x J^-1 [0; u]; the admittance M_a x'' + B x' + K x = F_meas - F_des with the wrist
# sensor's reading F_meas = f_z + b - m_grip a_z (the tool subtree's inertial force included);
# the contact is the exact pad-cylinder spring-damper (``systems.grab_strut.contact``) in the plane
# across the strut's axis: pad centre (d + n.J_C e, h_nom(t) + x + z.J_C e) from the axis.
# Integrated by RK4 (2 ms) from rest at the pre-grasp pose. Left out: the arm's nonlinearity (second
# order in the 2-4 cm admittance shift), link-mass/friction draws, the e1 move's residual, the
# fingers. Checked on the same 600 Drake trials: 330 successes predicted for 332 measured, 19 trials
# classified differently (8 within 0.05 N of eps2), every Drake slide-off predicted.
#
# Use: the residual (this model's window-mean error minus the exact steady state) is tabulated on
# a grid of signed d, b and k at APPROACH_POSES strut poses (the nominal one and seeded draws
# of the placement) and interpolated; e2's error = exact steady state + residual.

APPROACH_POSES = 8
"""Strut poses of the approach model's table: the nominal pose then seeded placement draws (the
lateral compliance, hence the slide-off offset, depends on the arm's configuration)."""
APPROACH_OFFSETS = np.linspace(-0.016, 0.016, 33)
"""Signed offsets d (m) of the table (1 mm steps; 0.5 mm steps move MSD1's reliability after the
prior by 0.002); beyond, the edge value is used."""
APPROACH_STEP = 2e-3
"""RK4 step (s) of the approach model (against 1 ms the errors differ by at most 2e-3 N, 1e-4 N
for 95% of the table)."""


@dataclass(frozen=True)
class ApproachArm:
    """The linearised arm at one grasp configuration (``approach_arm``)."""

    mass: np.ndarray  # M (6, 6)
    stiffness: np.ndarray  # Kp + G (6, 6)
    damping: np.ndarray  # D (6,), joint viscous friction
    lateral: np.ndarray  # n.J_C (6,): pad centre across the axis per joint deviation
    vertical: np.ndarray  # z.J_C (6,)
    palm_vertical: np.ndarray  # z.J_v (6,): the palm's (tool subtree's) vertical motion
    shift: np.ndarray  # J^-1 [0; u] (6,): the joint motion per metre along the approach axis


def _pad_centre(q: np.ndarray, scenario: GrabStrutScenario) -> np.ndarray:
    scene = scenario.station.scene
    X = palm_pose(q, scene.arm, scene.gripper)
    return X[:3, 3] - scene.gripper.pad_radius * X[:3, 2]


def approach_arm(scenario: GrabStrutScenario, pose: StrutPose) -> ApproachArm:
    """M, Kp + G, D and the Jacobians at the grasp configuration over ``pose``."""
    from analysis.grab_strut.arm_reliability import ArmModel
    from systems.grab_strut.puma560 import ArmDynamicsSample

    scene = scenario.station.scene
    q = grasp_configuration(scenario, pose)
    arm, nominal = ArmModel(scenario), ArmDynamicsSample()
    step = 1e-6
    pad_jacobian = np.column_stack(
        [
            (_pad_centre(q + step * unit, scenario) - _pad_centre(q - step * unit, scenario))
            / (2 * step)
            for unit in np.eye(6)
        ]
    )
    jacobian = palm_jacobian(q, scene.arm, scene.gripper)
    normal = np.array([-math.sin(pose.yaw), math.cos(pose.yaw), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    return ApproachArm(
        mass=arm.mass_matrix(q, nominal),
        stiffness=np.diag(scenario.station.pi_gains.kp[:6]) + arm.gravity_stiffness(q, nominal),
        damping=arm.joint_damping(nominal),
        lateral=normal @ pad_jacobian,
        vertical=up @ pad_jacobian,
        palm_vertical=up @ jacobian[3:],
        shift=np.linalg.solve(jacobian, np.concatenate([np.zeros(3), -up])),
    )


def approach_poses(scenario: GrabStrutScenario, count: int = APPROACH_POSES) -> list[StrutPose]:
    rng = np.random.default_rng(0)
    draws = [
        sample_strut_pose(rng, scenario.station.scene, scenario.randomness.placement)
        for _ in range(count - 1)
    ]
    return [nominal_strut_pose(scenario), *draws]


def quintic(t: float, duration: float) -> tuple[float, float, float]:
    """s, s', s'' of the planner's quintic time scaling 10 tau^3 - 15 tau^4 + 6 tau^5."""
    if t >= duration:
        return 1.0, 0.0, 0.0
    tau = max(t, 0.0) / duration
    return (
        tau**3 * (10 - 15 * tau + 6 * tau**2),
        30 * tau**2 * (1 - tau) ** 2 / duration,
        60 * tau * (1 - tau) * (1 - 2 * tau) / duration**2,
    )


def _approach_operators(
    arm: ApproachArm, algorithm: str, scenario: GrabStrutScenario
) -> tuple[np.ndarray, np.ndarray]:
    """The approach model's right-hand side at one arm configuration, as two matrices.

    The state is ``[e, e', w, x, x']`` (20: joint deviation, its rate and integral, the
    admittance's offset and rate); everything but the contact force is linear in it. ``observe``
    (4, 20) gives the pad centre's lateral and vertical position and rate less their known parts
    (``offset``; the descent ``h(t)``, ``-travel s'``); ``drive`` (20, 25) gives the state's
    derivative from ``[state, s'', s', f_across, f_up, b - F_des]``. The accelerations
    ``[e''; x'']`` solve ``M e'' - M shift x'' = r_arm`` (the reference ``q_ref'' = q_nom'' -
    shift x''``) and ``(M_a + m) x'' + m z.J_v e'' = r_adm`` (``a_z = h'' + x'' + z.J_v e''``);
    ``x'' = 0`` for e5.
    """
    gains = scenario.station.pi_gains
    kd, ki = np.array(gains.kd[:6]), np.array(gains.ki[:6])
    travel = scenario.pregrasp_height + (
        scenario.grasp.desired_force / scenario.station.contact.nominal_stiffness
    )
    subtree = scenario.station.scene.gripper.subtree_mass
    pac = algorithm in MSD_ADMITTANCES
    system = np.zeros((7, 7))
    system[:6, :6] = arm.mass
    system[6, 6] = 1.0
    rhs = np.zeros((7, 25))  # [r_arm; r_adm] from [state, s'', s', f_across, f_up, b - F_des]
    rhs[:6, 0:6] = -arm.stiffness
    rhs[:6, 6:12] = -np.diag(arm.damping + kd)
    rhs[:6, 12:18] = np.diag(ki)
    rhs[:6, 19] = arm.damping * arm.shift
    rhs[:6, 20] = -(arm.mass @ arm.shift) * travel
    rhs[:6, 21] = -arm.damping * arm.shift * travel
    rhs[:6, 22] = arm.lateral
    rhs[:6, 23] = arm.vertical
    if pac:
        adm = MSD_ADMITTANCES[algorithm]
        system[:6, 6] = -arm.mass @ arm.shift
        system[6, :6] = subtree * arm.palm_vertical
        system[6, 6] = adm.mass + subtree
        rhs[6, 18] = -adm.stiffness
        rhs[6, 19] = -adm.damping
        rhs[6, 20] = subtree * travel
        rhs[6, 23] = 1.0
        rhs[6, 24] = 1.0
    accel = np.linalg.solve(system, rhs)
    drive = np.zeros((20, 25))
    drive[0:6, 6:12] = np.eye(6)
    drive[6:12] = accel[:6]
    drive[12:18, 0:6] = -np.eye(6)
    drive[18, 19] = 1.0
    if pac:
        drive[19] = accel[6]
    observe = np.zeros((4, 20))
    observe[0, 0:6] = arm.lateral
    observe[1, 0:6] = arm.vertical
    observe[1, 18] = 1.0
    observe[2, 6:12] = arm.lateral
    observe[3, 6:12] = arm.vertical
    observe[3, 19] = 1.0
    return observe, drive


def approach_window_error(
    algorithm: str,
    k,
    offset,
    bias,
    scenario: GrabStrutScenario,
    arms: list[ApproachArm],
    pose_index,
    step: float = APPROACH_STEP,
) -> np.ndarray:
    """The approach model's window-mean force error (N) per sample (arrays broadcast); sample
    j uses the arm ``arms[pose_index[j]]``. ``algorithm`` is an admittance MSDi or "PI".

    RK4 with step ``step`` (s) of the model of :func:`_approach_operators`, the samples grouped
    by arm so that each step is a few matrix products per arm configuration."""
    if algorithm not in MSD_ADMITTANCES and algorithm != "PI":
        raise ValueError(f"unknown grasp {algorithm!r}; expected one of {GRASP_ALGORITHMS}")
    k, offset, bias, pose_index = np.broadcast_arrays(
        *(np.atleast_1d(np.asarray(v, dtype=float)) for v in (k, offset, bias, pose_index))
    )
    index = pose_index.ravel().astype(int)
    order = np.argsort(index, kind="stable")
    k, offset, bias, index = (
        k.ravel()[order],
        offset.ravel()[order],
        bias.ravel()[order],
        index[order],
    )
    count = k.size
    used, starts = np.unique(index, return_index=True)
    groups = [
        (slice(first, last), *_approach_operators(arms[arm], algorithm, scenario))
        for arm, first, last in zip(used, starts, [*starts[1:], count], strict=True)
    ]
    grasp = scenario.grasp
    f_des = grasp.desired_force
    distance = contact_distance(scenario)
    delta = f_des / scenario.station.contact.nominal_stiffness
    travel = scenario.pregrasp_height + delta
    duration = grasp.approach_time
    pad_damping = scenario.station.contact.damping
    inputs = np.zeros((count, 25))
    inputs[:, 24] = bias - f_des if algorithm in MSD_ADMITTANCES else 0.0
    observed = np.empty((count, 4))
    rate_of_state = np.empty((count, 20))

    def derivative(t, state):
        s, s_dot, s_ddot = quintic(t, duration)
        for rows, observe, _ in groups:
            np.matmul(state[rows], observe.T, out=observed[rows])
        across = offset + observed[:, 0]
        up = distance - delta + travel * (1.0 - s) + observed[:, 1]
        up_dot = -travel * s_dot + observed[:, 3]
        rho = np.sqrt(across**2 + up**2)
        rate = -(across * observed[:, 2] + up * up_dot) / rho
        normal = np.where(
            rho < distance, np.maximum(k * (distance - rho) + pad_damping * rate, 0.0), 0.0
        )
        f_up = normal * up / rho
        inputs[:, :20] = state
        inputs[:, 20] = s_ddot
        inputs[:, 21] = s_dot
        inputs[:, 22] = normal * across / rho
        inputs[:, 23] = f_up
        for rows, _, drive in groups:
            np.matmul(inputs[rows], drive.T, out=rate_of_state[rows])
        return rate_of_state.copy(), f_up

    end = duration + grasp.hold_time
    start = end - grasp.measure_time
    state = np.zeros((count, 20))
    impulse = np.zeros(count)
    for i in range(int(round(end / step))):
        t = i * step
        k1, f1 = derivative(t, state)
        k2, f2 = derivative(t + step / 2, state + step / 2 * k1)
        k3, f3 = derivative(t + step / 2, state + step / 2 * k2)
        k4, f4 = derivative(t + step, state + step * k3)
        if t >= start - 1e-9:
            impulse += step * (f1 + 2 * f2 + 2 * f3 + f4) / 6
        state = state + step / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    error = np.empty(count)
    error[order] = impulse / grasp.measure_time - f_des
    return error


def _steady_error(algorithm, k, offset, bias, scenario: GrabStrutScenario) -> np.ndarray:
    if algorithm == "PI":
        return pi_steady_error(k, offset, scenario)
    return pac_steady_error(MSD_ADMITTANCES[algorithm].stiffness, k, offset, bias, scenario)


@lru_cache(maxsize=16)
def _approach_table(algorithm: str, scenario: GrabStrutScenario):
    """(arms, b grid, k grid, residual[pose, d, b, k]) of the approach model."""
    arms = [approach_arm(scenario, pose) for pose in approach_poses(scenario)]
    bias_grid = gripper_bias(np.array([1.0, 0.0, -1.0]), scenario)  # increasing
    k_grid = np.array(scenario.station.contact.stiffness_range, dtype=float)
    pose, d, b, k = np.meshgrid(
        np.arange(len(arms)), APPROACH_OFFSETS, bias_grid, k_grid, indexing="ij"
    )
    window = approach_window_error(algorithm, k, d, b, scenario, arms, pose).reshape(pose.shape)
    residual = window - _steady_error(algorithm, k, d, b, scenario)
    return arms, bias_grid, k_grid, residual


def approach_residual(algorithm, k, offset, bias, scenario: GrabStrutScenario, pose_index=0):
    """The approach model's window-mean minus steady-state error (N), interpolated (linear in
    d, b, k; clamped to the table) at the table's pose ``pose_index`` (arrays broadcast; each
    argument's interpolation weights are computed on its own shape, before broadcasting)."""
    _, bias_grid, k_grid, table = _approach_table(algorithm, _table_key(scenario))
    coords = []
    for grid, value in ((APPROACH_OFFSETS, offset), (bias_grid, bias), (k_grid, k)):
        position = np.interp(np.asarray(value, dtype=float), grid, np.arange(len(grid)))
        low = np.minimum(np.floor(position).astype(int), len(grid) - 2)
        coords.append((low, position - low))
    pose = np.asarray(pose_index).astype(int)
    shape = np.broadcast_shapes(pose.shape, *(low.shape for low, _ in coords))
    result = np.zeros(shape)
    for corner in range(8):
        weight = np.ones(shape)
        indices = []
        for axis, (low, frac) in enumerate(coords):
            upper = (corner >> axis) & 1
            weight = weight * (frac if upper else 1.0 - frac)
            indices.append(low + upper)
        result = result + weight * table[pose, indices[0], indices[1], indices[2]]
    return result


def _table_key(scenario: GrabStrutScenario) -> GrabStrutScenario:
    """The table depends on the station, grasp, placement and pre-grasp height only: one table
    serves scenarios that differ in the prior or the stereo rig."""
    return GrabStrutScenario(
        station=scenario.station,
        randomness=scenario.randomness,
        grasp=scenario.grasp,
        pregrasp_height=scenario.pregrasp_height,
    )


# --------------------------------------------------------------------------- input laws


def offset_sigmas(
    pose_source: str, lights: int, scenario: GrabStrutScenario, poses: int = 12, seed: int = 0
) -> np.ndarray:
    """Standard deviations (m) of the cross-axis offset d: one (prior) or one per seeded strut
    pose (stereo, the mixture's components)."""
    if pose_source == "prior":
        return np.array([scenario.prior.sigma_xy])
    if pose_source not in STEREO.algorithms:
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
    # e2's approach model: each sample's strut pose among the table's (uniform mixture)
    pac = algorithm in MSD_ADMITTANCES and transient
    poses = APPROACH_POSES if pac else 1
    pose = np.random.default_rng(seed + 1).integers(poses, size=samples)
    error = force_error(algorithm, k, offset, bias, scenario, transient, pose)
    point = float(np.mean(np.abs(error) < eps2))
    # bound: the worst k of the interval and, for e2, the worst of the table's arm
    # configurations (the approach residual's other parameter), the other laws integrated
    sub = slice(0, max(samples // 4, 1000))
    k_grid = np.linspace(*scenario.station.contact.stiffness_range, stiffness_points)[:, None]
    if pac:  # force_error's sum, the steady state (independent of the pose) computed once
        steady = force_error(algorithm, k_grid, offset[sub], bias[sub], scenario, False)
        fixed = steady[:, None, :] + approach_residual(
            algorithm,
            k_grid[:, :, None],
            offset[sub],
            bias[sub],
            scenario,
            np.arange(poses)[:, None],
        )
    else:
        fixed = force_error(algorithm, k_grid, offset[sub], bias[sub], scenario, transient)
        fixed = fixed[:, None, :]
    # per (k, pose): the reliability; the first least in (k, pose) order
    values = np.mean(np.abs(fixed) < eps2, axis=-1)
    least = int(np.argmin(values))
    worst = min(1.0, float(values.flat[least]))
    worst_k = float(k_grid[least // values.shape[1], 0]) if worst < 1.0 else math.nan
    return GraspReliability(point, worst, worst_k, float(np.mean(error)))


# --------------------------------------------------------------------------- certified bound

CERTIFIED_NODES = (41, 41)
"""Nodes of the certified bound's grid in the stiffness k and the gripper-mass unit (40 x 40 cells);
the offset d gets ``CERTIFIED_OFFSET_CELLS[pose source is the prior]`` cells over
+-:data:`CERTIFIED_OFFSET_SIGMAS` (after stereo the crest loss is negligible and d matters less)."""
CERTIFIED_OFFSET_CELLS = (20, 60)
CERTIFIED_OFFSET_SIGMAS = 5.0


@dataclass(frozen=True)
class CertifiedGraspBound:
    """``probability``: a lower bound on the model's P(|error| < eps2) (see
    :func:`certified_grasp_bound`); ``cells`` the grid's cells, ``certified`` how many of them
    (summed over the table's poses) lie wholly inside the success set, ``tail`` the offset law's
    mass beyond the grid (counted as failure)."""

    probability: float
    cells: int
    certified: int
    tail: float


def _offset_nodes(sigmas: np.ndarray, cells: int) -> np.ndarray:
    """Symmetric offset nodes (m) with a node at 0 and at every node of the approach table
    within range (so that no cell straddles d = 0 and the table's residual is multilinear on
    every cell)."""
    half = CERTIFIED_OFFSET_SIGMAS * float(np.max(sigmas))
    table_step = float(APPROACH_OFFSETS[1] - APPROACH_OFFSETS[0])
    per_side = cells // 2
    # a step dividing the table's so that its nodes are nodes of this grid
    step = table_step / math.ceil(table_step / (half / per_side))
    side = np.arange(1, math.ceil(half / step) + 1) * step
    return np.concatenate([-side[::-1], [0.0], side])


def certified_grasp_bound(
    algorithm: str, pose_source: str, lights: int, scenario: GrabStrutScenario | None = None
) -> CertifiedGraspBound:
    """A lower bound on the model's reliability P(|error(k, d, b)| < eps2), certified on a grid.

    The three inputs' laws are the model's: k uniform on the stiffness interval, the gripper-mass
    unit uniform on [-1, 1] (b = :func:`gripper_bias`), d a centred Gaussian mixture
    (:func:`offset_sigmas`); for e2, a uniform mixture over the approach table's strut poses.
    The input box is tiled into cells (:data:`CERTIFIED_NODES` in k and the unit, offsets
    symmetric about 0 and through the table's nodes, out to ``CERTIFIED_OFFSET_SIGMAS`` of the
    widest component); each cell's exact probability is the product of its uniform widths and its
    Gaussian-mixture mass. The error is split into the exact steady state S (monotone in k, in b
    and in |d| on each side of 0: the force rises with the pad stiffness, falls with the bias and
    with the crest loss) and the residual T (e2: the approach table's multilinear
    interpolation, whose extremes on a cell lie at its corners; e5: the linear transient, a
    smooth function of k cos^2 theta and of the crest drop, monotone on each cell); so on a cell
    S + T lies within [min S + min T, max S + max T] over its 8 corners. A cell counts when that
    range is inside (-eps2, eps2): the sum of the counted cells' probabilities is a lower bound
    on the model's reliability, the tails beyond the grid counted as failures. The gap to the
    model's point is the mass of the cells cut by the boundary |error| = eps2.
    """
    scenario = scenario or GrabStrutScenario()
    eps2 = scenario.grasp.eps2
    pac = algorithm in MSD_ADMITTANCES
    if not pac and algorithm != "PI":
        raise ValueError(f"unknown grasp {algorithm!r}; expected one of {GRASP_ALGORITHMS}")
    k_nodes = np.linspace(*scenario.station.contact.stiffness_range, CERTIFIED_NODES[0])
    unit_nodes = np.linspace(-1.0, 1.0, CERTIFIED_NODES[1])
    sigmas = offset_sigmas(pose_source, lights, scenario)
    d_nodes = _offset_nodes(sigmas, CERTIFIED_OFFSET_CELLS[pose_source == "prior"])
    k, unit, d = np.meshgrid(k_nodes, unit_nodes, d_nodes, indexing="ij")
    bias = gripper_bias(unit, scenario)
    steady = force_error(algorithm, k, d, bias, scenario, transient=False)
    residuals = (
        approach_residual(
            algorithm, k, d, bias, scenario, np.arange(APPROACH_POSES)[:, None, None, None]
        )
        if pac
        else [force_error(algorithm, k, d, bias, scenario, transient=True) - steady]
    )
    # cell probabilities: uniform in k and in the unit, the Gaussian mixture in d
    d_cdf = np.mean([stats.norm.cdf(d_nodes / sigma) for sigma in sigmas], axis=0)
    cell_mass = (
        (1.0 / (len(k_nodes) - 1)) * (1.0 / (len(unit_nodes) - 1)) * np.diff(d_cdf)[None, None, :]
    )

    def corner_range(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        corners = [
            values[
                i : values.shape[0] - 1 + i,
                j : values.shape[1] - 1 + j,
                m : values.shape[2] - 1 + m,
            ]
            for i in (0, 1)
            for j in (0, 1)
            for m in (0, 1)
        ]
        return np.min(corners, axis=0), np.max(corners, axis=0)

    steady_low, steady_high = corner_range(steady)
    probability, certified = 0.0, 0
    for residual in residuals:
        low, high = corner_range(residual)
        inside = (steady_low + low > -eps2) & (steady_high + high < eps2)
        probability += float(np.sum(cell_mass * inside)) / len(residuals)
        certified += int(inside.sum())
    return CertifiedGraspBound(
        probability=probability,
        cells=int(steady_low.size) * len(residuals),
        certified=certified,
        tail=float(1.0 - (d_cdf[-1] - d_cdf[0])),
    )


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
    if event not in GRASP_EVENTS:
        raise ValueError(f"this model covers e2 and e5, not {event}")
    if lights not in (0, 1):
        raise ValueError(f"lights state must be 0 or 1, got {lights}")
    result = grasp_reliability(algorithm, pose_source, lights, scenario, samples, seed)
    certified = certified_grasp_bound(algorithm, pose_source, lights, scenario)
    return ModelPrediction(
        point=float(np.clip(result.point, 0.0, 1.0)),
        bound=float(np.clip(certified.probability, 0.0, 1.0)),
        bound_method=(
            "union of grid cells of (k, gripper-mass unit, offset d) certified inside "
            "|error| < eps2 by their corners (steady state monotone, residual "
            + ("multilinear" if event == "e2" else "monotone")
            + " on each cell), exact cell probabilities under the model's laws (k and the mass "
            "uniform, d Gaussian), the tails beyond the grid as failures"
        ),
        method=(
            "steady-state force error with crest geometry + "
            + (
                "reduced nonlinear approach model (admittance advance, impact, lateral "
                "deflection, joint PI), "
                if event == "e2"
                else "reduced linear joint-PI transient, "
            )
            + f"seeded model Monte Carlo ({samples}) over k, gripper mass and the {pose_source} "
            "offset"
        ),
        note=(
            f"model mean force error {result.mean_error:+.2f} N; at the worst k of the interval "
            f"({result.worst_k:.0f} N/m"
            + (", worst arm configuration" if event == "e2" else "")
            + f") R = {result.worst:.3f}; bound: {certified.certified} of {certified.cells} "
            f"cells certified, tails {certified.tail:.0e}; "
            + (
                "left out: the arm's nonlinearity, link-mass and friction draws"
                if event == "e2"
                else "left out: the approach phase (contact before the approach ends), "
                "inertial coupling and friction, the tilted normal's lateral deflection"
            )
        ),
    )

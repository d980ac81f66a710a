"""Model-based reliability of e1 (move-manipulator, joint PD and joint PI) from the scenario alone.

e1's Monte Carlo trial (:class:`systems.grab_strut.primitives.PrimitiveTrials`) plans e4 from the
home configuration :data:`systems.grab_strut.station.Q_HOME` to the pre-grasp pose above the
*believed* strut and executes the plan with the tracker; it succeeds when the palm position is
within
``move.eps1`` of the set point at the end of the motion window (plan duration +
``move.settle_time``). Every number used here is read at call time from a
:class:`systems.grab_strut.scenario.GrabStrutScenario` (gains, masses, fluctuation, placement,
prior, planner, spec); nothing from Table 1.

Frames and units: joint space in rad (errors e = q_d - q), torques in N·m, the palm error in the
world frame W, in m inside the dynamics and in **mm** in the statistics and the SDP (CLARABEL is
badly conditioned in metres with sub-millimetre errors).

The model (assumptions next to each step; the numbers are measured on the default scenario)
--------------------------------------------------------------------------------------------
1. **Gravity and inertia are the plant's.** The holding torque tau_h(q) (minus Drake's gravity
   generalised forces), its Jacobian G = d tau_h / dq (central differences, 1e-6 rad) and the mass
   matrix M(q) (with the reflected rotor inertias) come from a MultibodyPlant built from the same
   SDF as the station, with the episode's mass and friction factors applied by the station's own
   :func:`systems.grab_strut.puma560.apply_arm_dynamics` and the fingers at their approach opening.
   The finger slides are taken as rigid (their servo holds them; their mass is in the gripper
   group).
2. **Gravity is linear in the mass factors.** A factor scales a body's mass and inertia with its
   centre of mass fixed, so tau_h(q; s) = sum_k s_k tau_k(q) over the groups k = link 1..6 and the
   gripper (tool + fingers). Eight evaluations per goal (nominal, each group doubled) give
   every mass draw's tau_h and G.
3. **PD settles to the linearised static error.** Holding q_d, PD's equilibrium solves
   Kp e = tau_h(q_d - e); to first order e_ss = (Kp + G(q_d))^-1 tau_h(q_d). The palm error is the
   exact forward-kinematics difference |p(q_d - e_ss) - p_goal|. Against the exact fixed point the
   linearisation is 4 um off on a 15 mm error, against the Drake simulation 5 um; the position
   Jacobian instead of the exact difference would add 0.3 %.
4. **The transient is that of the closed loop linearised at the goal.** The window's error is
   simulated with M, G, joint damping D frozen at q_goal (Coriolis neglected):
   M e'' + (Kd + D) e' + (Kp + G) e + Ki z = tau_h(q_d(t)) + M q_d'' + D q_d', z' = e, driven
   along the plan, from e = e' = 0 and (PI) the bumpless integral Ki z(0) = tau_h(Q_HOME)
   (the station starts each episode holding the arm at home). Exact first-order-hold
   discretisation, 20 ms steps (within 0.5 % of 2 ms steps). PD's slowest mode decays at
   ~14 /s, so the 0.5 s settle time leaves its transient below 1 um: e1 PD is decided by e_ss.
   PI's slowest mode decays at ~6.4 /s (the designed triple pole at -12 /s splits with the real
   inertia): over the window its residual falls to ~0.1 mm (the simulation is within 2 % of
   Drake's per episode), 1/160 of eps1.
5. **Distributions are the scenario's.** The believed pose (true pose + prior error) is
   integrated by e4's quadrature (:mod:`analysis.grab_strut.path_feasibility`: exact cell
   probabilities of the uniform-plus-Gaussian law, the cell centres planned by the scenario's
   planner to the same pre-grasp pose as the trial, so a failed plan is e1's failure as in the
   trial); the mass and friction factors by ``draws_per_cell`` seeded draws of
   :func:`systems.grab_strut.puma560.sample_arm_dynamics` per cell (PD: every draw by step 2; PI:
   the window simulation of the first draw, whose spread is two orders below eps1). On the default
   scenario the PD point moves by <= 0.01 between 5x5x3 and 11x11x3 / 9x9x7 grids.

The point reliability is the probability of a palm error below eps1 under that quadrature; the
certified lower bound (``certified``, the agreement table's bound) is :func:`pd_cell_box`'s
inscribed mass-factor boxes for PD, the planned cells meeting eps1 for PI.

Certificates (cvxpy, CLARABEL first, SCS if it fails)
-----------------------------------------------------
- **S-lemma SDP.** With the palm error approximated as Gaussian N(mu, Sigma) (its sample moments,
  mm), the largest confidence ellipsoid {(x - mu)^T Sigma^-1 (x - mu) <= r^2} inside the spec ball
  |x| <= eps1 is found exactly (one quadratic constraint: the S-lemma is lossless); then
  R >= F_chi2_3(r^2). It is a bound *under the Gaussian approximation*, not distribution-free.
  For PD it is **nearly vacuous**: the error is a bias (16.0 ± 2.6 mm against eps1 = 19 mm), so
  the ellipsoid's centre sits near the ball's edge and r is about 1.2 sigma (R >= 0.28 against a
  point value of 0.86). For PI it is informative: r is hundreds of sigma and the bound is 1 to
  double precision, i.e. the bound is then e4's feasibility bound (1 - 1.5e-6).
- **Common-Lyapunov LMI** (:func:`common_lyapunov_rate`): one P with A_i^T P + P A_i + 2 alpha P
  <= 0 at every vertex certifies the decay rate alpha of PI's linearised closed loop over a grid of
  goals (corners and centre of the placement box) x mass/friction extremes
  (:func:`pi_decay_vertices`). Gridding is **not rigorous** between grid points, and the vertices
  move all link masses together and all frictions together (not the 2^13 independent corners).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Context
from scipy import linalg, stats

from analysis.agreement import ModelPrediction
from analysis.bounds import gaussian_ball_probability, solve_in_order
from analysis.grab_strut.path_feasibility import (
    PathFeasibility,
    path_feasibility,
    plan_from_home,
    pregrasp_goal,
)
from systems.grab_strut.planner import PlanResult
from systems.grab_strut.puma560 import (
    ArmDynamicsSample,
    add_puma560,
    apply_arm_dynamics,
    complete_arm_handles,
    palm_jacobian,
    palm_pose,
    sample_arm_dynamics,
)
from systems.grab_strut.scenario import GrabStrutScenario
from systems.grab_strut.scene import StrutPose
from systems.grab_strut.station import Q_HOME
from systems.grab_strut.trackers import TRACKERS
from systems.grab_strut.trackers import tracker as tracker_entry

MASS_GROUPS = 7
"""Mass-factor groups: links 1..6 (``link_mass_scale``) and the gripper (``gripper_mass_scale``)."""

DIFFERENCE_STEP = 1e-6
"""Central-difference step (rad) of the gravity stiffness."""

WINDOW_STEP = 0.02
"""Time step (s) of the window simulation (first-order hold on the forcing)."""


def mass_factors(dynamics: ArmDynamicsSample) -> np.ndarray:
    """The (7,) vector s of a draw: link 1..6 mass factors, then the gripper's."""
    return np.array([*dynamics.link_mass_scale, dynamics.gripper_mass_scale])


@dataclass(frozen=True)
class GravityGroups:
    """Per mass group k, the holding torque ``torques[k]`` (6,) N·m and its Jacobian
    ``stiffness[k]`` (6, 6) N·m/rad at one configuration, for a unit mass factor; the arm's are
    ``s @ torques`` and ``tensordot(s, stiffness, 1)``."""

    torques: np.ndarray
    stiffness: np.ndarray

    def at(self, factors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(tau_h, G) for mass factors ``factors`` of shape (7,) or (K, 7) (then batched)."""
        factors = np.asarray(factors, dtype=float)
        return factors @ self.torques, np.tensordot(factors, self.stiffness, axes=1)


class ArmModel:
    """The scenario's arm as the linearised analysis sees it (module docstring, step 1).

    A MultibodyPlant of the arm and gripper built from ``scenario.station.scene`` (the station's
    SDF), the finger slides at ``scenario.station.finger_open``. Methods take the arm joints q (6,)
    in rad and one :class:`ArmDynamicsSample` (the factors the station applies to an episode).
    """

    def __init__(self, scenario: GrabStrutScenario) -> None:
        self.scenario = scenario
        scene = scenario.station.scene
        self.plant = MultibodyPlant(0.0)
        self.handles = add_puma560(self.plant, scene.arm, scene.gripper)
        self.plant.Finalize()
        complete_arm_handles(self.plant, self.handles)
        self._context = self.plant.CreateDefaultContext()
        self._applied: ArmDynamicsSample | None = None
        self._position_indices = [j.position_start() for j in self.handles.actuated_joints]
        self._velocity_indices = [j.velocity_start() for j in self.handles.arm_joints]
        self._fingers = [scenario.station.finger_open] * len(self.handles.finger_joints)

    def _at(self, q: np.ndarray, dynamics: ArmDynamicsSample) -> Context:
        if dynamics != self._applied:
            apply_arm_dynamics(self._context, self.handles, dynamics)
            self._applied = dynamics
        positions = self.plant.GetPositions(self._context)
        positions[self._position_indices] = np.concatenate([q, self._fingers])
        self.plant.SetPositions(self._context, positions)
        return self._context

    def holding_torque(self, q: np.ndarray, dynamics: ArmDynamicsSample) -> np.ndarray:
        """tau_h(q) (6,) N·m: the arm torques that hold the arm and gripper still at ``q``."""
        gravity = self.plant.CalcGravityGeneralizedForces(self._at(q, dynamics))
        return -gravity[self._velocity_indices]

    def gravity_stiffness(self, q: np.ndarray, dynamics: ArmDynamicsSample) -> np.ndarray:
        """G = d tau_h / dq (6, 6) N·m/rad by central differences."""
        columns = [
            self.holding_torque(q + DIFFERENCE_STEP * unit, dynamics)
            - self.holding_torque(q - DIFFERENCE_STEP * unit, dynamics)
            for unit in np.eye(6)
        ]
        return np.column_stack(columns) / (2.0 * DIFFERENCE_STEP)

    def mass_matrix(self, q: np.ndarray, dynamics: ArmDynamicsSample) -> np.ndarray:
        """M(q) (6, 6) kg·m² of the arm joints, reflected rotor inertias included."""
        mass = self.plant.CalcMassMatrix(self._at(q, dynamics))
        return mass[np.ix_(self._velocity_indices, self._velocity_indices)]

    def joint_damping(self, dynamics: ArmDynamicsSample) -> np.ndarray:
        """The arm joints' viscous damping (6,) N·m·s/rad with the draw's friction factors."""
        context = self._at(Q_HOME, dynamics)
        return np.array([joint.GetDamping(context) for joint in self.handles.arm_joints])

    def gravity_groups(self, q: np.ndarray) -> GravityGroups:
        """The holding torque's decomposition over the mass groups at ``q`` (step 2): group k's
        share is tau_h(s = 1 + e_k) - tau_h(s = 1), exact because tau_h is linear in s."""
        nominal = ArmDynamicsSample()
        base_torque = self.holding_torque(q, nominal)
        base_stiffness = self.gravity_stiffness(q, nominal)
        torques, stiffness = [], []
        for k in range(MASS_GROUPS):
            factors = np.ones(MASS_GROUPS)
            factors[k] = 2.0
            doubled = ArmDynamicsSample(
                link_mass_scale=tuple(float(f) for f in factors[:6]),
                gripper_mass_scale=float(factors[6]),
            )
            torques.append(self.holding_torque(q, doubled) - base_torque)
            stiffness.append(self.gravity_stiffness(q, doubled) - base_stiffness)
        return GravityGroups(np.array(torques), np.array(stiffness))


def steady_state_error(kp: np.ndarray, holding: np.ndarray, stiffness: np.ndarray) -> np.ndarray:
    """Linearised PD equilibrium e_ss = (Kp + G)^-1 tau_h (rad); batched over leading axes.

    ``kp`` (n,) N·m/rad, ``holding`` (..., n) N·m, ``stiffness`` (..., n, n) N·m/rad.
    """
    system = np.diag(np.asarray(kp, dtype=float)) + np.asarray(stiffness, dtype=float)
    return np.linalg.solve(system, np.asarray(holding, dtype=float)[..., None])[..., 0]


def closed_loop_matrix(
    mass: np.ndarray,
    damping: np.ndarray,
    stiffness: np.ndarray,
    kp: np.ndarray,
    kd: np.ndarray,
    ki: np.ndarray | None = None,
) -> np.ndarray:
    """A of the linearised error dynamics M e'' + (Kd + D) e' + (Kp + G) e + Ki z = 0, z' = e.

    State [e, e'] (PD, ``ki`` None) or [e, e', z] (PI), rad, rad/s, rad·s; units of the
    arguments as :class:`ArmModel` (``damping``, gains as vectors, ``stiffness`` a matrix).
    """
    n = len(kp)
    mass_inverse = np.linalg.inv(np.atleast_2d(mass))
    zero, identity = np.zeros((n, n)), np.eye(n)
    position = -mass_inverse @ (np.diag(kp) + np.atleast_2d(stiffness))
    velocity = -mass_inverse @ (np.diag(kd) + np.diag(damping))
    if ki is None:
        return np.block([[zero, identity], [position, velocity]])
    integral = -mass_inverse @ np.diag(ki)
    return np.block(
        [[zero, identity, zero], [position, velocity, integral], [identity, zero, zero]]
    )


def decay_rate(matrix: np.ndarray) -> float:
    """The slowest mode's decay rate -max Re(lambda) (1/s; negative: unstable)."""
    return float(-np.max(np.linalg.eigvals(matrix).real))


def _gains(scenario: GrabStrutScenario, tracker: str) -> tuple[np.ndarray, ...]:
    """(Kp, Kd, Ki or None) of the arm joints for ``tracker``: its linear law
    (:data:`systems.grab_strut.trackers.TRACKERS`)."""
    law = tracker_entry(tracker).law(scenario.station)
    return law.kp, law.kd, law.ki


def settles_statically(scenario: GrabStrutScenario, tracker: str) -> bool:
    """Whether ``tracker`` has no integral action: it settles to the static gravity error (the
    PD model: steady state and the certified mass box), else its window is simulated (PI's)."""
    return _gains(scenario, tracker)[2] is None


def linearised_closed_loop(
    model: ArmModel, q: np.ndarray, dynamics: ArmDynamicsSample, tracker: str
) -> np.ndarray:
    """:func:`closed_loop_matrix` of ``tracker`` at ``q`` with the draw ``dynamics``."""
    kp, kd, ki = _gains(model.scenario, tracker)
    return closed_loop_matrix(
        model.mass_matrix(q, dynamics),
        model.joint_damping(dynamics),
        model.gravity_stiffness(q, dynamics),
        kp,
        kd,
        ki,
    )


def window_error(
    model: ArmModel,
    plan: PlanResult,
    dynamics: ArmDynamicsSample,
    tracker: str,
    settle_time: float,
    step: float = WINDOW_STEP,
) -> np.ndarray:
    """Joint error e = q_d - q (6,) rad at the end of the motion window (step 4 of the module
    docstring): the closed loop linearised at the plan's goal, driven along the plan for
    ``plan.duration + settle_time`` s from the episode's start at rest at the plan's start."""
    kp, kd, ki = _gains(model.scenario, tracker)
    q_goal = plan.joint_samples[-1]
    mass = model.mass_matrix(q_goal, dynamics)
    damping = model.joint_damping(dynamics)
    matrix = closed_loop_matrix(
        mass, damping, model.gravity_stiffness(q_goal, dynamics), kp, kd, ki
    )
    n, states = 6, matrix.shape[0]
    input_matrix = np.zeros((states, n))
    input_matrix[n : 2 * n] = np.linalg.inv(mass)
    window = plan.duration + settle_time
    count = max(1, math.ceil(window / step))
    times = np.linspace(0.0, window, count + 1)
    moving = times < plan.duration
    trajectory = plan.trajectory
    positions = trajectory.vector_values(np.minimum(times, plan.duration)).T
    velocities = trajectory.derivative(1).vector_values(times).T * moving[:, None]
    accelerations = trajectory.derivative(2).vector_values(times).T * moving[:, None]
    holding_at_goal = model.holding_torque(q_goal, dynamics)
    holding = np.array(
        [
            model.holding_torque(q, dynamics) if still_moving else holding_at_goal
            for q, still_moving in zip(positions, moving, strict=True)
        ]
    )
    forcing = holding + accelerations @ mass.T + velocities * damping
    dt = times[1] - times[0]
    # Exact discretisation with a first-order hold: expm of [[A, B, 0], [0, 0, I], [0, 0, 0]] dt.
    augmented = np.zeros((states + 2 * n, states + 2 * n))
    augmented[:states, :states] = matrix * dt
    augmented[:states, states : states + n] = input_matrix * dt
    augmented[states : states + n, states + n :] = np.eye(n)
    transition = linalg.expm(augmented)
    phi = transition[:states, :states]
    gamma_hold = transition[:states, states : states + n]
    gamma_ramp = transition[:states, states + n :]
    x = np.zeros(states)
    if ki is not None:
        x[2 * n :] = model.holding_torque(plan.joint_samples[0], dynamics) / ki
    for k in range(count):
        x = phi @ x + gamma_hold @ forcing[k] + gamma_ramp @ (forcing[k + 1] - forcing[k])
    return x[:n]


# --------------------------------------------------------------------------- certificates


@dataclass(frozen=True)
class EllipsoidBound:
    """The S-lemma certificate: the largest Mahalanobis radius² ``radius_sq`` whose confidence
    ellipsoid of N(mean, covariance) lies in the spec ball, and ``probability`` = F_chi2_n of it
    (the Gaussian mass of the ellipsoid, a lower bound on the ball's)."""

    radius_sq: float
    probability: float
    solver: str
    solve_time_s: float


def largest_confidence_ellipsoid(
    mean: np.ndarray, covariance: np.ndarray, radius: float
) -> EllipsoidBound:
    """Largest r² with {x : (x - mean)^T covariance^-1 (x - mean) <= r²} inside |x| <= radius.

    S-lemma: writing x = mean + L y (covariance = L L^T), the ellipsoid |y|² <= r² lies in the
    ball iff some nu >= 0 makes
    [[I - nu L^T L, -nu L^T mean], [-nu mean^T L, nu (radius² - |mean|²) - r²]] >= 0
    (lossless for one constraint), an LMI in (nu, r²). It is solved in units of ``radius`` with
    nu and r² scaled by the largest eigenvalue of the covariance, so that every entry is O(1);
    any consistent length unit may be passed (mm here). A mean outside the ball gives r² = 0
    without a solve (``solver`` "none").
    """
    mean = np.atleast_1d(np.asarray(mean, dtype=float)) / radius
    covariance = np.atleast_2d(np.asarray(covariance, dtype=float)) / radius**2
    dimension = mean.size
    eigenvalues, eigenvectors = np.linalg.eigh(covariance)
    largest = float(eigenvalues.max())
    if largest <= 0.0:
        raise ValueError("the covariance must not vanish")
    if float(mean @ mean) >= 1.0:
        return EllipsoidBound(radius_sq=0.0, probability=0.0, solver="none", solve_time_s=0.0)
    floor = np.maximum(eigenvalues, 1e-12 * largest)
    factor = eigenvectors * np.sqrt(floor / largest)  # L / sqrt(lambda_max)
    nu = cp.Variable(nonneg=True)
    radius_scaled = cp.Variable()
    offset = factor.T @ mean
    top_left = np.eye(dimension) - nu * (factor.T @ factor)
    corner = nu * (1.0 - float(mean @ mean)) - radius_scaled
    lmi = cp.bmat(
        [
            [top_left, -nu * offset[:, None]],
            [-nu * offset[None, :], cp.reshape(corner, (1, 1), order="C")],
        ]
    )
    problem = cp.Problem(cp.Maximize(radius_scaled), [0.5 * (lmi + lmi.T) >> 0])
    solved = solve_in_order(problem)
    if solved is not None:
        solver, seconds = solved
        radius_sq = max(0.0, float(radius_scaled.value)) / largest
        return EllipsoidBound(
            radius_sq=radius_sq,
            probability=float(stats.chi2(dimension).cdf(radius_sq)),
            solver=solver,
            solve_time_s=seconds,
        )
    raise RuntimeError(f"the S-lemma SDP was not solved (last status {problem.status!r})")


@dataclass(frozen=True)
class LyapunovCertificate:
    """A common quadratic Lyapunov function V = x^T P x decaying at ``rate`` (1/s) at every one
    of ``vertices`` matrices: |x(t)| <= sqrt(``condition``) e^(-rate t) |x(0)| there."""

    rate: float
    condition: float
    vertices: int
    solver: str
    solve_time_s: float


class _LyapunovProblem:
    """The feasibility LMI P >= I, P <= 1e6 I, A_i^T P + P A_i + 2 alpha P <= 0 (all i), compiled
    once with alpha a parameter (cvxpy DPP), solved for any alpha."""

    def __init__(self, matrices: Sequence[np.ndarray]) -> None:
        dimension = matrices[0].shape[0]
        self.p = cp.Variable((dimension, dimension), symmetric=True)
        self.rate = cp.Parameter(nonneg=True)
        identity = np.eye(dimension)
        constraints = [self.p >> identity, self.p << 1e6 * identity]
        constraints += [a.T @ self.p + self.p @ a + 2.0 * self.rate * self.p << 0 for a in matrices]
        self.problem = cp.Problem(cp.Minimize(0), constraints)

    def solve(self, rate: float) -> tuple[np.ndarray, str] | None:
        """(P, solver) if the LMI is feasible at ``rate``, else None."""
        self.rate.value = rate
        solved = solve_in_order(self.problem, give_up=(cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE))
        return None if solved is None else (self.p.value, solved[0])


def common_lyapunov_rate(
    matrices: Sequence[np.ndarray], relative_tolerance: float = 0.02
) -> LyapunovCertificate:
    """Largest alpha (to ``relative_tolerance``) with one P >= I, P <= 1e6 I and
    A_i^T P + P A_i + 2 alpha P <= 0 for every A_i, by bisection on [0, min_i decay(A_i)].

    The matrices are first brought to a common scale: one diagonal similarity (balancing of their
    mean) and time measured in units of the slowest vertex's decay, which leave decay rates
    unchanged. Raises ``ValueError`` if some vertex is unstable, ``RuntimeError`` if no common
    P exists even at alpha = 0. Cost: CLARABEL takes ~0.3 s per solve for 4 vertices of order
    18 and ~20 s for 36 (the shared P couples every cone); about 6 solves.
    """
    if not matrices:
        raise ValueError("no vertices given")
    started = time.perf_counter()
    ceiling = min(decay_rate(a) for a in matrices)
    if ceiling <= 0.0:
        raise ValueError("a vertex is unstable: no common decay rate exists")
    _, (scaling, _) = linalg.matrix_balance(np.mean(matrices, axis=0), permute=False, separate=True)
    problem = _LyapunovProblem(
        [(a * scaling[None, :] / scaling[:, None]) / ceiling for a in matrices]
    )
    best = problem.solve(0.0)
    if best is None:
        raise RuntimeError("no common Lyapunov function: the vertices have no common P")
    low, high = 0.0, 1.0
    while high - low > relative_tolerance * high:
        middle = 0.5 * (low + high)
        certificate = problem.solve(middle)
        if certificate is None:
            high = middle
        else:
            low, best = middle, certificate
    p, solver = best
    eigenvalues = np.linalg.eigvalsh(0.5 * (p + p.T))
    # Back to the original coordinates x = S x_scaled changes the condition number by cond(S)².
    condition = float(eigenvalues.max() / eigenvalues.min()) * float(
        (scaling.max() / scaling.min()) ** 2
    )
    return LyapunovCertificate(
        rate=low * ceiling,
        condition=condition,
        vertices=len(matrices),
        solver=solver,
        solve_time_s=time.perf_counter() - started,
    )


def placement_corners(scenario: GrabStrutScenario) -> list[StrutPose]:
    """The 8 corners and the centre of the placement box (x, y, yaw), as strut poses."""
    placement = scenario.randomness.placement
    table = scenario.station.scene.table
    cx, cy = table.top_center
    z = table.top_height + scenario.station.scene.strut.radius
    ranges = (placement.x_range, placement.y_range, placement.yaw_range)
    offsets = [*itertools.product(*ranges), tuple(sum(r) / 2 for r in ranges)]
    return [StrutPose(cx + dx, cy + dy, z, yaw) for dx, dy, yaw in offsets]


def pi_decay_vertices(
    scenario: GrabStrutScenario,
    model: ArmModel | None = None,
    believed: Sequence[StrutPose] | None = None,
) -> list[np.ndarray]:
    """PI's linearised closed-loop matrices at the goals above ``believed`` (default
    :func:`placement_corners`: no prior error) x all link and gripper masses at their low / high
    factor together x all joint frictions low / high together (4 per goal)."""
    model = model or ArmModel(scenario)
    fluctuation = scenario.randomness.manipulator
    matrices = []
    for pose in believed if believed is not None else placement_corners(scenario):
        plan = plan_from_home(pregrasp_goal(pose, scenario), scenario)
        if not plan.success:
            continue
        for mass_sign, friction_sign in itertools.product((-1.0, 1.0), repeat=2):
            links = 1.0 + mass_sign * fluctuation.link_mass
            dynamics = ArmDynamicsSample(
                link_mass_scale=(1.0, *([links] * 5)),
                gripper_mass_scale=1.0 + mass_sign * fluctuation.gripper_mass,
                joint_friction_scale=(1.0 + friction_sign * fluctuation.joint_friction,) * 6,
            )
            matrices.append(linearised_closed_loop(model, plan.joint_samples[-1], dynamics, "PI"))
    return matrices


# --------------------------------------------------------------------------- certified PD bound


class _MassBoxProgram:
    """The largest box of mass factors inside PD's success set, for one believed-pose cell.

    With u in [-1, 1]^n the mass factors' unit coordinates (s_k = 1 + r_k u_k) and the palm
    error affine in u, v(u) = v0 + M u (mm), the box [-a, c] (-1 <= a, c <= 1) lies in the
    success set |v| <= radius exactly when its 2^n vertices do (|v| is convex); its probability
    under the independent uniform laws is prod (a_k + c_k) / 2. Maximising the log of that is a
    convex program (exponential cone; 2^n second-order cones), compiled once (cvxpy DPP).
    """

    def __init__(self, dimension: int) -> None:
        self.offset = cp.Parameter(3)
        self.matrix = cp.Parameter((3, dimension))
        self.radius = cp.Parameter(nonneg=True)
        self.below = cp.Variable(dimension)
        self.above = cp.Variable(dimension)
        constraints = [self.below >= -1, self.above >= -1, self.below <= 1, self.above <= 1]
        self.vertices = np.array(list(itertools.product((-1.0, 1.0), repeat=dimension)))
        for signs in (self.vertices + 1.0) / 2.0:
            up = np.diag(signs)
            vertex = up @ self.above - (np.eye(dimension) - up) @ self.below
            constraints.append(cp.norm(self.offset + self.matrix @ vertex) <= self.radius)
        objective = cp.Maximize(cp.sum(cp.log(self.below + self.above)))
        self.problem = cp.Problem(objective, constraints)

    def solve(self, offset: np.ndarray, matrix: np.ndarray, radius: float) -> float:
        """The box's probability (0 if the program fails)."""
        self.offset.value, self.matrix.value, self.radius.value = offset, matrix, radius
        if solve_in_order(self.problem) is None:
            return 0.0
        widths = np.clip(self.below.value + self.above.value, 0.0, 2.0) / 2.0
        return float(np.prod(widths))


@dataclass(frozen=True)
class CellBox:
    """One believed-pose cell's certified share of the mass-factor law (see :func:`pd_cell_box`):
    ``probability`` of the inscribed box, ``kind`` "full" (every vertex of the factors' box
    passes), "box" (the program's box) or "empty" (no vertex passes), ``linearisation_mm`` the
    |exact - affine| palm error at the worst vertex."""

    probability: float
    kind: str
    linearisation_mm: float


def pd_cell_box(
    scenario: GrabStrutScenario,
    plan: PlanResult,
    groups: GravityGroups,
    model: ArmModel,
    program: _MassBoxProgram,
    margin_mm: float = 0.0,
    tracker: str = "PD",
) -> CellBox:
    """The mass-factor box of one believed-pose cell (the plan's goal) inside PD's success set.

    The PD steady state's palm error is taken affine in the mass factors s (exact value at the
    nominal factors and exact derivative de/ds_k = (Kp + G)^-1 (tau_k - G_k e) through the palm
    Jacobian; the exact error at the worst vertex is returned as ``linearisation_mm``). The box
    (off-centre allowed) comes from :class:`_MassBoxProgram` with radius eps1 - ``margin_mm``.
    ``tracker``: one without integral action (:func:`settles_statically`).
    """
    kp, _, _ = _gains(scenario, tracker)
    ranges = mass_factor_ranges(scenario)
    random = ranges > 0.0
    radius = 1e3 * scenario.move.eps1 - margin_mm
    scene = scenario.station.scene
    q_goal = plan.joint_samples[-1]
    nominal = np.ones(MASS_GROUPS)
    holding, stiffness = groups.at(nominal)
    error = steady_state_error(kp, holding, stiffness)
    offset = _palm_error_mm(plan, q_goal - error, model)
    d_error = np.linalg.solve(
        np.diag(kp) + stiffness, (groups.torques - groups.stiffness @ error).T
    )
    palm = palm_jacobian(q_goal - error, scene.arm, scene.gripper)[3:]
    matrix = (-1e3 * palm @ d_error * ranges)[:, random]  # mm per unit of u
    norms = np.linalg.norm(offset + program.vertices @ matrix.T, axis=1)
    worst = int(np.argmax(norms))
    factors = nominal.copy()
    factors[random] += ranges[random] * program.vertices[worst]
    exact = _palm_error_mm(plan, q_goal - steady_state_error(kp, *groups.at(factors)), model)
    linearisation = float(abs(np.linalg.norm(exact) - norms[worst]))
    if norms[worst] < radius:
        return CellBox(1.0, "full", linearisation)
    if norms.min() >= radius:
        return CellBox(0.0, "empty", linearisation)
    return CellBox(program.solve(offset, matrix, radius), "box", linearisation)


def mass_factor_ranges(scenario: GrabStrutScenario) -> np.ndarray:
    """Half-ranges r_k (7,) of the uniform mass factors 1 + r_k u_k: link 1 (massless, fixed),
    links 2..6, the gripper."""
    fluctuation = scenario.randomness.manipulator
    return np.array([0.0, *([fluctuation.link_mass] * 5), fluctuation.gripper_mass])


# --------------------------------------------------------------------------- e1 reliability


@dataclass(frozen=True)
class E1Reliability:
    """e1's model reliability for one tracker (module docstring).

    ``point``: the probability of meeting eps1 (a failed plan fails), by quadrature over the
    believed-pose cells of ``feasibility`` (normalised by their coverage) and, per cell, the mean
    over the mass draws; ``bound``: ``ellipsoid.probability`` times e4's feasibility bound;
    ``gaussian``: P(|x| < eps1) of the Gaussian approximation N(``mean_mm``,
    ``covariance_mm2``) of the palm error vector x (W frame, mm), times the planned probability;
    ``certified``: the bound certified under the model's assumptions (PD: the sum over the
    planned cells of the cell's probability times its inscribed mass-factor box's,
    :func:`pd_cell_box`, ``cell_boxes`` counting the cells of each kind and
    ``linearisation_mm`` the largest |exact - affine| error at a worst vertex; PI: the planned
    cells whose window error meets eps1, the mass and friction draws' effect on the residual
    neglected), unplanned cells and the cut tails counting as failures;
    ``errors_mm`` and ``weights``: the palm error norms of the planned samples and their
    probabilities (summing to the planned probability); ``slowest_decay``: the least decay rate
    (1/s) of the linearised closed loop over the cells; ``transient_mm``: PD only, the largest
    |window error - steady-state error| of the palm (the motion window's unsettled transient,
    neglected; 0 for PI, whose errors *are* the window's).
    """

    tracker: str
    settles_statically: bool
    """The tracker has no integral action (:func:`settles_statically`): the PD model."""
    point: float
    bound: float
    gaussian: float
    eps1_mm: float
    cells: int
    draws_per_cell: int
    infeasible_probability: float
    errors_mm: np.ndarray
    weights: np.ndarray
    mean_mm: np.ndarray
    covariance_mm2: np.ndarray
    ellipsoid: EllipsoidBound
    feasibility_bound: float
    certified: float
    cell_boxes: dict[str, int]
    linearisation_mm: float
    slowest_decay: float
    settle_time: float
    transient_mm: float
    wall_time: float

    @property
    def error_mean_std_mm(self) -> tuple[float, float]:
        """Probability-weighted mean and standard deviation of the palm error norm (mm)."""
        weights = self.weights / self.weights.sum()
        mean = float(weights @ self.errors_mm)
        return mean, float(np.sqrt(weights @ (self.errors_mm - mean) ** 2))


def _palm_error_mm(plan: PlanResult, q: np.ndarray, model: ArmModel) -> np.ndarray:
    """Palm position minus the plan's goal (3,) mm, W frame, at joints ``q``."""
    scene = model.scenario.station.scene
    return 1e3 * (palm_pose(q, scene.arm, scene.gripper)[:3, 3] - plan.goal[:3, 3])


def e1_reliability(
    tracker: str,
    scenario: GrabStrutScenario | None = None,
    feasibility: PathFeasibility | None = None,
    draws_per_cell: int = 32,
    seed: int = 0,
    model: ArmModel | None = None,
) -> E1Reliability:
    """e1's model reliability with ``tracker`` (a name of
    :data:`systems.grab_strut.trackers.TRACKERS`).

    The believed pose is integrated by the quadrature of e4 (``feasibility``, whose cells hold
    the plans; by default :func:`analysis.grab_strut.path_feasibility.path_feasibility` on 7×7×5
    cells), the mass and friction factors by ``draws_per_cell`` seeded draws per cell: PD's palm
    error is the linearised steady state of every draw (cheap by the mass-group decomposition), PI's
    the window simulation of the first draw (its spread is two orders below eps1).
    """
    scenario = scenario or GrabStrutScenario()
    kp, _, _ = _gains(scenario, tracker)
    started = time.perf_counter()
    model = model or ArmModel(scenario)
    feasibility = feasibility or path_feasibility(scenario, cells=(7, 7, 5))
    rng = np.random.default_rng(seed)
    settle = scenario.move.settle_time
    fluctuation = scenario.randomness.manipulator
    static = settles_statically(scenario, tracker)
    draws = draws_per_cell if static else 1
    vectors, weights, decays, transients = [], [], [], []
    infeasible = 0.0
    program = _MassBoxProgram(int(np.sum(mass_factor_ranges(scenario) > 0.0)))
    certified, boxes, linearisation = 0.0, {}, 0.0
    for check in feasibility.checks:
        probability = check.probability / feasibility.coverage
        if not check.planned:
            infeasible += probability
            continue
        plan = check.plan
        q_goal = plan.joint_samples[-1]
        cell_draws = [sample_arm_dynamics(rng, fluctuation) for _ in range(draws)]
        at_end = window_error(model, plan, cell_draws[0], tracker, settle)
        window_vector = _palm_error_mm(plan, q_goal - at_end, model)
        decays.append(decay_rate(linearised_closed_loop(model, q_goal, cell_draws[0], tracker)))
        if static:
            groups = model.gravity_groups(q_goal)
            box = pd_cell_box(scenario, plan, groups, model, program, tracker=tracker)
            certified += check.probability * box.probability
            boxes[box.kind] = boxes.get(box.kind, 0) + 1
            linearisation = max(linearisation, box.linearisation_mm)
            holding, stiffness = groups.at(np.array([mass_factors(d) for d in cell_draws]))
            errors = steady_state_error(kp, holding, stiffness)
            cell_vectors = [_palm_error_mm(plan, q_goal - e, model) for e in errors]
            transients.append(float(np.linalg.norm(window_vector - cell_vectors[0])))
        else:
            cell_vectors = [window_vector]
            if float(np.linalg.norm(window_vector)) < 1e3 * scenario.move.eps1:
                certified += check.probability
        vectors.extend(cell_vectors)
        weights.extend([probability / len(cell_vectors)] * len(cell_vectors))
    if not vectors:
        raise RuntimeError("no cell could be planned: e1 cannot be analysed")
    eps1_mm = 1e3 * scenario.move.eps1
    vectors_mm, weights_array = np.array(vectors), np.array(weights)
    norms = np.linalg.norm(vectors_mm, axis=1)
    planned = float(weights_array.sum())
    normalised = weights_array / planned
    mean = normalised @ vectors_mm
    centred = vectors_mm - mean
    covariance = (centred * normalised[:, None]).T @ centred
    ellipsoid = largest_confidence_ellipsoid(mean, covariance, eps1_mm)
    return E1Reliability(
        tracker=tracker,
        settles_statically=static,
        point=min(1.0, float(weights_array @ (norms < eps1_mm))),
        bound=ellipsoid.probability * float(np.clip(feasibility.bound, 0.0, 1.0)),
        gaussian=planned * gaussian_ball_probability(covariance, eps1_mm, mean),
        eps1_mm=eps1_mm,
        cells=len(feasibility.checks),
        draws_per_cell=draws,
        infeasible_probability=infeasible,
        errors_mm=norms,
        weights=weights_array,
        mean_mm=mean,
        covariance_mm2=covariance,
        ellipsoid=ellipsoid,
        feasibility_bound=float(feasibility.bound),
        certified=float(np.clip(certified, 0.0, 1.0)),
        cell_boxes=boxes,
        linearisation_mm=linearisation,
        slowest_decay=float(min(decays)),
        settle_time=settle,
        transient_mm=float(max(transients)) if transients else 0.0,
        wall_time=time.perf_counter() - started,
    )


def model_prediction(
    event: str,
    algorithm: str,
    lights: int,
    scenario: GrabStrutScenario | None = None,
    result: E1Reliability | None = None,
    feasibility: PathFeasibility | None = None,
    model: ArmModel | None = None,
) -> ModelPrediction:
    """The agreement table's model row for ("e1", "PD" | "PI", lights); the lights do not enter
    e1. ``result`` re-uses an :func:`e1_reliability` run; otherwise one is made with
    ``scenario``, ``feasibility`` and ``model`` (each built by default)."""
    if event != "e1" or algorithm not in TRACKERS:
        raise ValueError(f"this model covers e1 {'/'.join(TRACKERS)}, not {event} {algorithm}")
    if lights not in (0, 1):
        raise ValueError(f"lights state must be 0 or 1, got {lights}")
    r = result or e1_reliability(algorithm, scenario, feasibility, model=model)
    if r.tracker != algorithm:
        raise ValueError(f"the given result is for {r.tracker}, not {algorithm}")
    error_mean, error_std = r.error_mean_std_mm
    common = (
        f"{r.cells} believed-pose cells × {r.draws_per_cell} dynamics draws, infeasible "
        f"probability {r.infeasible_probability:.2g}; error {error_mean:.3g} ± {error_std:.2g} mm "
        f"vs eps1 {r.eps1_mm:.3g} mm; "
        f"slowest closed-loop mode {r.slowest_decay:.1f} /s, "
        f"e^(-rate·settle) = {math.exp(-r.slowest_decay * r.settle_time):.1e}; "
        f"S-lemma ellipsoid of the Gaussian approximation r² = {r.ellipsoid.radius_sq:.3g} "
        f"(P >= {r.ellipsoid.probability:.3f})"
    )
    if r.settles_statically:
        method = "linearised gravity steady state (Kp + dtau/dq)^-1 tau(q_goal), exact FK"
        note = f"{common}; window transient ≤ {r.transient_mm * 1e3:.1f} um (neglected)"
        kinds = ", ".join(f"{count} {kind}" for kind, count in sorted(r.cell_boxes.items()))
        bound_method = (
            "per believed-pose cell (exact probability, judged at its centre: gridded), the "
            "largest box of the uniform mass factors inside |palm error| < eps1 (cvxpy, "
            "exponential cone; the steady-state error affine in the factors, "
            f"|exact - affine| <= {r.linearisation_mm * 1e3:.1f} um at the worst vertex), its "
            f"exact uniform probability; cells: {kinds}; unplanned cells and cut tails fail"
        )
    else:
        method = "closed loop linearised at the goal, simulated over the motion window"
        note = f"{common}; residual max {np.max(r.errors_mm):.3g} mm"
        bound_method = (
            "the planned believed-pose cells (exact probabilities, gridded) whose window error "
            "meets eps1, cut tails as failures; the mass/friction draws' effect on the "
            "residual (two orders below eps1) neglected"
        )
    return ModelPrediction(
        point=float(np.clip(r.point, 0.0, 1.0)),
        bound=float(np.clip(r.certified, 0.0, 1.0)),
        method=method,
        note=note,
        bound_method=bound_method,
    )

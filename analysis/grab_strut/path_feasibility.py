"""Model-based reliability of e4 (plan-path, Paul's straight line) over the strut pose distribution.

e4's Monte Carlo trial (:class:`systems.grab_strut.primitives.PrimitiveTrials`) plans, from the home
configuration :data:`systems.grab_strut.station.Q_HOME`, the palm's straight line to the pre-grasp
pose above the *believed* strut (the prior: the true pose plus the prior error); it succeeds when
the planner's IK solves every sample within the joint limits without a branch flip. Everything here
is read from a :class:`systems.grab_strut.scenario.GrabStrutScenario` at call time, nothing from
Table
1.

The model
---------
Feasibility is a deterministic function of the believed pose b = (x, y, yaw), whose law is known
in closed form: each coordinate is the sum of a uniform placement (``randomness.placement``) and an
independent Gaussian prior error (``prior``), so its density is
``p(b) = [Phi((b - lo) / s) - Phi((b - hi) / s)] / (hi - lo)`` and its cdf is
``F(b) = [G(b - lo) - G(b - hi)] / (hi - lo)`` with ``G(u) = u Phi(u / s) + s phi(u / s)``.
The support is cut to [lo - k s, hi + k s] per coordinate and tiled into a tensor grid of cells;
each cell carries its exact probability (a product of cdf differences) and is judged by its
centre, where the scenario's own planner (:func:`systems.grab_strut.planner.plan_straight_line`) is
run, together with two margins that say how close the cell is to failing:

- **reach**: the wrist centre W = palm - tool_length * approach (the PUMA's wrist axes meet there,
  d6 = 0) must lie at distance rho = sqrt(|W - O1|^2 - d3^2) from the shoulder O1 = base + d1 z
  (d3 the shoulder offset) inside the interval that joint 3 can produce within its limits,
  rho(q3)^2 = a2^2 + l3^2 + 2 a2 l3 cos(q3 + atan2(d4, a3)), l3 = sqrt(a3^2 + d4^2); the margin
  (m) is the distance to the nearer end (negative: out of reach);
- **joint limits**: the smallest distance (rad) of any joint of any path sample to its limits.

Numbers returned:

- ``probability`` (the point): the cell-probability-weighted fraction of feasible cells,
  normalised by the mass of the checked region (the cut tails assumed to behave like the edge);
- ``bound``: the same sum *not* normalised, i.e. the tails beyond k s counted as failures. It is
  a lower bound only up to the gridding: a cell is taken to be feasible because its centre is,
  which is not rigorous between grid points (the margins of the worst cell say how much room
  there is);
- ``worst``: the feasible cell of least joint-limit margin, and the least reach margin.

Assumptions: the planner is deterministic given the goal (it is: damped least squares
warm-started along the path); the believed pose's three coordinates are independent (they are:
placement and prior error are drawn independently per coordinate); the strut's height does not
enter (the grasp pose uses the known table height).
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from analysis.agreement import ModelPrediction
from systems.grab_strut.planner import PlanResult, plan_straight_line
from systems.grab_strut.puma560 import link_frames_in_world, palm_pose
from systems.grab_strut.scenario import GrabStrutScenario
from systems.grab_strut.scene import StrutPose
from systems.grab_strut.station import Q_HOME, grasp_palm_pose, offset_along_approach

TAIL_STANDARD_DEVIATIONS = 4.0
"""k: the checked region extends k prior standard deviations beyond the placement ranges."""


def pregrasp_goal(believed: StrutPose, scenario: GrabStrutScenario) -> np.ndarray:
    """X_WP (4×4, m): the pre-grasp palm pose above ``believed``, as e4's trial builds it.

    The grasp pose on the believed strut's crest (tool yaw chosen nearer the palm's at
    :data:`Q_HOME`), moved back ``scenario.pregrasp_height`` along the approach axis.
    """
    scene = scenario.station.scene
    home_palm = palm_pose(Q_HOME, scene.arm, scene.gripper)
    grasp = grasp_palm_pose(believed, scene, home_palm)
    return offset_along_approach(grasp, -scenario.pregrasp_height)


def plan_from_home(goal: np.ndarray, scenario: GrabStrutScenario) -> PlanResult:
    """e4 itself: the scenario's planner from :data:`Q_HOME` to ``goal`` (X_WP, 4×4)."""
    scene = scenario.station.scene
    return plan_straight_line(Q_HOME, goal, scene.arm, scene.gripper, scenario.station.planner)


def believed_pose_cdf(value: float | np.ndarray, low: float, high: float, sigma: float):
    """cdf of U(low, high) + N(0, sigma²) at ``value`` (any unit, the same for all arguments)."""
    value = np.asarray(value, dtype=float)

    def ramp(u: np.ndarray) -> np.ndarray:
        return u * stats.norm.cdf(u / sigma) + sigma * stats.norm.pdf(u / sigma)

    return (ramp(value - low) - ramp(value - high)) / (high - low)


def reach_margin(goal: np.ndarray, scenario: GrabStrutScenario) -> float:
    """Distance (m) of the goal's wrist-centre radius rho from the ends of the interval joint 3
    produces within its limits (see the module docstring); negative when out of reach."""
    scene = scenario.station.scene
    arm, links = scene.arm, scene.arm.links
    wrist = goal[:3, 3] - scene.gripper.tool_length * goal[:3, 2]
    shoulder = link_frames_in_world(np.zeros(6), arm)[1][:3, 3]
    radial_sq = float(np.sum((wrist - shoulder) ** 2)) - links[2].d ** 2
    if radial_sq < 0.0:
        return -math.sqrt(-radial_sq)
    rho = math.sqrt(radial_sq)
    a2, a3, d4 = links[1].a, links[2].a, links[3].d
    l3 = math.hypot(a3, d4)
    phase = math.atan2(d4, a3)
    q3_low, q3_high = links[2].q_limits
    candidates = [q3_low, q3_high]
    # cos(q3 + phase) = ±1 inside the limits gives the interval's interior extremes.
    for k in range(-4, 5):
        extreme = k * math.pi - phase
        if q3_low < extreme < q3_high:
            candidates.append(extreme)
    radii = [math.sqrt(a2**2 + l3**2 + 2.0 * a2 * l3 * math.cos(q + phase)) for q in candidates]
    return min(rho - min(radii), max(radii) - rho)


@dataclass(frozen=True)
class FeasibilityCheck:
    """One cell of the grid: its centre (the believed pose), its probability and the verdict.

    ``limit_margin`` (rad) is the least distance of any planned joint sample to its limits and
    ``limiting_joint`` (1..6) the joint attaining it (NaN / 0 when the plan failed);
    ``reach_margin`` (m) as :func:`reach_margin`; ``plan`` the planner's result (re-used by the
    e1 analysis, which moves along the same plans).
    """

    believed: StrutPose
    probability: float
    planned: bool
    failure: str | None
    reach_margin: float
    limit_margin: float
    limiting_joint: int
    plan: PlanResult = field(repr=False, compare=False)


@dataclass(frozen=True)
class PathFeasibility:
    """e4's model reliability: see the module docstring for ``probability`` and ``bound``.

    ``coverage`` is the probability mass of the checked region (the complement lies in the cut
    tails), ``worst_limit`` the feasible cell of least joint-limit margin, ``worst_reach`` the
    cell of least reach margin, ``infeasible`` the cells whose plan failed, ``wall_time`` (s).
    """

    probability: float
    bound: float
    coverage: float
    checks: tuple[FeasibilityCheck, ...]
    worst_limit: FeasibilityCheck | None
    worst_reach: FeasibilityCheck
    infeasible: tuple[FeasibilityCheck, ...]
    wall_time: float


def _axis_cells(low: float, high: float, sigma: float, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Centres and exact probabilities of ``count`` equal cells tiling [low - k s, high + k s]."""
    edges = np.linspace(
        low - TAIL_STANDARD_DEVIATIONS * sigma, high + TAIL_STANDARD_DEVIATIONS * sigma, count + 1
    )
    masses = np.diff(believed_pose_cdf(edges, low, high, sigma))
    return 0.5 * (edges[:-1] + edges[1:]), masses


def check_pose(
    believed: StrutPose, scenario: GrabStrutScenario, probability: float = 0.0
) -> FeasibilityCheck:
    """Plan e4 to the pre-grasp pose above ``believed`` and measure its margins."""
    goal = pregrasp_goal(believed, scenario)
    plan = plan_from_home(goal, scenario)
    arm = scenario.station.scene.arm
    limit_margin, limiting_joint = math.nan, 0
    if plan.success:
        distances = np.minimum(plan.joint_samples - arm.q_lower, arm.q_upper - plan.joint_samples)
        per_joint = distances.min(axis=0)
        limiting_joint = int(np.argmin(per_joint)) + 1
        limit_margin = float(per_joint.min())
    return FeasibilityCheck(
        believed=believed,
        probability=probability,
        planned=plan.success,
        failure=plan.failure,
        reach_margin=reach_margin(goal, scenario),
        limit_margin=limit_margin,
        limiting_joint=limiting_joint,
        plan=plan,
    )


def path_feasibility(
    scenario: GrabStrutScenario | None = None, cells: tuple[int, int, int] = (9, 9, 5)
) -> PathFeasibility:
    """Quadrature of e4's feasibility over the believed-pose law, ``cells`` per (x, y, yaw)."""
    scenario = scenario or GrabStrutScenario()
    started = time.perf_counter()
    placement, prior = scenario.randomness.placement, scenario.prior
    cx, cy = scenario.station.scene.table.top_center
    axes = [
        _axis_cells(cx + placement.x_range[0], cx + placement.x_range[1], prior.sigma_xy, cells[0]),
        _axis_cells(cy + placement.y_range[0], cy + placement.y_range[1], prior.sigma_xy, cells[1]),
        _axis_cells(*placement.yaw_range, prior.sigma_yaw, cells[2]),
    ]
    z = scenario.station.scene.table.top_height + scenario.station.scene.strut.radius
    checks = []
    for (x, px), (y, py), (yaw, pyaw) in itertools.product(
        *(zip(centres, masses, strict=True) for centres, masses in axes)
    ):
        pose = StrutPose(float(x), float(y), z, float(yaw))
        checks.append(check_pose(pose, scenario, float(px * py * pyaw)))
    coverage = float(np.prod([masses.sum() for _, masses in axes]))
    feasible_mass = sum(c.probability for c in checks if c.planned)
    feasible = [c for c in checks if c.planned]
    return PathFeasibility(
        probability=min(1.0, feasible_mass / coverage),
        bound=feasible_mass,
        coverage=coverage,
        checks=tuple(checks),
        worst_limit=min(feasible, key=lambda c: c.limit_margin) if feasible else None,
        worst_reach=min(checks, key=lambda c: c.reach_margin),
        infeasible=tuple(c for c in checks if not c.planned),
        wall_time=time.perf_counter() - started,
    )


def model_prediction(
    event: str,
    algorithm: str,
    lights: int,
    scenario: GrabStrutScenario | None = None,
    cells: tuple[int, int, int] = (9, 9, 5),
    feasibility: PathFeasibility | None = None,
) -> ModelPrediction:
    """The agreement table's model row for ("e4", "Paul", lights); the lights do not enter.

    ``feasibility`` re-uses a computed quadrature (``cells`` is then ignored).
    """
    if (event, algorithm) != ("e4", "Paul"):
        raise ValueError(f"this model covers e4 Paul, not {event} {algorithm}")
    if lights not in (0, 1):
        raise ValueError(f"lights state must be 0 or 1, got {lights}")
    result = feasibility or path_feasibility(scenario, cells)
    count = len(result.checks)
    worst = result.worst_limit
    worst_text = (
        f"least joint-limit margin {worst.limit_margin:.3f} rad (joint {worst.limiting_joint}) "
        f"at x={worst.believed.x:.3f} m, y={worst.believed.y:.3f} m, yaw={worst.believed.yaw:.3f}"
        if worst is not None
        else "no feasible cell"
    )
    return ModelPrediction(
        point=float(np.clip(result.probability, 0.0, 1.0)),
        bound=float(np.clip(result.bound, 0.0, 1.0)),
        method=f"planner on a {count}-cell grid of the believed pose, exact cell probabilities",
        bound_method=(
            "the feasible cells' exact probabilities (uniform placement + Gaussian prior), the "
            f"tails beyond {TAIL_STANDARD_DEVIATIONS:g} prior sigma as failures; a cell judged by "
            "its centre (gridded)"
        ),
        note=(
            f"{len(result.infeasible)} of {count} cells infeasible; {worst_text}; least reach "
            f"margin {result.worst_reach.reach_margin * 1e3:.0f} mm; bound counts the "
            f"{1 - result.coverage:.1e} tail mass beyond {TAIL_STANDARD_DEVIATIONS:g} prior "
            "sigma as failure; gridded: not rigorous between grid points"
        ),
    )

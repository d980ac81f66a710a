"""Model-based reliability of e4, Paul's straight line (analysis.grab_strut.path_feasibility): the
believed-pose law, the reach test, the quadrature against sampling, and against the Drake Monte
Carlo."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, stats

from analysis.grab_strut.path_feasibility import (
    PathFeasibility,
    believed_pose_cdf,
    check_pose,
    model_prediction,
    path_feasibility,
    reach_margin,
)
from analysis.monte_carlo import Proportion, monte_carlo
from systems.grab_strut.primitives import PrimitiveCase, PrimitiveTrials
from systems.grab_strut.puma560 import palm_pose
from systems.grab_strut.scenario import GrabStrutScenario
from systems.grab_strut.scene import StrutPlacement, sample_prior_pose, sample_strut_pose
from systems.grab_strut.station import EpisodeRandomness

pytestmark = pytest.mark.drake

AGREEMENT_TOLERANCE = 0.03
"""A small Monte Carlo agrees when the model is within this of it or inside its 95% interval."""
SCENARIO = GrabStrutScenario()
STRETCHED = GrabStrutScenario(
    randomness=EpisodeRandomness(placement=StrutPlacement(x_range=(0.2, 0.4)))
)
"""Struts 0.75-0.95 m from the base: about half of them beyond the arm's reach."""


@pytest.fixture(scope="module")
def feasibility() -> PathFeasibility:
    return path_feasibility(SCENARIO, cells=(5, 5, 5))


def test_believed_pose_cdf_is_the_uniform_gaussian_convolution() -> None:
    low, high, sigma = -0.08, 0.12, 0.005

    def convolution(value: float) -> float:
        integral, _ = integrate.quad(lambda u: stats.norm.cdf((value - u) / sigma), low, high)
        return integral / (high - low)

    for value in (-0.1, -0.08, -0.05, 0.02, 0.119, 0.14):
        assert believed_pose_cdf(value, low, high, sigma) == pytest.approx(
            convolution(value), abs=1e-10
        )
    assert believed_pose_cdf(0.5 * (low + high), low, high, sigma) == pytest.approx(0.5)
    assert believed_pose_cdf(low - 10 * sigma, low, high, sigma) == pytest.approx(0.0, abs=1e-12)


def test_reach_margin_is_zero_at_full_stretch_and_positive_inside() -> None:
    """rho(q3) is largest at q3 = -atan2(d4, a3) (inside joint 3's limits): there the margin is
    0; every configuration within the joint limits has a non-negative margin; 1.5 m away, the
    margin is about -0.6 m."""
    scene = SCENARIO.station.scene
    arm, links = scene.arm, scene.arm.links
    stretched = np.array([0.3, -0.4, -math.atan2(links[3].d, links[2].a), 0.2, 0.5, 0.1])
    goal = palm_pose(stretched, arm, scene.gripper)
    assert reach_margin(goal, SCENARIO) == pytest.approx(0.0, abs=1e-9)
    rng = np.random.default_rng(5)
    for q in rng.uniform(arm.q_lower, arm.q_upper, size=(200, 6)):
        assert reach_margin(palm_pose(q, arm, scene.gripper), SCENARIO) >= -1e-9
    far = goal.copy()
    far[:3, 3] = [1.5, 0.0, 0.5]
    assert reach_margin(far, SCENARIO) < -0.5


def test_default_scenario_is_always_feasible_with_margins(feasibility: PathFeasibility) -> None:
    prediction = model_prediction("e4", "Paul", 0, feasibility=feasibility)
    assert not feasibility.infeasible
    assert prediction.point == pytest.approx(1.0, abs=1e-12)
    assert prediction.bound == pytest.approx(feasibility.coverage, abs=1e-12)
    assert 0.99999 < prediction.bound <= prediction.point
    assert feasibility.worst_limit.limit_margin > 0.3  # rad (joint 3, the elbow)
    assert feasibility.worst_reach.reach_margin > 0.1  # m
    total = sum(check.probability for check in feasibility.checks)
    assert total == pytest.approx(feasibility.coverage, abs=1e-12)


def test_quadrature_agrees_with_sampling_where_reach_fails() -> None:
    """With about half of the struts out of reach, the quadrature of the believed-pose law
    against 200 poses drawn with the scenario's own samplers and planned."""
    model = path_feasibility(STRETCHED, cells=(11, 3, 3))
    assert 0.3 < model.probability < 0.7
    assert model.worst_reach.reach_margin < 0.0
    rng = np.random.default_rng(8)
    scene, placement, prior = (
        STRETCHED.station.scene,
        STRETCHED.randomness.placement,
        STRETCHED.prior,
    )
    planned = [
        check_pose(
            sample_prior_pose(rng, sample_strut_pose(rng, scene, placement), prior), STRETCHED
        ).planned
        for _ in range(200)
    ]
    sampled = Proportion(successes=int(np.sum(planned)), trials=len(planned))
    low, high = sampled.interval()
    print(f"stretched e4: quadrature {model.probability:.3f} vs sampled {sampled.estimate:.3f}")
    assert abs(model.probability - sampled.estimate) <= AGREEMENT_TOLERANCE or (
        low <= model.probability <= high
    )


def test_model_agrees_with_the_drake_monte_carlo(feasibility: PathFeasibility) -> None:
    case = PrimitiveCase("e4", "Paul", 1)
    measured = monte_carlo(PrimitiveTrials, [case], 150, seed=9, workers=2)[case]
    prediction = model_prediction("e4", "Paul", 1, feasibility=feasibility)
    low, high = measured.interval()
    print(
        f"e4: model {prediction.point:.4f} vs Drake {measured.estimate:.3f} [{low:.3f}, {high:.3f}]"
    )
    assert low <= prediction.point <= high
    assert prediction.bound <= high


def test_model_prediction_covers_e4_only(feasibility: PathFeasibility) -> None:
    with pytest.raises(ValueError, match="e4 Paul"):
        model_prediction("e1", "PD", 0, feasibility=feasibility)
    with pytest.raises(ValueError, match="lights"):
        model_prediction("e4", "Paul", 3, feasibility=feasibility)

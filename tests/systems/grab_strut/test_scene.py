"""The Grab-Strut scene (systems.grab_strut.scene): the strut's and the prior's poses drawn from the
generator passed in, within their stated intervals and spreads."""

from __future__ import annotations

import numpy as np
import pytest

from systems.grab_strut.scene import (
    PriorPoseError,
    SceneParameters,
    StrutPlacement,
    StrutPose,
    sample_prior_pose,
    sample_strut_pose,
)

pytestmark = pytest.mark.drake


def test_strut_and_prior_sampling_use_the_generator_passed_in():
    scene = SceneParameters()
    placement = StrutPlacement()
    poses = [sample_strut_pose(np.random.default_rng(3), scene, placement) for _ in range(2)]
    assert poses[0] == poses[1]
    rng = np.random.default_rng(11)
    cx, cy = scene.table.top_center
    true_poses = [sample_strut_pose(rng, scene, placement) for _ in range(500)]
    for pose in true_poses:
        assert placement.x_range[0] <= pose.x - cx <= placement.x_range[1]
        assert placement.y_range[0] <= pose.y - cy <= placement.y_range[1]
        assert pose.z == pytest.approx(scene.table.top_height + scene.strut.radius)
    error = PriorPoseError()
    true_pose = StrutPose(0.5, -0.1, 0.315, 1.5)
    priors = [sample_prior_pose(rng, true_pose, error) for _ in range(4000)]
    dx = np.array([p.x - true_pose.x for p in priors])
    dyaw = np.array([p.yaw - true_pose.yaw for p in priors])
    # Sample standard deviations of 4000 Gaussian draws: within 5 % (> 4 standard errors).
    assert np.std(dx) == pytest.approx(error.sigma_xy, rel=0.05)
    assert np.std(dyaw) == pytest.approx(error.sigma_yaw, rel=0.05)

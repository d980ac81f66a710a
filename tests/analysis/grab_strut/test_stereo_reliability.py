"""Model-based reliability of e3 (analysis.grab_strut.stereo_reliability) against the simulated
sensor's Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from scipy import stats

from analysis.grab_strut.stereo_reliability import (
    model_reliability,
    pose_error_covariance,
    reliability_curve,
    reliability_over_poses,
    reliability_table,
    smallest_frames,
)
from systems.grab_strut.primitive_specs import LIGHTS_OFF, LIGHTS_ON
from systems.grab_strut.stereo import StereoParams, stereo_rig

pytestmark = pytest.mark.drake

PARAMS = StereoParams()
RIG = stereo_rig(PARAMS)
CASES = [("M0", LIGHTS_ON), ("M1", LIGHTS_ON), ("M0", LIGHTS_OFF), ("M1", LIGHTS_OFF)]
TILTED_POSE = RigidTransform(RollPitchYaw(0.03, -0.04, 2.1), [0.68, -0.07, 0.82])


@pytest.fixture(scope="module")
def table() -> dict:
    return reliability_table(PARAMS)


@pytest.fixture(scope="module")
def monte_carlo() -> dict[tuple[str, int], tuple[int, int]]:
    """(successes, trials) of 20 000 seeded executions per case at the nominal pose."""
    rng = np.random.default_rng(100)
    trials = 20_000
    counts = {}
    for algorithm, lights in CASES:
        errors = RIG.monte_carlo_errors(
            PARAMS.nominal_strut_pose(), lights, PARAMS.frames(algorithm), trials, rng
        )
        counts[algorithm, lights] = int(RIG.meets_spec(errors).sum()), trials
    return counts


def _wilson(successes: int, trials: int, confidence: float) -> tuple[float, float]:
    interval = stats.binomtest(successes, trials).proportion_ci(confidence, method="wilson")
    return interval.low, interval.high


@pytest.mark.parametrize("X_WS", [None, TILTED_POSE], ids=["nominal", "tilted"])
def test_analytic_covariance_equals_the_sensors_numerical_one(X_WS: RigidTransform | None) -> None:
    """Two derivations of the first order: the analysis' closed form (H&Z back-propagation and
    linearised Procrustes) and central differences of the sensor's own estimator."""
    pose = PARAMS.nominal_strut_pose() if X_WS is None else X_WS
    model = pose_error_covariance(PARAMS, LIGHTS_ON, 3, pose)
    sensor = RIG.estimate_covariance(pose.translation(), pose.rotation().matrix(), 0.71**2 / 3)
    np.testing.assert_allclose(1e6 * sensor, model, rtol=1e-6, atol=1e-9 * np.abs(model).max())


def test_model_covariance_matches_monte_carlo_spread() -> None:
    rng = np.random.default_rng(101)
    trials = 20_000
    errors = RIG.monte_carlo_errors(TILTED_POSE, LIGHTS_OFF, 3, trials, rng)
    model = pose_error_covariance(PARAMS, LIGHTS_OFF, 3, TILTED_POSE)
    low, high = stats.chi2(trials - 1).ppf([0.0005, 0.9995]) / (trials - 1)
    ratios = np.var(errors, axis=0, ddof=1) / np.diag(model)
    assert np.all((low - 0.01 < ratios) & (ratios < high + 0.01)), ratios


@pytest.mark.parametrize("case", CASES, ids=lambda case: f"{case[0]}-lights{case[1]}")
def test_model_reliability_agrees_with_monte_carlo(
    case: tuple[str, int], table: dict, monte_carlo: dict
) -> None:
    """The Gaussian point reliability lies in the 99.9% Wilson interval of 20 000 executions
    (half-width <= 0.01, tighter than the 0.03 agreement asked for)."""
    successes, trials = monte_carlo[case]
    low, high = _wilson(successes, trials, 0.999)
    assert low <= table[case].gaussian <= high


@pytest.mark.parametrize("case", CASES, ids=lambda case: f"{case[0]}-lights{case[1]}")
def test_bounds_never_exceed_the_monte_carlo_upper_limit(
    case: tuple[str, int], table: dict, monte_carlo: dict
) -> None:
    reliability = table[case]
    _, high = _wilson(*monte_carlo[case], 0.95)
    sdp = reliability.chebyshev.probability_lower_bound
    assert sdp <= high
    assert sdp <= reliability.gaussian
    assert reliability.markov <= sdp + 1e-6


def test_model_reproduces_the_table_ordering_and_calibration(table: dict) -> None:
    targets = {("M0", 0): 0.86, ("M1", 0): 0.94, ("M0", 1): 0.69, ("M1", 1): 0.81}
    for case, target in targets.items():
        assert table[case].gaussian == pytest.approx(target, abs=0.015)
    for lights in (LIGHTS_ON, LIGHTS_OFF):
        assert table["M1", lights].gaussian > table["M0", lights].gaussian
        assert table["M1", lights].cost > table["M0", lights].cost
    for algorithm in ("M0", "M1"):
        assert table[algorithm, LIGHTS_ON].gaussian > table[algorithm, LIGHTS_OFF].gaussian
    assert table["M0", LIGHTS_ON].cost == pytest.approx(0.3)
    assert table["M1", LIGHTS_ON].cost == pytest.approx(0.5)


@pytest.mark.parametrize("case", CASES, ids=lambda case: f"{case[0]}-lights{case[1]}")
def test_sdp_is_the_union_of_axis_chebyshev_bounds_at_the_symmetric_pose(
    case: tuple[str, int], table: dict
) -> None:
    """At the nominal pose the error covariance is diagonal (symmetry of the rig and strut).
    The sharp bound is then 1 - sum sigma_i^2 / eps_i^2 (clipped at 0): the union bound holds
    for every law, and masses sigma_i^2 / eps_i^2 at the face centres +-eps_i e_i attain it.
    Depth dominates (the paper's remark on stereo), so this is close to the 1-D Chebyshev
    bound of the z error and vacuous with lights off and N0 frames."""
    reliability = table[case]
    covariance = reliability.covariance_mm_mrad
    sigmas = np.sqrt(np.diag(covariance))
    np.testing.assert_allclose(covariance, np.diag(sigmas**2), atol=1e-9 * sigmas.max() ** 2)
    assert sigmas[2] > 8 * max(sigmas[0], sigmas[1])
    union = max(0.0, 1.0 - np.sum((sigmas / PARAMS.spec_half_widths()) ** 2))
    assert reliability.chebyshev.probability_lower_bound == pytest.approx(union, abs=1e-6)
    assert reliability.markov == pytest.approx(union, abs=1e-9)
    if case == ("M0", LIGHTS_OFF):
        assert union == 0.0


def test_reliability_grows_with_frames_and_cost_is_linear() -> None:
    curve = reliability_curve(PARAMS, LIGHTS_OFF, [1, 2, 4, 8])
    gaussian = [point.gaussian for point in curve]
    assert np.all(np.diff(gaussian) > 0)
    assert [point.cost for point in curve] == pytest.approx([0.1, 0.2, 0.4, 0.8])
    np.testing.assert_allclose(curve[3].covariance_mm_mrad * 8, curve[0].covariance_mm_mrad)


@pytest.mark.parametrize("lights", [LIGHTS_ON, LIGHTS_OFF])
def test_smallest_frames_reaching_a_target(lights: int) -> None:
    target = 0.95
    gaussian_frames = smallest_frames(PARAMS, lights, target)
    assert gaussian_frames is not None
    assert _gaussian_reliability_at(gaussian_frames, lights) >= target
    assert _gaussian_reliability_at(gaussian_frames - 1, lights) < target
    certified = smallest_frames(PARAMS, lights, target, distribution_free=True)
    assert certified is not None and certified > gaussian_frames
    assert smallest_frames(PARAMS, lights, 0.999999, max_frames=16) is None


def _gaussian_reliability_at(frames: int, lights: int) -> float:
    return reliability_curve(PARAMS, lights, [frames])[0].gaussian


def test_reliability_over_random_poses_matches_monte_carlo() -> None:
    """One execution at each of 1500 random poses against the mean point reliability."""
    rng = np.random.default_rng(102)
    poses = []
    successes = 0
    for _ in range(1500):
        center = np.asarray(PARAMS.nominal_strut_center_W) + rng.uniform(-0.1, 0.1, size=3)
        pose = RigidTransform(RollPitchYaw(0.0, 0.0, rng.uniform(-np.pi, np.pi)), center)
        poses.append(pose)
        errors = RIG.monte_carlo_errors(pose, LIGHTS_OFF, PARAMS.frames_m0, 1, rng)
        successes += int(RIG.meets_spec(errors)[0])
    low, high = _wilson(successes, len(poses), 0.999)
    assert low <= reliability_over_poses(PARAMS, "M0", LIGHTS_OFF, poses) <= high


def test_model_reliability_labels_the_algorithm() -> None:
    reliability = model_reliability(PARAMS, "M1", LIGHTS_OFF)
    assert (reliability.algorithm, reliability.frames, reliability.lights) == ("M1", 5, 1)

"""Generic probability bounds (analysis.bounds): the SDP against the classical inequalities, Imhof
against closed forms and Monte Carlo, and the ordering bound <= Gaussian value <= bracket."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from analysis.bounds import (
    _square_roots,
    chebyshev_box_bound,
    chebyshev_polyhedron_bound,
    gaussian_ball_bracket,
    gaussian_ball_probability,
    gaussian_box_probability,
    gaussian_inscribed_box_bound,
    gaussian_inscribed_box_bound_of_box,
    markov_ball_bound,
)

# The SDP optimum is exact up to the interior-point tolerance (CLARABEL ~1e-8).
SDP_TOLERANCE = 1e-6


@pytest.mark.parametrize("k", [1.5, 2.0, 3.0])
def test_sdp_reproduces_two_sided_chebyshev(k: float) -> None:
    bound = chebyshev_box_bound([0.0], [[1.0]], [-k], [k])
    assert bound.probability_lower_bound == pytest.approx(1.0 - 1.0 / k**2, abs=SDP_TOLERANCE)


@pytest.mark.parametrize("k", [0.5, 2.0, 3.0])
def test_sdp_reproduces_cantelli(k: float) -> None:
    bound = chebyshev_box_bound([0.0], [[1.0]], [-np.inf], [k])
    assert bound.probability_lower_bound == pytest.approx(k**2 / (1.0 + k**2), abs=SDP_TOLERANCE)


def test_sdp_is_unit_free() -> None:
    """Metres with millimetre spread and an offset mean: still Chebyshev's 0.75 at k = 2."""
    mean, sigma = 0.77, 2e-3
    bound = chebyshev_box_bound([mean], [[sigma**2]], [mean - 2 * sigma], [mean + 2 * sigma])
    assert bound.probability_lower_bound == pytest.approx(0.75, abs=SDP_TOLERANCE)
    assert bound.solver == "CLARABEL"


def test_sdp_mean_outside_the_set_gives_zero() -> None:
    bound = chebyshev_polyhedron_bound([0.0, 0.0], np.eye(2), [[1.0, 0.0]], [-0.5])
    assert bound.probability_lower_bound == pytest.approx(0.0, abs=SDP_TOLERANCE)


def _random_covariance(rng: np.random.Generator, dimension: int) -> np.ndarray:
    factor = rng.normal(size=(dimension, dimension))
    return factor @ factor.T + 0.1 * np.eye(dimension)


@pytest.mark.parametrize("seed", range(4))
def test_sdp_box_bound_between_union_bound_and_gaussian(seed: int) -> None:
    """Sharp over the moment class: above the union of per-axis Chebyshev bounds, below the
    Gaussian (which belongs to the class)."""
    rng = np.random.default_rng(seed)
    covariance = _random_covariance(rng, 3)
    half_widths = 3.0 * np.sqrt(np.diag(covariance)) * rng.uniform(0.8, 1.5, size=3)
    bound = chebyshev_box_bound(np.zeros(3), covariance, -half_widths, half_widths)
    union = 1.0 - np.sum(np.diag(covariance) / half_widths**2)
    gaussian = gaussian_box_probability(np.zeros(3), covariance, -half_widths, half_widths)
    assert union - SDP_TOLERANCE <= bound.probability_lower_bound <= gaussian


@pytest.mark.parametrize("dimension", [1, 2, 3, 4])
@pytest.mark.parametrize("radius_sq", [0.05, 1.0, 4.0, 15.0])
def test_imhof_isotropic_is_chi_square(dimension: int, radius_sq: float) -> None:
    probability = gaussian_ball_probability(np.eye(dimension), np.sqrt(radius_sq))
    assert probability == pytest.approx(stats.chi2(dimension).cdf(radius_sq), abs=1e-9)


def test_imhof_scaled_noncentral_is_noncentral_chi_square() -> None:
    variance, mean, radius = 2.0, np.array([1.0, 0.5, 0.0]), 3.0
    expected = stats.ncx2(3, mean @ mean / variance).cdf(radius**2 / variance)
    probability = gaussian_ball_probability(variance * np.eye(3), radius, mean)
    assert probability == pytest.approx(expected, abs=1e-9)


def test_imhof_anisotropic_against_monte_carlo() -> None:
    rng = np.random.default_rng(11)
    covariance = np.array([[4.0, 1.0, 0.2], [1.0, 1.0, 0.0], [0.2, 0.0, 0.05]])
    mean = np.array([0.3, -0.2, 0.1])
    radius = 2.5
    samples = rng.multivariate_normal(mean, covariance, size=200_000)
    inside = np.mean(np.sum(samples**2, axis=1) <= radius**2)
    probability = gaussian_ball_probability(covariance, radius, mean)
    standard_error = np.sqrt(probability * (1 - probability) / samples.shape[0])
    assert abs(inside - probability) < 4 * standard_error


def test_imhof_degenerate_axis_adds_its_mean() -> None:
    """A zero-variance axis with mean 1 shrinks the radius 2 ball to a radius sqrt(3) disk."""
    covariance = np.diag([1.0, 1.0, 0.0])
    probability = gaussian_ball_probability(covariance, 2.0, [0.0, 0.0, 1.0])
    assert probability == pytest.approx(stats.chi2(2).cdf(3.0), abs=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_gaussian_bracket_contains_imhof(seed: int) -> None:
    rng = np.random.default_rng(seed)
    covariance = _random_covariance(rng, 3)
    radius = 2.0 * np.sqrt(np.linalg.eigvalsh(covariance).max())
    lower, upper = gaussian_ball_bracket(covariance, radius)
    assert lower <= gaussian_ball_probability(covariance, radius) <= upper


def test_gaussian_bracket_is_exact_in_one_dimension() -> None:
    lower, upper = gaussian_ball_bracket([[4.0]], 3.0)
    assert lower == upper == pytest.approx(stats.chi2(1).cdf(9.0 / 4.0))


def test_markov_ball_bound_is_below_gaussian_and_has_the_mean_term() -> None:
    covariance = np.diag([0.2, 0.1, 0.05])
    mean = np.array([0.1, 0.0, 0.2])
    bound = markov_ball_bound(covariance, 1.5, mean)
    assert bound == pytest.approx(1.0 - (0.35 + 0.05) / 1.5**2)
    assert bound <= gaussian_ball_probability(covariance, 1.5, mean)
    assert markov_ball_bound(covariance, 0.1) == 0.0


def test_gaussian_box_of_independent_axes_is_a_product() -> None:
    sigmas = np.array([1.0, 2.0, 0.5])
    lower, upper = np.array([-1.0, -3.0, -2.0]), np.array([2.0, 1.0, 0.5])
    expected = np.prod(stats.norm.cdf(upper / sigmas) - stats.norm.cdf(lower / sigmas))
    probability = gaussian_box_probability(np.zeros(3), np.diag(sigmas**2), lower, upper)
    assert probability == pytest.approx(expected, abs=1e-5)
    # Mean 1, sigma 2: the interval [0, 3] is [-0.5, 1] standard deviations.
    assert gaussian_box_probability([1.0], [[4.0]], [0.0], [3.0]) == pytest.approx(
        stats.norm.cdf(1.0) - stats.norm.cdf(-0.5)
    )


# --------------------------------------------------------------------------- inscribed boxes


def test_inscribed_box_is_exact_for_an_independent_gaussian_and_its_box() -> None:
    """Diagonal covariance: the whitened box is the box itself, its probability a product."""
    sigmas = np.array([1.0, 2.0, 0.5])
    half_widths = np.array([1.5, 3.0, 1.2])
    bound = gaussian_inscribed_box_bound_of_box(
        np.zeros(3), np.diag(sigmas**2), -half_widths, half_widths
    )
    exact = float(np.prod(2 * stats.norm.cdf(half_widths / sigmas) - 1))
    assert bound.probability == pytest.approx(exact, rel=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_inscribed_box_lies_inside_and_never_exceeds_the_exact_probability(seed: int) -> None:
    rng = np.random.default_rng(seed)
    factor = rng.normal(size=(4, 4))
    covariance = factor @ factor.T + 0.2 * np.eye(4)
    normals = rng.normal(size=(7, 4))
    mean = rng.normal(scale=0.1, size=4)
    offsets = normals @ mean + rng.uniform(1.0, 3.0, size=7)
    bound = gaussian_inscribed_box_bound(mean, covariance, normals, offsets)
    # the box's vertices, mapped back to x, satisfy every face
    roots = _square_roots(covariance)
    samples = rng.multivariate_normal(mean, covariance, size=200_000)
    inside = np.all(samples @ normals.T <= offsets, axis=1).mean()
    assert 0.0 < bound.probability <= inside + 3e-3
    corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * 4)).reshape(4, -1).T * bound.half_widths
    points = mean + corners @ roots[bound.basis].T
    assert np.all(points @ normals.T <= offsets + 1e-9)


def test_inscribed_box_is_zero_when_the_mean_is_outside() -> None:
    bound = gaussian_inscribed_box_bound_of_box([3.0], [[1.0]], [-1.0], [1.0])
    assert bound.probability == 0.0

"""The KL confidence bounds (im_drake.kl_bounds): KL-UCB's bound solves its equation; ESCB-KL's
bound on a product against a brute-force reference, warm-started, and its special cases."""

from __future__ import annotations

from decimal import Decimal
from fractions import Fraction

import numpy as np
import pytest

from im_drake import kl_bounds
from im_drake.kl_bounds import escb_upper, kl_upper
from tests.reference import reference_product_bound


def _problems(size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``size`` random ESCB problems of three factors: means, counts (1 to 2000), levels."""
    rng = np.random.default_rng(3)
    mean = rng.uniform(0.05, 0.99, (size, 3))
    count = np.exp(rng.uniform(0.0, np.log(2000.0), (size, 3)))
    level = np.exp(rng.uniform(np.log(0.01), np.log(8.0), size))
    return mean, count, level


def _exact(mean: np.ndarray, count: np.ndarray, level: np.ndarray) -> np.ndarray:
    """The brute-force bound of each problem."""
    return np.array(
        [reference_product_bound(m, n, v) for m, n, v in zip(mean, count, level, strict=True)]
    )


def test_kl_upper_confidence_bound_solves_its_equation() -> None:
    mean = np.array([0.2, 0.5, 0.9, 1.0])
    count = np.array([10.0, 40.0, 5.0, 3.0])
    level = np.full(4, np.log(50.0))
    upper = kl_upper(mean, count, level)
    assert np.all(upper >= mean)
    inside = upper[:3]
    p = mean[:3]
    kl = p * np.log(p / inside) + (1 - p) * np.log((1 - p) / (1 - inside))
    np.testing.assert_allclose(count[:3] * kl, level[:3], rtol=1e-4)
    assert upper[3] >= 1.0 - 1e-9


def test_kl_upper_without_budget_is_the_mean_and_broadcasts_its_arguments() -> None:
    """A level of 0 leaves no room above the mean: the bound is the mean (Newton's steps only go
    down to the root, never past it). One count and one level for all the means, or one mean
    for many counts, are as the same numbers given for each."""
    rng = np.random.default_rng(1)
    mean = rng.uniform(0.0, 1.0, 400)
    count = np.exp(rng.uniform(0.0, np.log(5000.0), 400))
    np.testing.assert_allclose(kl_upper(mean, count, np.zeros(400)), mean, atol=1e-9)
    each = kl_upper(mean, np.full(400, 40.0), np.full(400, 2.0))
    np.testing.assert_array_equal(kl_upper(mean, np.array(40.0), 2.0), each)
    many = kl_upper(np.full(400, 0.3), count, np.full(400, 2.0))
    np.testing.assert_array_equal(kl_upper(np.array(0.3), count, 2.0), many)


def test_escb_product_bound_spends_one_shared_budget() -> None:
    mean, count, level = _problems(300)
    exact = _exact(mean, count, level)
    bound, multiplier = escb_upper(mean, count, level)
    # The dual value is never below the bound and within its stated 1e-4 above it.
    assert np.all(bound >= exact - 1e-9)
    assert np.all(bound <= exact + 1e-4)
    # Warm-started from the multipliers of a nearby problem: the same guarantee.
    nearby, _ = escb_upper(mean, count * 1.01, level + 0.01, multiplier)
    moved = [
        reference_product_bound(m, 1.01 * n, v + 0.01)
        for m, n, v in zip(mean, count, level, strict=True)
    ]
    assert np.all(nearby >= np.array(moved) - 1e-9)
    assert np.all(nearby <= np.array(moved) + 1e-4)
    # One budget for all the factors, not one per factor: below the product of KL-UCB bounds.
    separate = np.log(kl_upper(mean, count, level[:, None] * np.ones((1, 3)))).sum(axis=1)
    assert np.all(bound < separate - 1e-3)


def test_escb_product_bound_special_cases() -> None:
    mean = np.array([[0.7, 0.4]])
    count = np.array([[30.0, 80.0]])
    level = np.array([np.log(40.0)])
    # One factor: KL-UCB's bound itself.
    single, _ = escb_upper(mean[:, :1], count[:, :1], level)
    np.testing.assert_allclose(
        single, np.log(kl_upper(mean[0, :1], count[0, :1], level)), atol=1e-4
    )
    # A count of 0 is no factor.
    padded, _ = escb_upper(np.array([[0.7, 0.5]]), np.array([[30.0, 0.0]]), level)
    np.testing.assert_allclose(padded, single, atol=1e-9)
    # A factor met twice with n observations is as two factors of n / 2 each.
    twice, _ = escb_upper(mean, count, level, weight=np.array([[2.0, 1.0]]))
    split, _ = escb_upper(np.array([[0.7, 0.7, 0.4]]), np.array([[15.0, 15.0, 80.0]]), level)
    np.testing.assert_allclose(twice, split, atol=2e-4)
    # No budget: the product of the means.
    none, _ = escb_upper(mean, count, np.array([0.0]))
    np.testing.assert_allclose(none, np.log(0.7 * 0.4))


def test_escb_product_bound_stops_at_its_estimated_excess_and_counts_fractional_factors() -> None:
    """Newton stops once the estimated excess of the dual value is below 2e-5 (the estimate is
    accurate near the optimum: the excess found stays below 2.5e-5); a factor observed less than
    once (a discounted count) is still a factor."""
    mean, count, level = _problems(300)
    exact = _exact(mean, count, level)
    bound, _ = escb_upper(mean, count, level)
    assert np.all(bound >= exact - 1e-9) and np.all(bound <= exact + 2.5e-5)
    fractional = np.array([[0.6, 0.5]]), np.array([[0.5, 40.0]]), np.array([1.0])
    bound, _ = escb_upper(*fractional)
    assert bound[0] == pytest.approx(
        reference_product_bound(fractional[0][0], fractional[1][0], 1.0), abs=1e-4
    )
    alone, _ = escb_upper(fractional[0][:, 1:], fractional[1][:, 1:], fractional[2])
    assert bound[0] < alone[0] - 0.05  # the factor observed half a time lowers the product


def _count_evaluations(monkeypatch) -> list[int]:
    """Count the evaluations of the budget, its slope and the log reliability (one a Newton step
    or a bisection step, of all the entries left at once)."""
    evaluations = [0]
    parts = kl_bounds._bound_parts

    def counted(*args):
        evaluations[0] += 1
        return parts(*args)

    monkeypatch.setattr(kl_bounds, "_bound_parts", counted)
    return evaluations


def test_escb_newton_steps_solve_the_dual_without_the_bisection(monkeypatch) -> None:
    """Newton's steps on the log multiplier converge: from a cold start within the six steps (no
    bisection), warm-started from a nearby problem's multipliers within two."""
    mean, count, level = _problems(300)
    evaluations = _count_evaluations(monkeypatch)
    _, multiplier = escb_upper(mean, count, level)
    assert evaluations[0] <= 1 + 6
    evaluations[0] = 0
    escb_upper(mean, count * 1.01, level + 0.01, multiplier)
    assert evaluations[0] <= 1 + 2


def test_escb_bisection_finds_the_bound_from_a_start_newton_cannot_leave(monkeypatch) -> None:
    """Started 20 above the optimum (six Newton steps of at most 2 end 8 short of it): the
    bisection over [-40, 40] gives the bound within its stated accuracy, and a multiplier just
    below the optimum's (the budget it spends at or above the level)."""
    mean, count, level = _problems(20)
    _, cold = escb_upper(mean, count, level)
    evaluations = _count_evaluations(monkeypatch)
    bound, multiplier = escb_upper(mean, count, level, cold + 20.0)
    assert evaluations[0] > 1 + 6  # the bisection ran
    exact = _exact(mean, count, level)
    assert np.all(bound >= exact - 1e-9) and np.all(bound <= exact + 1e-4)
    spent = kl_bounds._bound_parts(
        multiplier, mean, np.log(mean), count, np.log(count), np.ones(count.shape)
    )[0]
    assert np.all(spent >= level) and np.all(spent <= level + 1e-3)


def test_escb_started_far_below_the_optimum_still_gives_the_bound() -> None:
    """Started 20 below the optimum's log multiplier, where the estimated excess (which scales
    with the multiplier) is tiny while the dual value is far above the bound: the long Newton
    step says the start is not the optimum, and the bound is within its stated accuracy."""
    mean, count, level = _problems(20)
    _, cold = escb_upper(mean, count, level)
    bound, _ = escb_upper(mean, count, level, cold - 20.0)
    exact = _exact(mean, count, level)
    assert np.all(bound >= exact - 1e-9) and np.all(bound <= exact + 1e-4)


def test_escb_with_observed_means_of_zero_and_one_is_the_bound_of_the_nearest_inside() -> None:
    """An algorithm that failed (or succeeded) every time it ran has a mean of exactly 0 (1) with
    observations: its bound is finite, that of the mean moved 1e-12 inside (0, 1)."""
    mean = np.array([[0.0, 0.6], [0.0, 0.0], [1.0, 0.0]])
    count = np.array([[10.0, 30.0], [5.0, 8.0], [4.0, 12.0]])
    level = np.array([1.0, 2.0, 0.5])
    bound, _ = escb_upper(mean, count, level)
    inside = np.clip(mean, 1e-12, 1.0 - 1e-12)
    exact = _exact(inside, count, level)
    assert np.all(np.isfinite(bound))
    assert np.all(bound >= exact - 1e-9) and np.all(bound <= exact + 1e-4)


def test_escb_reads_the_level_as_float64_whatever_its_type() -> None:
    """A level given as exact fractions, decimals or in extended precision is that float64 level:
    the same float64 bound and multiplier."""
    mean, count, level = _problems(4)
    bound, multiplier = escb_upper(mean, count, level)
    for given in (
        np.array([Fraction(v) for v in level], dtype=object),
        np.array([Decimal(v) for v in level], dtype=object),
        level.astype(np.longdouble),
    ):
        other, other_multiplier = escb_upper(mean, count, given)
        assert other.dtype == np.float64
        np.testing.assert_array_equal(other, bound)
        np.testing.assert_array_equal(other_multiplier, multiplier)

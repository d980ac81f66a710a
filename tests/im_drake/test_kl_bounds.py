"""The KL confidence bounds (im_drake.kl_bounds): KL-UCB's bound solves its equation; ESCB-KL's
bound on a product against a brute-force reference, warm-started, and its special cases."""

from __future__ import annotations

import numpy as np
import pytest

from im_drake.kl_bounds import escb_upper, kl_upper
from tests.reference import reference_product_bound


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


def test_escb_product_bound_spends_one_shared_budget() -> None:
    rng = np.random.default_rng(3)
    mean = rng.uniform(0.05, 0.99, (300, 3))
    count = np.exp(rng.uniform(0.0, np.log(2000.0), (300, 3)))
    level = np.exp(rng.uniform(np.log(0.01), np.log(8.0), 300))
    exact = np.array(
        [reference_product_bound(m, n, v) for m, n, v in zip(mean, count, level, strict=True)]
    )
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
    rng = np.random.default_rng(3)
    mean = rng.uniform(0.05, 0.99, (300, 3))
    count = np.exp(rng.uniform(0.0, np.log(2000.0), (300, 3)))
    level = np.exp(rng.uniform(np.log(0.01), np.log(8.0), 300))
    exact = np.array(
        [reference_product_bound(m, n, v) for m, n, v in zip(mean, count, level, strict=True)]
    )
    bound, _ = escb_upper(mean, count, level)
    assert np.all(bound >= exact - 1e-9) and np.all(bound <= exact + 2.5e-5)
    fractional = np.array([[0.6, 0.5]]), np.array([[0.5, 40.0]]), np.array([1.0])
    bound, _ = escb_upper(*fractional)
    assert bound[0] == pytest.approx(
        reference_product_bound(fractional[0][0], fractional[1][0], 1.0), abs=1e-4
    )
    alone, _ = escb_upper(fractional[0][:, 1:], fractional[1][:, 1:], fractional[2])
    assert bound[0] < alone[0] - 0.05  # the factor observed half a time lowers the product

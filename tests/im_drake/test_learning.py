"""The learning rules: eq. 2 (recursive reliability), eq. 3-4 (Fu's scheme), and their layout."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from im_drake.learning import FuScheme, Groups, RecursiveMean


def test_recursive_mean_is_the_sample_mean() -> None:
    rng = np.random.default_rng(1)
    z = rng.random((200, 3)) < [0.2, 0.5, 0.9]
    estimates, weights = np.zeros(3), np.zeros(3)
    estimator = RecursiveMean()
    for n, row in enumerate(z, start=1):
        estimator.update(estimates, weights, np.ones(3, dtype=bool), row.astype(float))
        np.testing.assert_allclose(estimates, z[:n].mean(axis=0), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(weights, 200)


def test_forgetting_gives_the_exponentially_weighted_mean() -> None:
    rng = np.random.default_rng(2)
    z = (rng.random(150) < 0.7).astype(float)
    beta = 0.9
    estimates, weights = np.zeros(1), np.zeros(1)
    for value in z:
        RecursiveMean(beta).update(estimates, weights, np.ones(1, dtype=bool), np.array([value]))
    decay = beta ** np.arange(len(z))[::-1]
    assert estimates[0] == pytest.approx((decay * z).sum() / decay.sum(), abs=1e-12)
    assert weights[0] == pytest.approx(decay.sum(), abs=1e-9)


def test_only_observed_estimates_change() -> None:
    estimates, weights = np.array([0.5, 0.25]), np.array([2.0, 4.0])
    RecursiveMean().update(estimates, weights, np.array([True, False]), np.array([1.0, 1.0]))
    np.testing.assert_allclose(estimates, [2 / 3, 0.25])
    np.testing.assert_allclose(weights, [3.0, 4.0])


@pytest.mark.parametrize("forgetting", [0.0, -0.5, 1.5])
def test_forgetting_outside_the_unit_interval_is_rejected(forgetting: float) -> None:
    with pytest.raises(ValueError, match="forgetting factor"):
        RecursiveMean(forgetting)


def test_fu_update_satisfies_the_papers_implicit_equation() -> None:
    """p(N+1) = p(N) + g(N) (lambda - p(N+1)), g(N) = 1/(N+1), for many random cases."""
    rng = np.random.default_rng(3)
    groups = Groups((3,))
    for _ in range(200):
        p = rng.dirichlet(np.ones(3))[:, None]
        costs = rng.random((3, 1))
        n = int(rng.integers(0, 50))
        counts = np.array([[float(n)]])
        before = p.copy()
        FuScheme().update(groups, p, counts, costs, np.array([[True]]))
        lam = (costs == costs.min()).astype(float)
        g = 1.0 / (n + 1)
        np.testing.assert_allclose(p, before + g * (lam - p), atol=1e-14)
        assert counts[0, 0] == n + 1


def test_ties_share_lambda_equally() -> None:
    groups = Groups((4,))
    p = np.full((4, 1), 0.25)
    costs = np.array([[0.3], [0.1], [0.1], [0.5]])
    FuScheme().update(groups, p, np.zeros((1, 1)), costs, np.array([[True]]))
    np.testing.assert_allclose(p[:, 0], [0.125, 0.375, 0.375, 0.125])


def test_all_tied_moves_towards_uniform() -> None:
    """Equal estimates (as at the start): uniform probabilities stay, others move to uniform."""
    groups = Groups((2, 3))
    p = np.array([[0.5], [0.5], [0.2], [0.3], [0.5]])[groups.alternative]
    FuScheme().update(groups, p, np.zeros((2, 1)), np.ones((5, 1)), np.ones((2, 1), dtype=bool))
    expected = [0.5, 0.5, 0.2 + (1 / 3 - 0.2) / 2, 0.3 + (1 / 3 - 0.3) / 2, 0.5 + (1 / 3 - 0.5) / 2]
    np.testing.assert_allclose(p[groups.rows, 0], expected, atol=1e-15)


def test_inactive_automata_do_not_change() -> None:
    groups = Groups((2, 2))
    p = np.full((4, 1), 0.5)
    counts = np.zeros((2, 1))
    costs = np.array([[0.1], [0.1], [0.9], [0.9]])[groups.alternative]
    active = np.array([[False], [True]])
    FuScheme().update(groups, p, counts, costs, active)
    assert counts[:, 0].tolist() == [0.0, 1.0]
    assert p[groups.owner == 0].tolist() == [[0.5], [0.5]]


sizes = st.lists(st.integers(1, 5), min_size=1, max_size=6).map(tuple)


@settings(max_examples=60, deadline=None)
@given(sizes=sizes, seed=st.integers(0, 2**32 - 1), steps=st.integers(1, 40))
def test_probabilities_stay_on_the_simplex(sizes: tuple[int, ...], seed: int, steps: int) -> None:
    rng = np.random.default_rng(seed)
    groups = Groups(sizes)
    runs = 7
    in_caller_order = np.concatenate([rng.dirichlet(np.ones(n), size=runs).T for n in sizes])
    p = in_caller_order[groups.alternative]
    counts = rng.integers(0, 5, size=(len(sizes), runs)).astype(float)
    for _ in range(steps):
        # costs with deliberate ties: few distinct values
        costs = rng.integers(0, 3, size=p.shape) * 0.25 + rng.choice([0.0, 1e-3], size=p.shape)
        active = rng.random((len(sizes), runs)) < 0.7
        FuScheme().update(groups, p, counts, costs, active)
        assert (p >= 0).all()
        np.testing.assert_allclose(groups.total(p), 1.0, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(sizes=sizes, seed=st.integers(0, 2**32 - 1))
def test_groups_reductions_match_a_plain_loop(sizes: tuple[int, ...], seed: int) -> None:
    rng = np.random.default_rng(seed)
    groups = Groups(sizes)
    values = rng.integers(0, 4, size=(sum(sizes), 5)).astype(float)
    in_caller_order = values[groups.rows]
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    for internal, automaton in enumerate(groups.order):
        block = in_caller_order[starts[automaton] : starts[automaton] + sizes[automaton]]
        np.testing.assert_array_equal(groups.minimum(values)[internal], block.min(axis=0))
        np.testing.assert_array_equal(groups.total(values)[internal], block.sum(axis=0))
        first = groups.first_least(values)[groups.rows][
            starts[automaton] : starts[automaton] + sizes[automaton]
        ]
        np.testing.assert_array_equal(first.argmax(axis=0), block.argmin(axis=0))
        assert (first.sum(axis=0) == 1).all()


def test_choose_samples_each_alternative_with_its_probability() -> None:
    groups = Groups((3, 1))
    rng = np.random.default_rng(4)
    runs = 200_000
    p = np.empty((4, runs))
    p[groups.rows] = np.array([[0.2], [0.5], [0.3], [1.0]])
    chosen = groups.choose(p, rng.random((2, runs)))
    assert (groups.total(chosen.astype(float)) == 1).all()
    frequency = chosen[groups.rows].mean(axis=1)
    np.testing.assert_allclose(frequency[:3], [0.2, 0.5, 0.3], atol=4 * np.sqrt(0.25 / runs))
    assert not groups.choose(p[:, :1], np.full((2, 1), 3.0)).any()

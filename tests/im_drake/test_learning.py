"""The learning rules of the probability schemes: eq. 2 (the recursive reliability estimate with
forgetting) and eq. 3-4 (Fu's scheme in its implicit form), on one automaton."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from im_drake.learner import Learner
from im_drake.machine_file import parse_machine
from im_drake.schemes import Fu, Observation, Pursuit

BANDIT = """
[machine]
name = "bandit"
rho = 0.0
[events.a.algorithms.X]
cost = 0.0
reliability = [0.2]
[events.a.algorithms.Y]
cost = 0.0
reliability = [0.5]
[events.a.algorithms.Z]
cost = 0.0
reliability = [0.9]
[grammar]
start = "S"
productions = [{ lhs = "S", rhs = ["a"], p = 1.0 }]
"""


def scheme_of(forgetting: float = 1.0, runs: int = 1, scheme=None):
    learner = Learner(parse_machine(BANDIT), runs, scheme=scheme or Fu(), forgetting=forgetting)
    return learner.scheme


def observe(scheme, slot: int, success: float, runs: int = 1) -> None:
    counts = np.zeros((1, 3, runs))
    scheme.observe(
        Observation(
            0,
            np.zeros(runs, dtype=int),
            np.full(runs, slot),
            np.full(runs, success),
            np.ones(runs, dtype=bool),
            counts,
        )
    )


def test_recursive_mean_is_the_sample_mean() -> None:
    rng = np.random.default_rng(1)
    scheme = scheme_of()
    outcomes = {j: [] for j in range(3)}
    for _ in range(200):
        j = int(rng.integers(3))
        z = float(rng.random() < [0.2, 0.5, 0.9][j])
        observe(scheme, j, z)
        outcomes[j].append(z)
    for j, seen in outcomes.items():
        assert scheme.estimate()[0, 0, j, 0] == pytest.approx(np.mean(seen), abs=1e-12)


def test_forgetting_gives_the_exponentially_weighted_mean() -> None:
    z = (np.random.default_rng(2).random(150) < 0.7).astype(float)
    beta = 0.9
    scheme = scheme_of(beta)
    for value in z:
        observe(scheme, 0, value)
    decay = beta ** np.arange(len(z))[::-1]
    assert scheme.estimate()[0, 0, 0, 0] == pytest.approx((decay * z).sum() / decay.sum())
    assert scheme._weight[0, 0, 0, 0] == pytest.approx(decay.sum(), abs=1e-9)
    assert scheme.estimate()[0, 0, 1, 0] == 0.0  # unobserved: R(0) = 0


def test_fu_update_satisfies_the_papers_implicit_equation() -> None:
    """p(N+1) = p(N) + g(N) (lambda - p(N+1)), g(N) = 1/(N+1), with lambda on the least J."""
    rng = np.random.default_rng(3)
    scheme = scheme_of()
    for n in range(200):
        before = scheme.probability()[0, 0, :, 0].copy()
        observe(scheme, int(rng.integers(3)), float(rng.random() < 0.5))
        after = scheme.probability()[0, 0, :, 0]
        cost = 1.0 - scheme.estimate()[0, 0, :, 0]
        lam = (cost == cost.min()) / (cost == cost.min()).sum()
        np.testing.assert_allclose(after, before + (lam - after) / (n + 1), atol=1e-12)
        assert after.min() >= 0.0 and after.sum() == pytest.approx(1.0, abs=1e-12)


def test_ties_share_lambda_equally() -> None:
    scheme = scheme_of()
    observe(scheme, 0, 0.0)  # every estimate 0: all three tied
    np.testing.assert_allclose(scheme.probability()[0, 0, :, 0], [1 / 3] * 3, atol=1e-12)
    observe(scheme, 2, 1.0)  # Z alone least: p moves 1/3 of the way to it (N = 1)
    np.testing.assert_allclose(scheme.probability()[0, 0, :, 0], [2 / 9, 2 / 9, 5 / 9], atol=1e-12)


def test_pursuit_keeps_a_constant_gain() -> None:
    scheme = scheme_of(scheme=Pursuit(gain=0.5))
    observe(scheme, 2, 1.0)
    observe(scheme, 2, 1.0)
    np.testing.assert_allclose(
        scheme.probability()[0, 0, :, 0], [1 / 12, 1 / 12, 5 / 6], atol=1e-12
    )


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10**6), steps=st.integers(1, 60), forgetting=st.floats(0.5, 1.0))
def test_probabilities_stay_on_the_simplex(seed: int, steps: int, forgetting: float) -> None:
    rng = np.random.default_rng(seed)
    scheme = scheme_of(forgetting, runs=4)
    for _ in range(steps):
        observe(scheme, int(rng.integers(3)), float(rng.random() < 0.5), runs=4)
    p = scheme.probability()[0, 0]
    assert p.min() >= 0.0
    np.testing.assert_allclose(p.sum(axis=0), 1.0, atol=1e-12)

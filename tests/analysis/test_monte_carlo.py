"""Monte Carlo reliability (analysis.monte_carlo): Wilson intervals, seeding across workers, faults
as failures."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import norm

from analysis.monte_carlo import Proportion, monte_carlo
from im_drake.environment import Outcome

PROBABILITY = {"low": 0.3, "high": 0.9, "broken": 0.5}


def bernoulli_trials():
    def trial(case, rng):
        if case == "broken" and rng.random() < 0.5:
            raise RuntimeError("IK failed")
        u = rng.random()
        return Outcome(success=bool(u < PROBABILITY[case]), error=u)

    return trial


def test_wilson_interval_matches_its_closed_form() -> None:
    p = Proportion(successes=87, trials=100)
    z = norm.ppf(0.975)
    n, phat = 100, 0.87
    centre = (phat + z**2 / (2 * n)) / (1 + z**2 / n)
    half = z / (1 + z**2 / n) * math.sqrt(phat * (1 - phat) / n + z**2 / (4 * n**2))
    assert p.interval() == pytest.approx((centre - half, centre + half), abs=1e-12)
    assert p.contains(0.8) and not p.contains(0.95)


def test_estimates_cover_the_truth_and_do_not_depend_on_workers() -> None:
    cases = list(PROBABILITY)
    serial = monte_carlo(bernoulli_trials, cases, trials=400, seed=3, workers=1)
    parallel = monte_carlo(bernoulli_trials, cases, trials=400, seed=3, workers=2, chunk=33)
    assert serial == parallel
    assert serial["low"].contains(0.3) and serial["high"].contains(0.9)
    broken = serial["broken"]
    assert broken.faults > 100 and broken.contains(0.25)
    assert serial["high"].mean_error == pytest.approx(0.5, abs=0.05)


def test_other_seed_other_numbers() -> None:
    a = monte_carlo(bernoulli_trials, ["low"], trials=200, seed=1)["low"]
    b = monte_carlo(bernoulli_trials, ["low"], trials=200, seed=2)["low"]
    assert a != b and np.isfinite(a.mean_error)


def test_monte_carlo_intervals_are_the_same_wilson_values() -> None:
    assert Proportion(7, 10).interval() == pytest.approx((0.396778, 0.892209), abs=1e-6)
    assert Proportion(0, 10).interval() == pytest.approx((0.0, 0.277533), abs=1e-6)
    assert Proportion(0, 0).interval() == (0.0, 1.0)

"""Kullback-Leibler confidence bounds on Bernoulli reliabilities, the numeric solvers of the
optimistic schemes (:mod:`im_drake.schemes`): :func:`kl_upper`, KL-UCB's upper confidence bound
of one reliability (Garivier and Cappe, 2011), and :func:`escb_upper`, ESCB-KL's bound on a
product of reliabilities under one shared budget (Combes, Talebi, Proutiere and Lelarge, 2015).
Both are vectorised over any leading axes.
"""

from __future__ import annotations

import numpy as np

from im_drake.workspace import Workspace


def kl_upper(
    mean: np.ndarray,
    count: np.ndarray,
    level: np.ndarray,
    steps: int = 5,
    work: Workspace | None = None,
) -> np.ndarray:
    """The largest ``x >= mean`` with ``count * KL(mean, x) <= level`` (Bernoulli KL).

    Newton's method in ``u = -log(1 - x)``, where ``count * KL(mean, x(u))`` is convex and nearly
    linear, from Pinsker's bound ``mean + sqrt(level / (2 count))`` (at or beyond the root), so the
    iterates decrease monotonically to the root within a few steps. With ``work`` the iterates
    live in its buffers (the result too: copy it before the next call with the same ``work``).
    """
    work = work or Workspace()
    shape = np.broadcast_shapes(mean.shape, count.shape, np.shape(level))
    eps = 1e-12
    p = np.clip(mean, eps, 1.0 - eps, out=work("kl.p", shape))
    q = np.subtract(1.0, p, out=work("kl.q", shape))
    floor = np.negative(p, out=work("kl.floor", shape))
    np.negative(np.log1p(floor, out=floor), out=floor)  # -log(1 - p)
    u = np.multiply(count, 2.0, out=work("kl.u", shape))
    np.divide(level, u, out=u)
    np.sqrt(u, out=u)
    u += p
    np.minimum(u, 1.0 - eps, out=u)
    np.negative(np.log1p(np.negative(u, out=u), out=u), out=u)
    x, f, t = work("kl.x", shape), work("kl.f", shape), work("kl.t", shape)
    rising = work("kl.rising", shape, bool)
    for _ in range(steps):
        np.negative(np.expm1(np.negative(u, out=x), out=x), out=x)  # x = 1 - exp(-u)
        # f = count * (p * log(p / x) + q * (u - floor)) - level
        np.log(np.divide(p, x, out=f), out=f)
        f *= p
        np.subtract(u, floor, out=t)
        t *= q
        f += t
        f *= count
        f -= level
        # slope = count * (q - p * (1 - x) / x)
        np.subtract(1.0, x, out=t)
        t *= p
        t /= x
        np.subtract(q, t, out=t)
        t *= count
        np.greater(f, 0.0, out=rising)
        np.maximum(t, eps, out=t)
        np.divide(f, t, out=f)
        np.subtract(u, f, out=f)
        np.maximum(f, floor, out=f)
        np.copyto(u, f, where=rising)
    np.negative(np.expm1(np.negative(u, out=x), out=x), out=x)
    return np.maximum(x, mean, out=x)


def _bound_parts(
    s: np.ndarray,
    p: np.ndarray,
    log_p: np.ndarray,
    share: np.ndarray,
    log_share: np.ndarray,
    weight: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Budget spent, its slope ``-d/ds`` and ``sum_i weight_i log x_i`` at the log multiplier
    ``s``, for factors of ``share = count / weight`` observations per occurrence."""
    log_u = s[..., None] + log_share
    u = np.exp(log_u)
    one_u = 1.0 + u
    one_up = 1.0 + u * p
    log_one_u = np.log(one_u)
    log_x = np.log(one_up) - log_one_u
    q = 1.0 - p
    spent = weight * share
    budget = (spent * (p * (log_p - log_x) + q * (log_one_u - log_u))).sum(axis=-1)
    slope = (spent * q / (one_up * one_u)).sum(axis=-1)
    return budget, slope, (weight * log_x).sum(axis=-1)


def escb_upper(
    mean: np.ndarray,
    count: np.ndarray,
    level: np.ndarray,
    start: np.ndarray | None = None,
    weight: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The largest ``sum_i weight_i log x_i`` subject to ``sum_i count_i KL(mean_i, x_i) <=
    level``, the factors ``i`` along the last axis (``count_i = 0``: no factor; ``weight``: how
    often factor ``i`` occurs, 1 by default): ESCB-KL's optimistic log reliability of a product
    (Combes, Talebi, Proutiere and Lelarge, 2015), within ``1e-4`` above it. Returns it with the
    log Lagrange multiplier ``s`` that attains it, the ``start`` of a nearby problem (the next
    iteration's).

    By Lagrange duality the bound is ``min over lambda >= 0`` of ``D(lambda) = lambda level +
    sum_i max_x [weight_i log x - lambda count_i KL(mean_i, x)]``; each inner maximiser is ``x_i
    = (1 + u_i mean_i) / (1 + u_i)`` with ``u_i = lambda count_i / weight_i``, and the budget
    ``g`` it spends is decreasing and convex in ``s = log lambda``. Every ``D(lambda)`` is at or
    above the bound (weak duality), by about ``(g - level)^2 lambda / (2 |dg/ds|)`` near the
    optimum. From ``start`` (0 without one), Newton steps on ``s`` (each at most 2) on the
    entries whose estimated excess is above ``2e-5`` or whose next step is longer than 1
    (bisection over ``[-40, 40]`` for any left after six), then the dual value. A level of 0
    gives the means' product.
    """
    eps = 1e-12
    factor = count > 0
    weight = np.ones(count.shape) if weight is None else np.where(factor, weight, 1.0)
    # A missing factor as a certain one (mean 1 - eps, one observation): it spends and adds ~0.
    p = np.where(factor, np.clip(mean, eps, 1.0 - eps), 1.0 - eps)
    share = np.where(factor, count, 1.0) / weight
    factors = (p, np.log(p), share, np.log(share), weight)
    level = np.asarray(level, dtype=float)
    spends = level > 0.0
    s = np.zeros(level.shape) if start is None else np.where(spends, start, 0.0)
    budget, slope, log_r = _bound_parts(s, *factors)

    def excess(at: tuple[np.ndarray, ...]) -> np.ndarray:
        """Not yet solved: the estimated excess is above the accuracy, or Newton's next step is
        longer than 1 (far from the optimum, where the estimate, which scales with the
        multiplier, can be tiny below it while the dual value is far above the bound)."""
        gap = budget[at] - level[at]
        step = gap / np.maximum(slope[at], eps)
        return (gap * step * np.exp(s[at]) / 2.0 > 2e-5) | (np.abs(step) > 1.0)

    unsolved = spends.copy()
    unsolved[spends] = excess(np.nonzero(spends))
    for _ in range(6):
        if not unsolved.any():
            break
        at = np.nonzero(unsolved)
        s[at] += np.clip((budget[at] - level[at]) / np.maximum(slope[at], eps), -2.0, 2.0)
        budget[at], slope[at], log_r[at] = _bound_parts(s[at], *(f[at] for f in factors))
        unsolved[at] = excess(at)
    if unsolved.any():
        at = np.nonzero(unsolved)
        low, high = np.full(len(at[0]), -40.0), np.full(len(at[0]), 40.0)
        while (high - low).max() > 1e-6:
            middle = 0.5 * (low + high)
            over = _bound_parts(middle, *(f[at] for f in factors))[0] > level[at]
            low, high = np.where(over, middle, low), np.where(over, high, middle)
        s[at] = low
        budget[at], slope[at], log_r[at] = _bound_parts(low, *(f[at] for f in factors))
    dual = log_r + np.exp(s) * (level - budget)
    return np.where(spends, dual, (weight * factors[1]).sum(axis=-1)), s

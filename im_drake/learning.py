"""Learning automata and reliability estimators: the two small interfaces the HLSA learns through.

Both work in place on arrays laid out ``[alternative, run]``: the alternatives of all automata of
one level stacked along axis 0 (in the order :class:`Groups` describes), independent runs along
axis 1. Reductions over an automaton's alternatives are segment reductions along axis 0, each
vectorised over the runs, so one implementation serves thousands of vectorised table runs and a
single Drake run alike.

:class:`LearningConfig` bundles how an HLSA learns: the scheme and the estimator, whether it
observes the environment state, its propagation rule and its Coordination keying.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np


class Groups:
    """The alternatives of several automata stacked along axis 0, laid out for speed.

    Automata are kept largest first (``order[i]`` is the caller's index of internal automaton
    ``i``) and their alternatives slot-major: rows ``blocks[j]`` hold slot ``j`` of automata
    ``0 .. counts[j]-1``, so a minimum over each automaton is a few operations on contiguous blocks
    and sums are one small matrix product. ``alternative[row]`` is the caller's flat index
    (automaton by automaton, alternatives in order) of each row; ``rows`` is its inverse.
    """

    def __init__(self, sizes: tuple[int, ...]) -> None:
        if not sizes or min(sizes) < 1:
            raise ValueError(f"every automaton needs at least one alternative, got {sizes}")
        self.sizes = tuple(int(n) for n in sizes)
        self.order = np.argsort(-np.array(self.sizes), kind="stable")
        self.sorted_sizes = np.array(self.sizes)[self.order]
        self.counts = [int((self.sorted_sizes > j).sum()) for j in range(self.sorted_sizes[0])]
        offsets = np.concatenate([[0], np.cumsum(self.counts)]).astype(int)
        self.blocks = [slice(offsets[j], offsets[j + 1]) for j in range(len(self.counts))]
        self.owner = np.concatenate([np.arange(n) for n in self.counts])
        """Internal automaton of each row."""
        self.slot = np.concatenate([np.full(n, j) for j, n in enumerate(self.counts)])
        """Position of each row's alternative within its automaton."""
        first = np.concatenate([[0], np.cumsum(self.sizes)[:-1]])
        self.alternative = first[self.order][self.owner] + self.slot
        self.rows = np.argsort(self.alternative)
        self.membership = (self.owner[None, :] == np.arange(len(sizes))[:, None]).astype(float)
        """``[automaton, row]`` 1 where the row belongs to the automaton: sums are products."""
        same = self.owner[:, None] == self.owner[None, :]
        self._running = (same & (self.slot[None, :] <= self.slot[:, None])).astype(float)
        last = self.slot == (self.sorted_sizes - 1)[self.owner]
        self._upper_bonus = last.astype(float)[:, None]

    def minimum(self, values: np.ndarray) -> np.ndarray:
        """Per-automaton minimum ``[automaton, run]`` of ``values[row, run]``."""
        out = values[self.blocks[0]].copy()
        for block, n in zip(self.blocks[1:], self.counts[1:], strict=True):
            np.minimum(out[:n], values[block], out=out[:n])
        return out

    def total(self, values: np.ndarray) -> np.ndarray:
        """Per-automaton sum ``[automaton, run]`` of ``values[row, run]`` (floats)."""
        return self.membership @ values

    def spread(self, per_automaton: np.ndarray) -> np.ndarray:
        """Repeat ``per_automaton[automaton, run]`` onto each of its rows."""
        return per_automaton[self.owner]

    def cumulative(self, values: np.ndarray) -> np.ndarray:
        """Running sum over each automaton's alternatives, in slot order, ``[row, run]``."""
        return self._running @ values

    def least(self, costs: np.ndarray) -> np.ndarray:
        """``1.0`` on every alternative of least cost in its automaton (ties all marked), else 0."""
        marks = np.empty_like(costs)
        return np.less_equal(costs, self.spread(self.minimum(costs)), out=marks)

    def first_least(self, costs: np.ndarray) -> np.ndarray:
        """``1.0`` on the first alternative (lowest slot) of least cost in its automaton, else 0."""
        least = self.least(costs)
        least *= self._running @ least < 1.5
        return least

    def choose(self, probabilities: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        """Sample one alternative per automaton and run: a one-hot boolean ``[row, run]``.

        Inverse-CDF sampling with ``uniforms[automaton, run]`` in [0, 1): alternative ``j`` is
        chosen when ``F(j-1) <= u < F(j)``. The last alternative's upper bound is raised by 1, so
        that rounding in the cumulative sum never leaves an automaton without a choice; a uniform
        of 3 or more chooses nothing (used to mask automata that are not executed).
        """
        cumulative = self.cumulative(probabilities)
        u = self.spread(uniforms)
        return (u >= cumulative - probabilities) & (u < cumulative + self._upper_bonus)


class LearningScheme(Protocol):
    """Updates the action probabilities of a level's automata from the current cost estimates."""

    def update(
        self,
        groups: Groups,
        probabilities: np.ndarray,
        counts: np.ndarray,
        costs: np.ndarray,
        active: np.ndarray,
    ) -> None:
        """Update ``probabilities[row, run]`` and ``counts[automaton, run]`` in place.

        Only automata with ``active[automaton, run]`` change. ``counts`` is each automaton's
        number of updates so far (the paper's N_i), ``costs`` every alternative's estimated J.
        """


class ReliabilityEstimator(Protocol):
    """Updates reliability estimates from success/failure observations."""

    def update(
        self,
        estimates: np.ndarray,
        weights: np.ndarray,
        observed: np.ndarray,
        successes: np.ndarray,
    ) -> None:
        """Update ``estimates`` and ``weights`` in place where ``observed`` (bool, same shape).

        ``successes`` (same shape) is the paper's z in {0, 1}, read only where observed.
        """


@dataclass(frozen=True)
class FuScheme:
    """Fu's stochastic-approximation scheme (paper eq. 3-4) in its implicit form.

    ``p(N+1) = p(N) + g(N) (lambda(N) - p(N+1))`` with ``g(N) = 1/(N+1)``, i.e. explicitly
    ``p(N+1) = p(N) + (lambda - p(N)) / (N+2)``. ``lambda`` is 1 for the alternative of least
    estimated cost; alternatives tied for the least cost (equal estimates, as at the start) share
    it equally. Each update is a convex combination of two points of the simplex, so the
    probabilities stay on it.
    """

    def reinforcement(self, groups: Groups, costs: np.ndarray) -> np.ndarray:
        """Fu's ``lambda``: 1 on the least-cost alternative, shared equally among ties."""
        least = groups.least(costs)
        return least / groups.spread(groups.total(least))

    def update(
        self,
        groups: Groups,
        probabilities: np.ndarray,
        counts: np.ndarray,
        costs: np.ndarray,
        active: np.ndarray,
    ) -> None:
        step = self.reinforcement(groups, costs)
        step -= probabilities
        step *= groups.spread(active / (counts + 2.0))
        probabilities += step
        counts += active


@dataclass(frozen=True)
class RecursiveMean:
    """The recursive sample mean of the successes (paper eq. 2), with an optional forgetting factor.

    With ``forgetting = beta`` in (0, 1] the weight decays by ``beta`` per observation:
    ``W(N+1) = beta W(N) + 1`` and ``R(N+1) = R(N) + (z - R(N)) / W(N+1)``; ``beta = 1`` is eq. 2
    (``W = N``). Estimates start at ``R(0) = 0``.
    """

    forgetting: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 < self.forgetting <= 1.0:
            raise ValueError(f"forgetting factor must be in (0, 1], got {self.forgetting!r}")

    def update(
        self,
        estimates: np.ndarray,
        weights: np.ndarray,
        observed: np.ndarray,
        successes: np.ndarray,
    ) -> None:
        updated = weights * self.forgetting
        updated += 1.0
        np.copyto(weights, updated, where=observed)
        estimates += observed * (successes - estimates) / updated


Propagation = Literal["best", "expected"]
Coordination = Literal["event", "task"]


@dataclass(frozen=True)
class LearningConfig:
    """How the machine learns.

    ``observed``: the machine knows the environment state (one automata set per state) or not (one
    shared set). ``propagation``: an event's R and C are those of the algorithm currently rated best
    (``"best"``, docs/design.md's rule; ties to the first in file order) or the probability-weighted
    means (``"expected"``). ``coordination``: one Coordination automaton per event, or per
    (task, event) (see :class:`~im_drake.layout.MachineLayout`). ``compiled``: run
    :meth:`HLSA.step_table <im_drake.hlsa.HLSA.step_table>` as the numba kernel of
    :mod:`im_drake.accelerated` when it can (same numbers, faster); False keeps the numpy
    iteration.
    """

    observed: bool = False
    propagation: Propagation = "best"
    coordination: Coordination = "event"
    scheme: LearningScheme = field(default_factory=FuScheme)
    estimator: ReliabilityEstimator = field(default_factory=RecursiveMean)
    compiled: bool = True

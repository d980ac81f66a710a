"""The reliability-cost Pareto front of a machine's designs, by Storm's multi-objective check.

:func:`pareto_front` builds the MDP of :func:`analysis.prism.prism_mdp` and asks Storm for
``multi(Pmax=? [F "success"], R{"cost"}min=? [F "done"])``; :func:`plot_pareto_front` draws the
front with every design and the J-optimal one.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import stormpy

from analysis.prism import prism_mdp
from analysis.storm import build_model
from im_drake.design import (
    Design,
    Per,
    ReliabilitySource,
)
from im_drake.machine import Machine

if TYPE_CHECKING:
    from matplotlib.axes import Axes

PARETO_QUERY = 'multi(Pmax=? [F "success"], R{"cost"}min=? [F "done"])'


@dataclass(frozen=True)
class ParetoFront:
    """The vertices of the reliability-cost Pareto front, by increasing cost.

    The front is convex (Storm's multi-objective schedulers may randomise); each vertex is a
    deterministic design. Between vertices, the front is the straight segment joining them.
    """

    reliability: np.ndarray
    cost: np.ndarray
    seconds: float

    def max_reliability(self, cost: float) -> float:
        """The highest reliability achievable at expected cost ``cost`` (-inf below the least)."""
        if cost < self.cost[0]:
            return -np.inf
        return float(np.interp(cost, self.cost, self.reliability))

    def covers(self, reliability: float, cost: float, tolerance: float = 1e-9) -> bool:
        """True when the point (cost, reliability) is on the front or dominated by it."""
        return reliability <= self.max_reliability(cost + tolerance) + tolerance


def pareto_front(
    machine: Machine,
    state: str | int,
    source: ReliabilitySource | None = None,
    *,
    per: Per = "event",
    precision: float = 1e-9,
) -> ParetoFront:
    """Storm's ``multi(Pmax=? [F "success"], R{"cost"}min=? [F "done"])`` front of ``state``
    (designs scored with each occurrence in its context)."""
    started = time.perf_counter()
    program, model = build_model(prism_mdp(machine, state, source, per=per))
    environment = stormpy.environments.default(model)
    environment.modelchecker().multi().precision = stormpy.Rational(repr(precision))
    prop = stormpy.parse_properties(PARETO_QUERY, program)[0]
    result = stormpy.model_checking(model, prop, environment=environment)
    # Vertices come as (reliability, cost); keep the non-dominated ones, by increasing cost.
    points = sorted(
        ((float(c), float(r)) for r, c in result.get_under_approximation().vertices),
        key=lambda point: (point[0], -point[1]),
    )
    vertices: list[tuple[float, float]] = []
    for cost, reliability in points:
        if not vertices or reliability > vertices[-1][1]:
            vertices.append((cost, reliability))
    return ParetoFront(
        reliability=np.array([r for _, r in vertices]),
        cost=np.array([c for c, _ in vertices]),
        seconds=time.perf_counter() - started,
    )


def plot_pareto_front(
    front: ParetoFront,
    designs: Sequence[Design],
    rho: float,
    ax: Axes | None = None,
) -> Axes:
    """Plot every design, the Pareto front and the J-optimal design for ``rho`` with its iso-J
    line ``R = 1 - J* + rho * C``; returns the axes (a new pyplot figure when ``ax`` is None)."""
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots()
    best = min(designs, key=lambda d: 1.0 - d.reliability + rho * d.cost)
    best_objective = 1.0 - best.reliability + rho * best.cost
    ax.scatter(
        [d.cost for d in designs],
        [d.reliability for d in designs],
        s=14,
        color="0.6",
        label="designs",
        zorder=2,
    )
    ax.plot(front.cost, front.reliability, "o-", color="tab:blue", label="Pareto front", zorder=3)
    span = np.array([min(d.cost for d in designs), max(d.cost for d in designs)])
    ax.plot(
        span,
        1.0 - best_objective + rho * span,
        "--",
        color="tab:red",
        linewidth=1,
        label=f"J = {best_objective:.3f} (rho = {rho:g})",
    )
    ax.scatter([best.cost], [best.reliability], marker="*", s=180, color="tab:red", zorder=4)
    ax.annotate(
        best.label,
        (best.cost, best.reliability),
        textcoords="offset points",
        xytext=(6, -12),
        fontsize=8,
    )
    ax.set_xlabel("cost C")
    ax.set_ylabel("reliability R")
    ax.legend(loc="lower right", fontsize=8)
    return ax

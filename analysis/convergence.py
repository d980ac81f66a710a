"""Learned against off-line optimal: does each run's learned argmin equal the optimum, from when?

A run's *learned argmin* at iteration t is, at every automaton, the alternative of least estimated
J. It equals the off-line optimum when, along the optimal design's derivation, every conflict set's
least-J production is the optimal one and every event of the optimal task has the optimal
algorithm as its least-J alternative (with Coordination automata keyed by task, the automata of
the optimal task). Ties count as a match only if the optimal alternative is among the least.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from im_drake.design import Design
from im_drake.experiment import ExperimentResult


@dataclass(frozen=True)
class Convergence:
    """Per iteration, the fraction of runs whose learned argmin is the optimum; per run, the first
    iteration from which it stays so (``None``: not by the end)."""

    fraction: np.ndarray  # [iteration]
    settled_from: tuple[int | None, ...]  # per run, iteration counted from 1

    @property
    def final_fraction(self) -> float:
        return float(self.fraction[-1])

    def settled_fraction(self) -> float:
        return sum(s is not None for s in self.settled_from) / len(self.settled_from)

    def median_settling(self) -> float | None:
        settled = [s for s in self.settled_from if s is not None]
        return float(np.median(settled)) if settled else None


def optimal_alternatives(result: ExperimentResult, optimum: Design) -> list[tuple[list[int], int]]:
    """Per decision of the optimum: (the decision's alternative indices, the optimal one)."""
    machine = result.machine
    alternatives = result.alternatives
    by_decision: dict[str, list[int]] = {}
    for i, alternative in enumerate(alternatives):
        by_decision.setdefault(alternative.decision, []).append(i)
    suffix = f" @ {optimum.task}" if result.settings.coordination == "task" else ""
    decisions = []
    for index in optimum.task.productions:
        production = machine.grammar.productions[index]
        members = by_decision[production.lhs]
        decisions.append(
            (members, next(i for i in members if alternatives[i].name == str(production)))
        )
    for event_id, algorithm in optimum.algorithm_per_event.items():
        members = by_decision[event_id + suffix]
        decisions.append((members, next(i for i in members if alternatives[i].name == algorithm)))
    return [(members, best) for members, best in decisions if len(members) > 1]


def convergence(result: ExperimentResult, state: int, optimum: Design) -> Convergence:
    """Compare every run's learned argmin in ``state`` with ``optimum`` (needs trajectories)."""
    if result.trajectories is None:
        raise ValueError("the experiment kept no trajectories: run it with keep_trajectories=True")
    state_set = state if result.settings.observed else 0
    cost = result.trajectories[:, 1, state_set]  # [iteration, alternative, run]
    matches = np.ones((cost.shape[0], cost.shape[-1]), dtype=bool)
    for members, best in optimal_alternatives(result, optimum):
        matches &= cost[:, best] <= cost[:, members].min(axis=1)
    fraction = matches.mean(axis=1)
    settled = []
    for run in range(matches.shape[1]):
        failing = np.flatnonzero(~matches[:, run])
        if len(failing) == 0:
            settled.append(1)
        elif failing[-1] == matches.shape[0] - 1:
            settled.append(None)
        else:
            settled.append(int(failing[-1]) + 2)
    return Convergence(fraction=fraction, settled_from=tuple(settled))

"""Learned against off-line optimal: does each run's learned argmin equal the optimum, from when?

A run's *learned argmin* at iteration t is, at every automaton, the alternative of least estimated
J. It equals the off-line optimum when, along the optimal design's derivation, every conflict set's
least-J production is the optimal one and every event of the optimal task has the optimal
algorithm as its least-J alternative (with Coordination automata keyed by task, the automata of
the optimal task). Ties count as a match only if the optimal alternative is among the least.

When designs are nearly tied (with the lights on, the Drake machine's stereo M0 and M1 designs
are a few thousandths apart in J, well inside the Monte Carlo's uncertainty), "the optimum" may
be a set: :func:`convergence` takes several designs and counts a run whose learned argmin is any
of them; :func:`near_optimal` gives the designs within a tolerance of the least J.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from im_drake.design import Design
from im_drake.experiment import ExperimentResult


@dataclass(frozen=True)
class Convergence:
    """Per iteration, the fraction of runs whose learned argmin is the optimum; per run, the first
    iteration from which it stays so (``None``: not by the end)."""

    matches: np.ndarray  # [iteration, run]: the run's learned argmin is the optimum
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

    def settling(self) -> str:
        """In words: the fraction of runs settled and the median iteration they settled from,
        or that no run settled."""
        median = self.median_settling()
        if median is None:
            return "no run settled"
        return f"{self.settled_fraction():.2f} settled, from iteration {median:g} (median)"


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


def near_optimal(designs: Sequence[Design], tolerance: float) -> list[Design]:
    """The designs whose J is within ``tolerance`` of the least (``designs`` in any order)."""
    if tolerance < 0:
        raise ValueError(f"tolerance must be >= 0, got {tolerance}")
    least = min(design.objective for design in designs)
    return [design for design in designs if design.objective <= least + tolerance]


def convergence(
    result: ExperimentResult, state: int, optimum: Design | Sequence[Design]
) -> Convergence:
    """Compare every run's learned argmin in ``state`` with ``optimum`` (one design, or a set of
    them: a run matches when its learned argmin is any of them); needs trajectories."""
    if result.trajectories is None:
        raise ValueError("the experiment kept no trajectories: run it with keep_trajectories=True")
    designs = [optimum] if isinstance(optimum, Design) else list(optimum)
    if not designs:
        raise ValueError("no optimal design to compare with")
    state_set = state if result.settings.observed else 0
    cost = result.trajectories[:, 1, state_set]  # [iteration, alternative, run]
    matches = np.zeros((cost.shape[0], cost.shape[-1]), dtype=bool)
    for design in designs:
        design_matches = np.ones_like(matches)
        for members, best in optimal_alternatives(result, design):
            design_matches &= cost[:, best] <= cost[:, members].min(axis=1)
        matches |= design_matches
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
    return Convergence(matches=matches, fraction=fraction, settled_from=tuple(settled))

"""A plain, one-run-at-a-time implementation of the iteration of ``docs/design.md`` ("One
iteration, precisely"), written for reading.

Scalar Python over dictionaries, one environment call per event, no vectorisation: the oracle that
the batched :class:`~im_drake.learner.Learner` with Fu's scheme is tested against (same process,
same distributions) and a baseline of ``benchmarks/bench_hlsa.py``. It implements Fu's scheme
with the recursive mean (and forgetting factor), "best" propagation, one shared or one per-state
automata set. Also ESCB-KL's bound on a product by brute force (:func:`reference_product_bound`),
the oracle of :func:`im_drake.kl_bounds.escb_upper`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from im_drake.experiment import ExperimentSettings
from im_drake.machine import Machine


@dataclass
class _Automaton:
    probabilities: list[float]
    updates: int = 0

    def sample(self, rng: np.random.Generator) -> int:
        u, running = rng.random(), 0.0
        for index, p in enumerate(self.probabilities):
            running += p
            if u < running:
                return index
        return len(self.probabilities) - 1

    def reinforce(self, costs: list[float]) -> None:
        """Fu's scheme, explicit form of the implicit eq. 3: ties share lambda."""
        least = min(costs)
        winners = [j for j, c in enumerate(costs) if c == least]
        step = 1.0 / (self.updates + 2)
        for j in range(len(self.probabilities)):
            target = 1.0 / len(winners) if j in winners else 0.0
            self.probabilities[j] += step * (target - self.probabilities[j])
        self.updates += 1


@dataclass
class _Estimate:
    value: float = 0.0
    weight: float = 0.0
    count: int = 0


@dataclass
class _AutomataSet:
    events: dict[str, _Automaton] = field(default_factory=dict)
    conflict_sets: dict[str, _Automaton] = field(default_factory=dict)
    estimates: dict[tuple[str, str], _Estimate] = field(default_factory=dict)


class ReferenceHLSA:
    """One run of the HLSA against the machine file's reliabilities (the table environment)."""

    def __init__(self, machine: Machine, settings: ExperimentSettings, seed: int) -> None:
        self.machine = machine
        self.settings = settings
        self.rng = np.random.default_rng(seed)
        self.tasks = machine.grammar.tasks()
        n_sets = len(machine.states) if settings.observed else 1
        self.sets = [self._fresh_set() for _ in range(n_sets)]

    def _fresh_set(self) -> _AutomataSet:
        grammar = self.machine.grammar
        automata = _AutomataSet()
        for event in self.machine.events:
            n = len(event.algorithms)
            automata.events[event.id] = _Automaton([1.0 / n] * n)
            for algorithm in event.algorithms:
                automata.estimates[(event.id, algorithm.name)] = _Estimate()
        for lhs in grammar.nonterminals:
            automata.conflict_sets[lhs] = _Automaton(
                [grammar.productions[i].p for i in grammar.conflict_set(lhs)]
            )
        return automata

    def cost(self, automata: _AutomataSet, event_id: str, name: str, price: float) -> float:
        return 1.0 - automata.estimates[(event_id, name)].value + self.machine.rho * price

    def step(self, state: int) -> tuple[str, ...]:
        """One iteration in environment ``state``; returns the task's events."""
        machine, grammar = self.machine, self.machine.grammar
        automata = self.sets[state if self.settings.observed else 0]
        nonterminals = set(grammar.nonterminals)

        # 1. walk the grammar
        passed, events, symbol = [], [], grammar.start
        while symbol is not None:
            members = grammar.conflict_set(symbol)
            rhs = grammar.productions[members[automata.conflict_sets[symbol].sample(self.rng)]].rhs
            passed.append(symbol)
            symbol = rhs[-1] if rhs[-1] in nonterminals else None
            events.extend(rhs[:-1] if symbol else rhs)

        # 2. execute the events in order, learning after each
        for event_id in events:
            event = machine.event(event_id)
            automaton = automata.events[event_id]
            algorithm = event.algorithms[automaton.sample(self.rng)]
            success = self.rng.random() < algorithm.reliability[state]
            estimate = automata.estimates[(event_id, algorithm.name)]
            estimate.weight = self.settings.forgetting * estimate.weight + 1.0
            estimate.value += (float(success) - estimate.value) / estimate.weight
            estimate.count += 1
            automaton.reinforce(
                [self.cost(automata, event_id, a.name, a.cost) for a in event.algorithms]
            )

        # 3. bottom-up propagation and the Organization update
        task_cost = [self._task_cost(automata, task.events) for task in self.tasks]
        for lhs in passed:
            costs = []
            for index in grammar.conflict_set(lhs):
                costs.append(
                    min(
                        (
                            c
                            for task, c in zip(self.tasks, task_cost, strict=True)
                            if index in task.productions
                        ),
                        default=math.inf,
                    )
                )
            automata.conflict_sets[lhs].reinforce(costs)
        return tuple(events)

    def _task_cost(self, automata: _AutomataSet, events: tuple[str, ...]) -> float:
        reliability, cost = 1.0, 0.0
        for event_id in events:
            event = self.machine.event(event_id)
            costs = [self.cost(automata, event_id, a.name, a.cost) for a in event.algorithms]
            best = event.algorithms[costs.index(min(costs))]
            reliability *= automata.estimates[(event_id, best.name)].value
            cost += best.cost
        return 1.0 - reliability + self.machine.rho * cost


def kl(p: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Bernoulli Kullback-Leibler divergence ``KL(p, x)``."""
    return p * np.log(p / x) + (1 - p) * np.log((1 - p) / (1 - x))


def reference_product_bound(mean: np.ndarray, count: np.ndarray, level: float) -> float:
    """ESCB-KL's bound by brute force: bisection to machine precision on the shared multiplier
    of the optimality conditions ``x_i = (1 + u_i p_i) / (1 + u_i)``, ``u_i = lambda n_i``."""
    low, high = -60.0, 60.0
    for _ in range(200):
        middle = 0.5 * (low + high)
        u = np.exp(middle) * count
        x = (1 + u * mean) / (1 + u)
        low, high = (middle, high) if (count * kl(mean, x)).sum() > level else (low, middle)
    u = np.exp(high) * count
    return float(np.log((1 + u * mean) / (1 + u)).sum())

"""A machine as dense arrays for the learning schemes: automata keyed by event, task or context.

The Coordination level has one automaton per *key* of an event: the event alone (``"event"``, the
paper's), the (task, event) pair (``"task"``), or the event's learning key given its context
(``"context"``: e.g. the grasp after the prior pose and the grasp after stereo learn apart; an
event without a context has one automaton). Which automaton serves an occurrence can depend on
the algorithm an earlier occurrence of the same task ran (the context's *source*), so it is
tabulated per (task, position, slot chosen at the source position).

Arrays are dense and padded: ``[automaton, slot]`` for the algorithms of each automaton (``valid``
marks real slots), ``[conflict set, slot]`` for the productions of each conflict set, ``[task,
position]`` for the occurrences of each task (``event_of`` is -1 after a task's end). See
docs/design.md, "Contexts".
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from im_drake.machine import NO_CONTEXT, Machine, Task

Keying = Literal["event", "task", "context"]
"""What the Coordination automata (and their reliability statistics) are keyed by."""

KEYINGS: tuple[str, ...] = ("event", "task", "context")


@dataclass(frozen=True)
class Automaton:
    """One Coordination automaton: an event and the key its statistics are kept under."""

    event: int
    key: str
    """``""`` (by event), the task's events (by task), or the learning key of the context."""
    label: str
    """``e2``, ``e2 @ e3 e4 e1 e2 e4 e1`` (by task) or ``e2 [stereo]`` (by context)."""


class Hierarchy:
    """Index arrays of a machine for the batched schemes (built once per machine and keying)."""

    def __init__(self, machine: Machine, keying: Keying = "context") -> None:
        if keying not in KEYINGS:
            raise ValueError(f"keying must be one of {', '.join(KEYINGS)}, got {keying!r}")
        self.machine = machine
        self.keying = keying
        grammar = machine.grammar
        self.tasks: tuple[Task, ...] = grammar.tasks()
        events = machine.events
        self.slots = max(len(e.algorithms) for e in events)
        S = self.slots
        T = len(self.tasks)
        L = int(machine.task_table.lengths.max())
        self.length = L

        automata: dict[tuple[int, str], int] = {}
        labels: list[Automaton] = []

        def automaton(event: int, key: str) -> int:
            if (event, key) not in automata:
                automata[(event, key)] = len(labels)
                event_id = events[event].id
                label = (
                    event_id
                    if not key
                    else f"{event_id} @ {key}"
                    if keying == "task"
                    else f"{event_id} [{key}]"
                )
                labels.append(Automaton(event, key, label))
            return automata[(event, key)]

        if keying == "event":
            for k in range(len(events)):
                automaton(k, "")
        elif keying == "context":
            for k, event in enumerate(events):
                for key in event.context.learned_keys if event.context else ("",):
                    automaton(k, key)

        self.fine_contexts = max(len(e.context_values) for e in events)
        """The largest number of context values of an event (the truth table's width)."""
        if keying == "task":
            self._by_task(automaton)
        else:
            self._by_event_or_context(automata)
        self.automata: tuple[Automaton, ...] = tuple(labels)
        A = len(labels)
        self.sizes = np.array([len(events[a.event].algorithms) for a in labels])
        self.valid = np.arange(S)[None, :] < self.sizes[:, None]
        """``[automaton, slot]``: a real algorithm."""
        cost = np.zeros((A, S))
        for i, a in enumerate(labels):
            for j, algorithm in enumerate(events[a.event].algorithms):
                cost[i, j] = algorithm.cost
        self.cost = cost
        """Algorithm cost ``C`` per ``[automaton, slot]`` (0 on padding)."""
        self.weighted_cost = machine.rho * cost
        """``rho C`` per ``[automaton, slot]``."""
        self.padding_cost = np.where(self.valid, 0.0, np.inf)
        """0 on real slots, +inf on padding: added to a J so that padding is never least."""
        self.event_cost = np.zeros((len(events), S))
        """Algorithm cost ``C`` per ``[event, slot]``."""
        for k, event in enumerate(events):
            for j, algorithm in enumerate(event.algorithms):
                self.event_cost[k, j] = algorithm.cost

        # -- the Organization level ------------------------------------------------------------
        nonterminals = grammar.nonterminals
        sets = [grammar.conflict_set(x) for x in nonterminals]
        self.conflict_sizes = np.array([len(s) for s in sets])
        M = int(self.conflict_sizes.max())
        self.production_slot = np.zeros(len(grammar.productions), dtype=int)
        self.production_set = np.zeros(len(grammar.productions), dtype=int)
        for n, members in enumerate(sets):
            for j, p in enumerate(members):
                self.production_set[p] = n
                self.production_slot[p] = j
        self.production_valid = np.arange(M)[None, :] < self.conflict_sizes[:, None]
        self.initial_production_probability = np.zeros((len(sets), M))
        for p, production in enumerate(grammar.productions):
            self.initial_production_probability[self.production_set[p], self.production_slot[p]] = (
                production.p
            )
        D = machine.task_table.productions.shape[1]
        self.task_productions = np.full((T, D), -1)
        """File index of each production of a task's derivation, -1 after its end."""
        self.passes = np.zeros((T, len(sets)), dtype=bool)
        """``[task, conflict set]``: the derivation passes through the conflict set."""
        self.through = np.zeros((len(sets), M, T), dtype=bool)
        """``[conflict set, slot, task]``: the production is in the task's derivation."""
        used = machine.task_table.productions
        task, step = np.nonzero(used >= 0)
        production = used[task, step]
        self.task_productions[task, step] = production
        self.passes[task, self.production_set[production]] = True
        self.through[self.production_set[production], self.production_slot[production], task] = True

        self._alive: list[np.ndarray | None] = [
            (self.event_of[:, p] >= 0) if (self.event_of[:, p] >= 0).any() else None
            for p in range(L)
        ]
        self._static = [
            bool((self.automaton_of[:, p, :] == self.automaton_of[:, p, :1]).all())
            for p in range(L)
        ]
        """Positions whose automaton does not depend on an earlier choice in any task."""

    def _by_event_or_context(self, automata: dict[tuple[int, str], int]) -> None:
        """``event_of``, ``source_position``, ``automaton_of`` and ``context_of`` in numpy from
        the machine's task arrays, when the automata (by event or by context) all exist already."""
        machine = self.machine
        events = machine.events
        table = machine.task_table
        self.event_of = table.events
        """Event index ``[task, position]``, -1 after the task's end."""
        alive = (self.event_of >= 0)[:, :, None]
        event = np.maximum(self.event_of, 0)
        if machine.has_contexts:
            self.source_position = machine.occurrence_sources
            row, values = machine.context_lookup
            source = self.source_position
            source_event = np.where(
                source >= 0, np.take_along_axis(event, np.maximum(source, 0), axis=1), -1
            )
            context = values[
                row[event][:, :, None], source_event[:, :, None], np.arange(self.slots)
            ]
        else:
            self.source_position = np.full(self.event_of.shape, -1)
            context = np.zeros((*self.event_of.shape, self.slots), dtype=np.int64)
        self.context_of = np.where(alive, context, 0)
        """Index of the occurrence's context value (in ``event.context_values``) given the slot
        chosen at the source position ``[task, position, slot]``."""
        by_value = np.zeros((len(events), self.fine_contexts), dtype=np.int64)
        for k, e in enumerate(events):
            for c, value in enumerate(e.context_values):
                key = (
                    "" if self.keying == "event" or e.context is None else e.context.learned[value]
                )
                by_value[k, c] = automata[(k, key)]
        self.automaton_of = np.where(alive, by_value[event[:, :, None], self.context_of], 0)
        """Automaton serving ``(task, position)`` given the slot chosen at the source position."""

    def _by_task(self, automaton: Callable[[int, str], int]) -> None:
        """The arrays of :meth:`_by_event_or_context` for automata keyed by (task, event), which
        are numbered as the tasks first reach them."""
        events = self.machine.events
        event_index = {e.id: k for k, e in enumerate(events)}
        T, L, S = len(self.tasks), self.length, self.slots
        self.event_of = np.full((T, L), -1)
        self.source_position = np.full((T, L), -1)
        self.automaton_of = np.zeros((T, L, S), dtype=int)
        self.context_of = np.zeros((T, L, S), dtype=int)
        for d, task in enumerate(self.tasks):
            for position, event_id in enumerate(task.events):
                k = event_index[event_id]
                event = events[k]
                self.event_of[d, position] = k
                context = event.context
                source = -1
                if context is not None:
                    sources = set(context.sources)
                    source = next(
                        (p for p in range(position - 1, -1, -1) if task.events[p] in sources), -1
                    )
                self.source_position[d, position] = source
                for slot in range(S):
                    if context is None:
                        value = NO_CONTEXT
                    elif source < 0:
                        value = context.otherwise or NO_CONTEXT
                    else:
                        source_event = events[event_index[task.events[source]]]
                        chosen = source_event.algorithms[
                            min(slot, len(source_event.algorithms) - 1)
                        ]
                        value = context.value_of(source_event.id, chosen.name)
                    self.context_of[d, position, slot] = event.context_values.index(value)
                    self.automaton_of[d, position, slot] = automaton(k, str(task))

    @property
    def decisions(self) -> tuple[str, ...]:
        """The label of every automaton, then the left-hand side of every conflict set."""
        return tuple(a.label for a in self.automata) + self.machine.grammar.nonterminals

    def alternatives(self) -> list[tuple[str, str, str]]:
        """``(level, decision, alternative)`` of every recorded alternative: each automaton's
        algorithms in file order, then every production in file order."""
        events = self.machine.events
        rows = [
            ("coordination", a.label, algorithm.name)
            for a in self.automata
            for algorithm in events[a.event].algorithms
        ]
        rows += [("organization", p.lhs, str(p)) for p in self.machine.grammar.productions]
        return rows

    def flat_index(self) -> tuple[np.ndarray, np.ndarray]:
        """``(automaton, slot)`` index arrays of the recorded algorithm alternatives, in order."""
        pairs = [(i, j) for i, size in enumerate(self.sizes) for j in range(size)]
        return np.array([i for i, _ in pairs]), np.array([j for _, j in pairs])

    def truth(self, reliability: dict[tuple[str, str, str], float]) -> np.ndarray:
        """``[event, context value, slot]`` true reliabilities from ``(event, algorithm, context
        value) -> R`` (as :func:`im_drake.design.conditional_reliabilities` gives for one state)."""
        events = self.machine.events
        table = np.zeros((len(events), self.fine_contexts, self.slots))
        for k, event in enumerate(events):
            for c, value in enumerate(event.context_values):
                for j, algorithm in enumerate(event.algorithms):
                    table[k, c, j] = reliability[(event.id, algorithm.name, value)]
        return table

    # -- propagation event -> task -> production -----------------------------------------------

    def propagate(
        self, reliability: np.ndarray, weights: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Estimated J of every task ``[task, run]`` and the slot each occurrence takes
        ``[task, position, run]`` (-1 after the end), from ``reliability[automaton, slot, run]``.

        ``weights`` None: each automaton's algorithm of least ``1 - R + rho C`` (ties: first in
        file order; docs/design.md's "best" rule), walking each task in order so that an occurrence
        whose automaton depends on an earlier choice is rated with the automaton that choice
        selects. ``weights[automaton, slot, run]`` (probabilities): the weighted means of R and C
        instead (the "expected" rule); contexts then follow the most probable source slot.
        """
        runs = reliability.shape[-1]
        J = 1.0 - reliability + (self.weighted_cost + self.padding_cost)[:, :, None]
        best = np.argmin(J, axis=1)  # [automaton, run]
        if weights is not None:
            event_r = (weights * reliability).sum(axis=1)
            event_c = (weights * self.weighted_cost[:, :, None]).sum(axis=1)
            best = np.argmax(np.where(self.valid[:, :, None], weights, -1.0), axis=1)
        else:
            columns = np.arange(runs)
            event_r = reliability[np.arange(len(self.automata))[:, None], best, columns]
            event_c = self.weighted_cost[np.arange(len(self.automata))[:, None], best]
        automata, chosen = self.walk(best)
        T = self.event_of.shape[0]
        task_r = np.ones((T, runs))
        task_c = np.zeros((T, runs))
        columns = np.arange(runs)[None, :]
        for position in range(self.length):
            alive = self._alive[position]
            if alive is None:
                break
            k = np.maximum(automata[:, position], 0)  # [task, run]
            if alive.all():
                task_r *= event_r[k, columns]
                task_c += event_c[k, columns]
            else:
                task_r *= np.where(alive[:, None], event_r[k, columns], 1.0)
                task_c += np.where(alive[:, None], event_c[k, columns], 0.0)
        return 1.0 - task_r + task_c, chosen

    def _automaton_at(self, position: int, chosen: np.ndarray) -> np.ndarray:
        """The automaton serving ``position`` of every task ``[task, run]``, given the slots
        ``chosen[task, position, run]`` of the occurrences before it (read only where alive)."""
        T, _, runs = chosen.shape
        if self._static[position]:
            return np.broadcast_to(self.automaton_of[:, position, :1], (T, runs))
        tasks = np.arange(T)[:, None]
        source = self.source_position[:, position]
        source_slot = np.maximum(
            chosen[tasks, np.maximum(source, 0)[:, None], np.arange(runs)[None, :]], 0
        )
        source_slot[source < 0] = 0
        return self.automaton_of[tasks, position, source_slot]

    def walk(self, best: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every task walked with each automaton's slot ``best[automaton, run]``: the automaton
        serving each occurrence and the slot it takes, both ``[task, position, run]`` (-1 after
        the task's end); the slots are :meth:`propagate`'s for the same choices."""
        T, L = self.event_of.shape
        runs = best.shape[1]
        automata = np.full((T, L, runs), -1)
        chosen = np.full((T, L, runs), -1)
        columns = np.arange(runs)[None, :]
        for position in range(L):
            alive = self._alive[position]
            if alive is None:
                break
            serving = self._automaton_at(position, chosen)
            automata[:, position] = np.where(alive[:, None], serving, -1)
            chosen[:, position] = np.where(alive[:, None], best[serving, columns], -1)
        return automata, chosen

    def production_costs(self, task_cost: np.ndarray) -> np.ndarray:
        """Each production's J ``[conflict set, slot, run]``: the least J of the tasks through it
        (+inf on padding)."""
        through = np.where(self.through[:, :, :, None], task_cost[None, None], np.inf)
        return through.min(axis=2)

    def task_probability(self, production_probability: np.ndarray) -> np.ndarray:
        """Probability of walking to each task ``[task, run]`` from ``[set, slot, run]``."""
        runs = production_probability.shape[-1]
        flat = production_probability[self.production_set, self.production_slot]  # [prod, run]
        padded = np.concatenate([flat, np.ones((1, runs))])
        return padded[self.task_productions].prod(axis=1)

    def occurrence(
        self, tasks: np.ndarray, position: int, slots: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """What serves ``position`` of each run's task, given the slots executed before it
        (``slots[position, run]``, -1 where not executed): ``(event, alive, automaton, context)``
        per run (event -1 and alive False after the task's end)."""
        columns = np.arange(tasks.shape[0])
        event = self.event_of[tasks, position]
        source = self.source_position[tasks, position]
        source_slot = np.maximum(np.where(source >= 0, slots[np.maximum(source, 0), columns], 0), 0)
        return (
            event,
            event >= 0,
            self.automaton_of[tasks, position, source_slot],
            self.context_of[tasks, position, source_slot],
        )

    def true_cost(
        self, truth: np.ndarray, tasks: np.ndarray, slots: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """True reliability and J ``[run]`` of the designs ``tasks[run]`` with ``slots[position,
        run]``, each occurrence scored in its own context from ``truth[event, context, slot]``."""
        runs = tasks.shape[0]
        reliability = np.ones(runs)
        cost = np.zeros(runs)
        for position in range(self.length):
            event = self.event_of[tasks, position]
            alive = event >= 0
            if not alive.any():
                break
            source = self.source_position[tasks, position]
            source_slot = np.where(source >= 0, slots[np.maximum(source, 0), np.arange(runs)], 0)
            context = self.context_of[tasks, position, np.maximum(source_slot, 0)]
            slot = np.maximum(slots[position], 0)
            k = np.maximum(event, 0)
            reliability *= np.where(alive, truth[k, context, slot], 1.0)
            cost += np.where(alive, self.machine.rho * self.event_cost[k, slot], 0.0)
        return reliability, 1.0 - reliability + cost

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

import copy
import itertools
import math
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from im_drake.machine import NO_CONTEXT, Machine, MachineError, Task
from im_drake.workspace import Workspace

Keying = Literal["event", "task", "context"]
"""What the Coordination automata (and their reliability statistics) are keyed by."""

KEYINGS: tuple[str, ...] = ("event", "task", "context")

Propagation = Literal["best", "expected"]
"""An automaton's R and C in a design: its least-J algorithm's, or the probability-weighted
means (docs/design.md, "Bottom-up propagation")."""

VALUE_KEYING = "value"
"""One automaton per (event, context value), the learning pools ignored: the keying of the
off-line optimum (:func:`im_drake.design.optimal_design`), whose reliabilities are given per
value."""

MAX_DESIGN_ROWS = 1 << 22
"""The most design rows (a task with an algorithm fixed at each of its decision sources) a
hierarchy lists; a machine with more is refused when its hierarchy is built."""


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

    def __init__(
        self, machine: Machine, keying: Keying = "context", *, rho: float | None = None
    ) -> None:
        if keying not in (*KEYINGS, VALUE_KEYING):
            raise ValueError(f"keying must be one of {', '.join(KEYINGS)}, got {keying!r}")
        self.machine = machine
        self.keying = keying
        self.rho = machine.rho if rho is None else float(rho)
        """The weight of the cost in ``J = 1 - R + rho C`` (the machine's unless given)."""
        self.local = False
        """True for :meth:`without_decisions`'s hierarchy (the previous rule)."""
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
        elif keying == VALUE_KEYING:
            for k, event in enumerate(events):
                for key in event.context_values if event.context else ("",):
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
        self.weighted_cost = self.rho * cost
        """``rho C`` per ``[automaton, slot]``."""
        self.padding_cost = np.where(self.valid, 0.0, np.inf)
        """0 on real slots, +inf on padding: added to a J so that padding is never least."""
        self.cost_offset = 1.0 + self.weighted_cost + self.padding_cost
        """``1 + rho C`` per ``[automaton, slot]`` (+inf on padding): an algorithm's estimated J
        is ``cost_offset - R``."""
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

        events_per_task = np.zeros((T, len(events) + 1), dtype=np.int64)
        np.add.at(events_per_task, (np.arange(T)[:, None], self.event_of), 1)
        self.rounds = int(events_per_task[:, :-1].max())
        self.draw_row = np.argsort(np.argsort(-self.sizes, kind="stable"), kind="stable")
        """The row of each automaton in an iteration's draws (:meth:`Learner.step_table`): the
        automata with the most algorithms first, ties in order."""
        """The most occurrences of one event in a task: an automaton serves at most this many
        positions of a task (the rounds of :meth:`Learner.step_table`'s draws)."""
        self._list_designs()
        self._offset = (self.weighted_cost + self.padding_cost)[:, :, None]
        """``rho C`` on real slots, +inf on padding ``[automaton, slot, 1]``: ``J = 1 - R + it``."""
        self._slot_base = (np.arange(A) * self.slots)[:, None]
        """The flat index of each automaton's first slot in ``[automaton, slot]`` arrays."""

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
                if self.keying == "event" or e.context is None:
                    key = ""
                elif self.keying == VALUE_KEYING:
                    key = value
                else:
                    key = e.context.learned[value]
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

    # -- the designs decisions choose among ----------------------------------------------------

    def _list_designs(self) -> None:
        """The *design rows*: every task once per assignment of algorithms to its decision
        sources (docs/design.md, "Decisions for what follows").

        A position *decides* when the algorithm run there selects the automaton of a later
        occurrence of the task (its context's source, in a keying that tells the values apart).
        A row fixes a slot at every deciding position; every other occurrence of the row is then
        served by one known automaton, which takes its own least-J algorithm (or the fixed slot,
        when the automaton is one of the row's deciding ones). Rows are in file order: tasks in
        order, then the deciding slots in order, the earliest position varying slowest. Without
        deciding positions there is one row per task, with nothing fixed.
        """
        T, L = self.event_of.shape
        S = self.slots
        alive = self.event_of >= 0
        sizes = np.array([len(e.algorithms) for e in self.machine.events])
        size_at = np.where(alive, sizes[np.maximum(self.event_of, 0)], 1)  # [task, position]
        source = self.source_position
        source_size = np.take_along_axis(size_at, np.maximum(source, 0), axis=1)
        real = np.arange(S)[None, None, :] < source_size[:, :, None]
        varies = ((self.automaton_of != self.automaton_of[:, :, :1]) & real).any(axis=2)
        varies &= (source >= 0) & alive
        decides = np.zeros((T, L), dtype=bool)
        task, position = np.nonzero(varies)
        decides[task, source[task, position]] = True
        self.decides = decides
        """``[task, position]``: the algorithm run there selects a later occurrence's automaton."""
        base = np.where(alive, self.automaton_of[:, :, 0], -1)
        branching = np.flatnonzero(decides.any(axis=1))
        if branching.size == 0:
            self.row_task = np.arange(T)
            self.row_automaton = base
            self.row_fixed = np.full((T, L), -1)
            self.task_rows = np.arange(T)[:, None]
        else:
            self._branch(decides, size_at, base)
        self._fixed_at = (self.row_fixed >= 0).any(axis=0)
        # (row, automaton, slot) of every automaton a row fixes, grouped by (automaton, slot)
        row, position = np.nonzero(self.row_fixed >= 0)
        key = self.row_automaton[row, position] * S + self.row_fixed[row, position]
        pairs = np.unique(np.stack([key, row]), axis=1)  # sorted by key, then row
        keys, starts = np.unique(pairs[0], return_index=True)
        self._pair_rows = pairs[1]
        self._pair_starts = starts
        self._pair_automaton, self._pair_slot = np.divmod(keys, S)
        self.deciding = np.zeros(len(self.automata), dtype=bool)
        """``[automaton]``: the automaton serves a deciding position of some task."""
        self.deciding[self._pair_automaton] = True
        self.deciding_automata = np.flatnonzero(self.deciding)
        """The deciding automata, in order (the rows of :meth:`Decisions.alternative_cost`)."""

    def without_decisions(self) -> Hierarchy:
        """This hierarchy with the previous, local rule: every automaton, a context source too,
        takes its own least-J algorithm as the task is walked, so that each task is rated by the
        one row whose fixed slots are those algorithms (a scheme's ``local=1``, for
        comparison)."""
        local = copy.copy(self)
        local.local = True
        local.deciding = np.zeros(len(self.automata), dtype=bool)
        local.deciding_automata = np.zeros(0, dtype=np.int64)
        empty = np.zeros(0, dtype=np.int64)  # no algorithm is rated by the designs through it
        local._pair_rows = local._pair_starts = local._pair_automaton = local._pair_slot = empty
        return local

    def _branch(self, decides: np.ndarray, size_at: np.ndarray, base: np.ndarray) -> None:
        """The design rows of a machine with deciding positions (:meth:`_list_designs`)."""
        T, L = self.event_of.shape
        source = self.source_position
        lengths = (self.event_of >= 0).sum(axis=1)
        task_of: list[int] = []
        automata_of: list[np.ndarray] = []
        fixed_of: list[np.ndarray] = []
        rows_of_task: list[list[int]] = []
        unfixed = np.full(L, -1)
        for d in range(T):
            if not decides[d].any():
                rows_of_task.append([len(task_of)])
                task_of.append(d)
                automata_of.append(base[d])
                fixed_of.append(unfixed)
                continue
            positions = np.flatnonzero(decides[d]).tolist()
            n = int(lengths[d])
            mine = []
            for branch in itertools.product(*(range(size_at[d, p]) for p in positions)):
                chosen = dict(zip(positions, branch, strict=True))
                automata = np.full(L, -1)
                for p in range(n):
                    automata[p] = self.automaton_of[d, p, chosen.get(int(source[d, p]), 0)]
                slot_of: dict[int, int] = {}
                if any(slot_of.setdefault(int(automata[p]), j) != j for p, j in chosen.items()):
                    continue  # one automaton at two deciding positions with two slots
                fixed = np.full(L, -1)
                for p in range(n):
                    fixed[p] = slot_of.get(int(automata[p]), -1)
                mine.append(len(task_of))
                task_of.append(d)
                automata_of.append(automata)
                fixed_of.append(fixed)
                if len(task_of) > MAX_DESIGN_ROWS:
                    raise MachineError(
                        f"machine {self.machine.name!r}: its tasks have more than "
                        f"{MAX_DESIGN_ROWS} assignments of their context sources (task "
                        f"'{self.tasks[d]}' has {math.prod(size_at[d, p] for p in positions)}); "
                        f"declare fewer contexts, or pool their values under 'learn'"
                    )
            rows_of_task.append(mine)
        self.row_task = np.array(task_of)
        self.row_automaton = np.array(automata_of)
        self.row_fixed = np.array(fixed_of)
        width = max(len(rows) for rows in rows_of_task)
        self.task_rows = np.full((T, width), -1)
        """``[task, branch]``: the task's design rows in order (-1 after the last)."""
        for d, rows in enumerate(rows_of_task):
            self.task_rows[d, : len(rows)] = rows

    def decide(
        self,
        values: np.ndarray,
        weights: np.ndarray | None = None,
        work: Workspace | None = None,
    ) -> Decisions:
        """Every design row rated with ``values[automaton, slot, run]`` (index reliabilities: a
        draw, an optimistic value, a point estimate or the truth), as :class:`Decisions`.

        An occurrence a row does not fix takes its automaton's algorithm of least
        ``1 - R + rho C`` (ties: the first in file order; docs/design.md's "best" rule), or with
        ``weights[automaton, slot, run]`` (probabilities) the weighted means of R and C (the
        "expected" rule; the walk then follows the most probable slot). A row's ``R`` is the
        product of its occurrences' R in task order, its ``C`` their sum, its J ``1 - R + C``.
        ``work`` holds the work arrays and the rows' J (they stay valid until its next use).
        """
        work = work or Workspace()
        values = np.ascontiguousarray(values)
        A, S, runs = values.shape
        local = np.subtract(1.0, values, out=work("decide.local", (A, S, runs)))
        local += self._offset
        best = np.argmin(local, axis=1, out=work("decide.best", (A, runs), np.intp))
        if weights is not None:
            event_r = (weights * values).sum(axis=1)
            event_c = (weights * self.weighted_cost[:, :, None]).sum(axis=1)
            best = np.argmax(np.where(self.valid[:, :, None], weights, -1.0), axis=1)
        else:
            slot = np.add(best, self._slot_base, out=work("decide.slot", (A, runs), np.intp))
            event_c = np.take(self.weighted_cost, slot, out=work("decide.event_c", (A, runs)))
            slot *= runs  # the flat index of [automaton, best, run] in values
            slot += np.arange(runs)
            event_r = np.take(values, slot, out=work("decide.event_r", (A, runs)))
        rows = len(self.row_task)
        row_r = work("decide.row_r", (rows, runs))
        row_r.fill(1.0)
        row_c = work("decide.row_c", (rows, runs))
        row_c.fill(0.0)
        here_r = work("decide.here_r", (rows, runs))
        here_c = work("decide.here_c", (rows, runs))
        for position in range(self.length):
            automata = self.row_automaton[:, position]
            live = automata >= 0
            if not live.any():
                break
            k = np.maximum(automata, 0)
            np.take(event_r, k, axis=0, out=here_r)
            np.take(event_c, k, axis=0, out=here_c)
            if self._fixed_at[position]:
                fixed = self.row_fixed[:, position]
                held = np.flatnonzero(fixed >= 0)
                here_r[held] = values[k[held], fixed[held]]
                here_c[held] = self.weighted_cost[k[held], fixed[held]][:, None]
            if not live.all():
                here_r[~live] = 1.0
                here_c[~live] = 0.0
            row_r *= here_r
            row_c += here_c
        row_cost = np.subtract(1.0, row_r, out=row_r)
        row_cost += row_c
        return Decisions(self, values, best, row_cost)

    def production_costs(
        self, task_cost: np.ndarray, out: np.ndarray | None = None, work: Workspace | None = None
    ) -> np.ndarray:
        """Each production's J ``[conflict set, slot, run]``: the least J of the tasks through it
        (+inf on padding); written into ``out`` when given, the work array in ``work``."""
        N, M, T = self.through.shape
        runs = task_cost.shape[-1]
        through = (work or Workspace())("production_costs", (N, M, T, runs))
        through.fill(np.inf)
        np.copyto(through, task_cost[None, None], where=self.through[:, :, :, None])
        return np.min(through, axis=2, out=out)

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
            cost += np.where(alive, self.rho * self.event_cost[k, slot], 0.0)
        return reliability, 1.0 - reliability + cost


_BUILT: dict[tuple[int, str, float], Hierarchy] = {}


def hierarchy_of(
    machine: Machine, keying: Keying = "context", rho: float | None = None
) -> Hierarchy:
    """The hierarchy of ``machine`` for ``keying`` (and ``rho``), built once per machine object
    while it lives: the learner, the off-line optimum and the report share it (a hierarchy is
    never changed after it is built)."""
    weight = machine.rho if rho is None else float(rho)
    if keying == VALUE_KEYING and not machine.has_contexts:
        keying = "context"  # the same automata, one per event: the learner's hierarchy
    key = (id(machine), keying, weight)
    if key not in _BUILT:
        _BUILT[key] = Hierarchy(machine, keying, rho=weight)
        weakref.finalize(machine, _BUILT.pop, key, None)
    return _BUILT[key]


class Decisions:
    """The design rows of a :class:`Hierarchy` rated with one set of values (:meth:`Hierarchy.
    decide`): every decision the rule of docs/design.md ("Decisions for what follows") makes.

    A task's J is the least J of its rows, a production's the least J of the tasks through it, an
    algorithm of a deciding automaton's the least J of the rows that fix it there (the best design
    through it), any other algorithm's its own ``1 - R + rho C``. Ties go to the first in file
    order.
    """

    def __init__(
        self, hierarchy: Hierarchy, values: np.ndarray, best: np.ndarray, row_cost: np.ndarray
    ) -> None:
        self.hierarchy = hierarchy
        self.values = values
        self.best = best
        """``[automaton, run]``: each automaton's least-J slot (the slot of the rows not fixing
        it)."""
        self.row_cost = row_cost
        """``[row, run]``: the J of every design row."""
        h = hierarchy
        if h.local:  # the previous rule: only the row whose sources run their own best
            for position in np.flatnonzero(h._fixed_at):
                fixed = h.row_fixed[:, position, None]
                own = best[np.maximum(h.row_automaton[:, position], 0)]
                row_cost = np.where((fixed < 0) | (fixed == own), row_cost, np.inf)
            self.row_cost = row_cost
        if h.task_rows.shape[1] == 1:
            self.task_cost = row_cost
            self.task_row = np.broadcast_to(h.task_rows, row_cost.shape)
        else:
            dense = np.where(
                (h.task_rows >= 0)[:, :, None], row_cost[np.maximum(h.task_rows, 0)], np.inf
            )
            branch = np.argmin(dense, axis=1)  # [task, run]
            self.task_cost = np.take_along_axis(dense, branch[:, None, :], axis=1)[:, 0]
            self.task_row = h.task_rows[np.arange(len(h.task_rows))[:, None], branch]
        # task_cost: [task, run], the least J of the task's rows; task_row: the first such row

    def alternative_cost(self) -> np.ndarray:
        """``[deciding automaton, slot, run]`` (:attr:`Hierarchy.deciding_automata`): the least
        J of the rows that fix the automaton at the slot; an automaton's own ``1 - R + rho C``
        at a slot no row fixes."""
        h = self.hierarchy
        runs = self.row_cost.shape[1]
        local = (
            1.0
            - self.values[h.deciding_automata]
            + h.weighted_cost[h.deciding_automata][:, :, None]
        )
        cost = np.where(h.valid[h.deciding_automata][:, :, None], local, np.inf)
        if len(h._pair_rows):
            least = np.minimum.reduceat(self.row_cost[h._pair_rows], h._pair_starts, axis=0)
            index = np.searchsorted(h.deciding_automata, h._pair_automaton)
            cost[index, h._pair_slot] = least.reshape(-1, runs)
        return cost

    def slots(self, rows: np.ndarray) -> np.ndarray:
        """The slot each occurrence of design row ``rows[run]`` takes, ``[position, run]`` (-1
        after the task's end)."""
        h = self.hierarchy
        automata = h.row_automaton[rows].T  # [position, run]
        fixed = h.row_fixed[rows].T
        free = self.best[np.maximum(automata, 0), np.arange(len(rows))[None, :]]
        return np.where(automata >= 0, np.where(fixed >= 0, fixed, free), -1)

    def row_slots(self) -> np.ndarray:
        """The slot of every occurrence of every row ``[row, position, run]`` (-1 after the end)."""
        h = self.hierarchy
        runs = self.best.shape[1]
        free = self.best[np.maximum(h.row_automaton, 0), :]  # [row, position, run]
        slots = np.where((h.row_fixed >= 0)[:, :, None], h.row_fixed[:, :, None], free)
        return np.where((h.row_automaton >= 0)[:, :, None], slots, -1).reshape(
            len(h.row_task), h.length, runs
        )

    def recommended(self) -> tuple[np.ndarray, np.ndarray]:
        """The design of least J of every run: ``(task [run], slot [position, run])``, the first
        task of least J and its first row of least J."""
        tasks = np.argmin(self.task_cost, axis=0)
        columns = np.arange(len(tasks))
        return tasks, self.slots(self.task_row[tasks, columns])

"""An Intelligent Machine's description: events, their algorithms and contexts, a stochastic
regular grammar, the environment states.

This module is the data model; the machine file, its TOML format and every validation rule, is
:mod:`im_drake.machine_file` (``docs/machine-file.md``): :func:`~im_drake.machine_file.load_machine`
parses and validates a file into a :class:`Machine`, and reports every problem as a
:class:`MachineError` whose message names the offending key or production and says how to fix it.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np


class MachineError(ValueError):
    """A machine description is invalid. The message names the place and the fix."""


NO_CONTEXT = ""
"""The context value of an event that declares no context."""


@dataclass(frozen=True)
class Algorithm:
    """A primitive algorithm that translates one event.

    ``reliability`` holds one success probability per environment state; it is only used by the
    table environment and the off-line optimum (the HLSA itself never reads it). ``None`` when the
    machine file gives none. For an event with a context, ``conditional`` holds one such tuple per
    context value (``reliability`` is then None unless every value has the same tuple).
    """

    name: str
    cost: float
    reliability: tuple[float, ...] | None = None
    conditional: Mapping[str, tuple[float, ...]] | None = None

    def reliability_in(self, context: str, state: int) -> float | None:
        """The success probability in context value ``context`` (:data:`NO_CONTEXT` for an event
        without context) and environment state ``state``, or None when the file gives none."""
        if self.conditional is not None:
            return self.conditional[context][state]
        return None if self.reliability is None else self.reliability[state]


@dataclass(frozen=True)
class Context:
    """What an event's outcome depends on: the earlier events of the task, and their algorithms.

    ``values[name]`` lists the executions that give context value ``name``: ``(event, None)`` for
    any algorithm of that event, ``(event, algorithm)`` for one algorithm. An occurrence takes the
    value of the *last* execution before it, in its task, of any event named in ``values``; the
    value whose list is empty (at most one) applies when none ran before. ``learned[name]`` is the
    key under which the learner keeps its statistics for value ``name``: values listed together
    under ``learn`` in the file are pooled, the others learn alone (the key is the value itself).
    See docs/design.md, "Contexts".
    """

    values: Mapping[str, tuple[tuple[str, str | None], ...]]
    learned: Mapping[str, str]

    @property
    def sources(self) -> tuple[str, ...]:
        """The events this context depends on, in order of first mention."""
        return tuple(dict.fromkeys(e for patterns in self.values.values() for e, _ in patterns))

    @property
    def otherwise(self) -> str | None:
        """The value that applies when no source event ran before the occurrence."""
        return next((name for name, patterns in self.values.items() if not patterns), None)

    def value_of(self, event: str, algorithm: str) -> str:
        """The context value given by the execution of ``algorithm`` for ``event``."""
        for name, patterns in self.values.items():
            for source, wanted in patterns:
                if source == event and wanted in (None, algorithm):
                    return name
        raise MachineError(f"no context value for {event}:{algorithm}")

    @property
    def learned_keys(self) -> tuple[str, ...]:
        """The learner's keys, in order of first appearance."""
        return tuple(dict.fromkeys(self.learned[name] for name in self.values))


@dataclass(frozen=True)
class Event:
    """A primitive event (a terminal of the grammar) and its algorithms, in file order."""

    id: str
    description: str
    algorithms: tuple[Algorithm, ...]
    context: Context | None = None

    @property
    def context_values(self) -> tuple[str, ...]:
        """The event's context values (``("",)``, :data:`NO_CONTEXT`, when it declares none)."""
        return (NO_CONTEXT,) if self.context is None else tuple(self.context.values)

    @functools.cached_property
    def _index(self) -> dict[str, int]:
        return {algorithm.name: index for index, algorithm in enumerate(self.algorithms)}

    def algorithm_index(self, name: str) -> int:
        index = self._index.get(name)
        if index is None:
            known = ", ".join(a.name for a in self.algorithms)
            raise MachineError(f"event {self.id!r} has no algorithm {name!r} (known: {known})")
        return index


@dataclass(frozen=True)
class Production:
    """A production ``lhs -> rhs`` with its initial probability ``p``."""

    lhs: str
    rhs: tuple[str, ...]
    p: float

    def __str__(self) -> str:
        return f"{self.lhs} -> {' '.join(self.rhs)}"


@dataclass(frozen=True)
class Task:
    """A complete derivation from the start symbol: the productions used and the events emitted."""

    productions: tuple[int, ...]
    events: tuple[str, ...]

    def __str__(self) -> str:
        return " ".join(self.events)


@dataclass(frozen=True)
class TaskTable:
    """Every task of a grammar as padded index arrays (built once per machine, in numpy, so that
    a grammar of 10^5 tasks is scored, counted and laid out without a Python loop per task).

    Rows are the tasks in :meth:`Grammar.tasks` order. ``events[task, position]`` is the index (in
    :attr:`Machine.events`) of each occurrence's event, -1 after the task's end;
    ``productions[task, step]`` the file index of each production of the derivation, -1 after its
    end; ``lengths[task]`` the number of occurrences.
    """

    events: np.ndarray
    productions: np.ndarray
    lengths: np.ndarray

    @functools.cached_property
    def first_position(self) -> np.ndarray:
        """``[task, position]``: the position of the first occurrence, in its task, of the event
        at ``position`` (-1 after the task's end)."""
        events = self.events
        tasks, width = events.shape
        order = np.argsort(events, axis=1, kind="stable")
        ordered = np.take_along_axis(events, order, axis=1)
        starts = np.ones_like(ordered, dtype=bool)
        starts[:, 1:] = ordered[:, 1:] != ordered[:, :-1]
        group_start = np.maximum.accumulate(np.where(starts, np.arange(width), 0), axis=1)
        first = np.empty_like(order)
        np.put_along_axis(first, order, np.take_along_axis(order, group_start, axis=1), axis=1)
        return np.where(events >= 0, first, -1)


def _padded(counts: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` (the rows' entries one after another, ``counts[row]`` each) as a ``[row,
    column]`` array padded with -1."""
    table = np.full((len(counts), int(counts.max(initial=0))), -1, dtype=np.int64)
    table[np.arange(table.shape[1]) < counts[:, None]] = values  # row by row, as ``values``
    return table


@dataclass(frozen=True)
class Grammar:
    """A stochastic regular (right-linear) grammar over the machine's events.

    Productions are kept in file order; their indices are the paper's production numbers. The
    productions sharing a left-hand side form a conflict set (one Organization-level automaton).
    """

    start: str
    productions: tuple[Production, ...]

    @property
    def nonterminals(self) -> tuple[str, ...]:
        """Left-hand sides in order of first appearance (the conflict sets)."""
        return tuple(dict.fromkeys(p.lhs for p in self.productions))

    def conflict_set(self, lhs: str) -> tuple[int, ...]:
        """Indices of the productions whose left-hand side is ``lhs``, in file order."""
        return self._conflict_sets.get(lhs, ())

    @functools.cached_property
    def _conflict_sets(self) -> dict[str, tuple[int, ...]]:
        """Every conflict set, computed once (a large grammar asks for them many times)."""
        members: dict[str, list[int]] = {}
        for index, production in enumerate(self.productions):
            members.setdefault(production.lhs, []).append(index)
        return {lhs: tuple(indices) for lhs, indices in members.items()}

    def tasks(self) -> tuple[Task, ...]:
        """Every complete derivation from the start symbol, depth first in production order
        (derived once per grammar, then kept)."""
        return self._tasks

    @functools.cached_property
    def _tasks(self) -> tuple[Task, ...]:
        """Every complete derivation from the start symbol, depth first in production order.

        Iterative (an explicit stack), so that a grammar of any depth derives without recursion.
        """
        nonterminals = set(self.nonterminals)
        members = self._conflict_sets
        found: list[Task] = []
        # Pending productions with the derivation before them; the last pushed is expanded first.
        stack = [(index, (), ()) for index in reversed(members.get(self.start, []))]
        while stack:
            index, used, emitted = stack.pop()
            rhs = self.productions[index].rhs
            tail = rhs[-1] if rhs[-1] in nonterminals else None
            words = rhs[:-1] if tail is not None else rhs
            if tail is None:
                found.append(Task(used + (index,), emitted + words))
            else:
                used_next, emitted_next = used + (index,), emitted + words
                for nxt in reversed(members[tail]):
                    stack.append((nxt, used_next, emitted_next))
        return tuple(found)

    @functools.cached_property
    def task_of(self) -> dict[tuple[int, ...], Task]:
        """Every task by its productions (the derivation identifies the task)."""
        return {task.productions: task for task in self._tasks}


@dataclass(frozen=True)
class Machine:
    """An Intelligent Machine for one command: states, events with algorithms, grammar, ``rho``."""

    name: str
    rho: float
    states: tuple[str, ...]
    events: tuple[Event, ...]
    grammar: Grammar

    @functools.cached_property
    def _events_by_id(self) -> dict[str, Event]:
        return {event.id: event for event in self.events}

    def event(self, event_id: str) -> Event:
        event = self._events_by_id.get(event_id)
        if event is not None:
            return event
        known = ", ".join(e.id for e in self.events)
        raise MachineError(f"unknown event {event_id!r} (known: {known})")

    def event_index(self, event_id: str) -> int:
        return self.events.index(self.event(event_id))

    @functools.cached_property
    def occurrence_sources(self) -> np.ndarray:
        """``[task, position]`` (rows of :attr:`task_table`): for an occurrence of an event with a
        context, the position of the last occurrence before it of one of the context's sources
        (whose algorithm decides its value), else -1."""
        events = self.task_table.events
        sources = np.full(events.shape, -1, dtype=np.int64)
        for k, event in enumerate(self.events):
            if event.context is None:
                continue
            is_source = np.zeros(len(self.events) + 1, dtype=bool)  # the last: padding (-1)
            is_source[[self.event_index(e) for e in event.context.sources]] = True
            last = np.full(len(events), -1, dtype=np.int64)
            for position in range(events.shape[1]):
                here = events[:, position] == k
                sources[here, position] = last[here]
                last = np.where(is_source[events[:, position]], position, last)
        return sources

    @functools.cached_property
    def context_lookup(self) -> tuple[np.ndarray, np.ndarray]:
        """``(row, values)``: the index (in ``event.context_values``) of the context value of an
        occurrence of event ``k`` after source event ``s`` ran its algorithm ``j`` is
        ``values[row[k], s, j]``; ``s = -1`` when no source ran (the value that applies then);
        0 for an event without a context. A slot beyond the source's algorithms reads its last."""
        with_context = [k for k, e in enumerate(self.events) if e.context is not None]
        row = np.full(len(self.events), len(with_context), dtype=np.int64)
        slots = max(len(e.algorithms) for e in self.events)
        values = np.zeros((len(with_context) + 1, len(self.events) + 1, slots), dtype=np.int64)
        for r, k in enumerate(with_context):
            row[k] = r
            event = self.events[k]
            context = event.context
            otherwise = context.otherwise
            values[r, -1, :] = 0 if otherwise is None else event.context_values.index(otherwise)
            for source_id in context.sources:
                s = self.event_index(source_id)
                names = [a.name for a in self.events[s].algorithms]
                for j in range(slots):
                    value = context.value_of(source_id, names[min(j, len(names) - 1)])
                    values[r, s, j] = event.context_values.index(value)
        return row, values

    @functools.cached_property
    def task_table(self) -> TaskTable:
        """The grammar's tasks as index arrays (:class:`TaskTable`), built once."""
        grammar = self.grammar
        tasks = grammar.tasks()
        index = {event.id: k for k, event in enumerate(self.events)}
        words = [[index[s] for s in p.rhs if s in index] for p in grammar.productions]
        word_counts = np.array([len(w) for w in words], dtype=np.int64)
        word_starts = np.cumsum(word_counts) - word_counts
        all_words = np.array(list(itertools.chain.from_iterable(words)), dtype=np.int64)
        steps = np.fromiter((len(t.productions) for t in tasks), np.int64, len(tasks))
        used = np.fromiter(
            itertools.chain.from_iterable(t.productions for t in tasks), np.int64, int(steps.sum())
        )
        per_step = word_counts[used]
        lengths = np.add.reduceat(per_step, np.cumsum(steps) - steps)
        total = int(per_step.sum())
        offsets = np.arange(total) - np.repeat(np.cumsum(per_step) - per_step, per_step)
        emitted = all_words[np.repeat(word_starts[used], per_step) + offsets]
        return TaskTable(
            events=_padded(lengths, emitted),
            productions=_padded(steps, used),
            lengths=lengths,
        )

    def state_index(self, state: str | int) -> int:
        if isinstance(state, int) and not isinstance(state, bool):
            if 0 <= state < len(self.states):
                return state
        elif state in self.states:
            return self.states.index(state)
        known = ", ".join(f"{i} ({s})" for i, s in enumerate(self.states))
        raise MachineError(f"unknown environment state {state!r} (known: {known})")

    def parse_state(self, text: str) -> int:
        """The state a command-line value names (:func:`parse_state`)."""
        return parse_state(self.states, text)

    def cost_function(self, reliability: float, cost: float) -> float:
        """Eq. 1: ``J = 1 - R + rho * C``."""
        return 1.0 - reliability + self.rho * cost

    @property
    def has_reliabilities(self) -> bool:
        """True when every algorithm carries a reliability per state (and per context value, for
        an event with a context): what the table environment needs."""
        return not self.missing_reliabilities

    @property
    def missing_reliabilities(self) -> list[str]:
        """The keys (``events.<id>.algorithms.<name>``) of the algorithms without reliabilities."""
        return [
            f"events.{e.id}.algorithms.{a.name}"
            for e in self.events
            for a in e.algorithms
            if a.reliability is None and a.conditional is None
        ]

    def missing_reliabilities_listed(self, shown: int = 3) -> str:
        """The first ``shown`` keys of :attr:`missing_reliabilities` and how many more: a message
        of one line however many algorithms lack reliabilities."""
        missing = self.missing_reliabilities
        listed = ", ".join(missing[:shown])
        return listed if len(missing) <= shown else f"{listed} and {len(missing) - shown} more"

    @property
    def has_contexts(self) -> bool:
        """True when some event declares a context."""
        return any(e.context is not None for e in self.events)

    def occurrence_contexts(self, task: Task, algorithms: Sequence[str]) -> tuple[str, ...]:
        """The context value of each occurrence of ``task`` executed with ``algorithms`` (one per
        occurrence); :data:`NO_CONTEXT` for events without a context. One walk along the task
        (:class:`ContextWalk`): linear in its length."""
        walk = ContextWalk(self)
        values = []
        for event_id, algorithm in zip(task.events, algorithms, strict=True):
            values.append(walk.value(event_id))
            walk.ran(event_id, algorithm)
        return tuple(values)


def parse_state(states: Sequence[str], text: str, aliases: Mapping[str, int] | None = None) -> int:
    """The index of the environment state that the command-line value ``text`` names: a state
    name (or one of ``aliases``), else an index written in ASCII digits, ``0`` to
    ``len(states) - 1``. A name wins over an index: a state named "1" is that state, not state 1.
    The one parser of every command's ``--state`` and ``--switch-to``; anything else (``-1``,
    ``1.0``, a superscript or Arabic-Indic digit) is a :class:`MachineError` listing the states.
    """
    if text in states:
        return list(states).index(text)
    if aliases and text in aliases:
        return aliases[text]
    if text.isascii() and text.isdigit() and int(text) < len(states):
        return int(text)
    known = ", ".join(f"{i} ({s})" for i, s in enumerate(states))
    raise MachineError(f"unknown environment state {text!r} (known: {known})")


class ContextWalk:
    """The context values along one task, occurrence after occurrence: :meth:`value` of the next
    occurrence, then :meth:`ran` with the algorithm it runs. Each step costs the number of sources
    of the occurrence's context, never a look back along the task."""

    def __init__(self, machine: Machine) -> None:
        self._machine = machine
        self._last: dict[str, tuple[int, str]] = {}  # event -> (step, algorithm) of its last run
        self._step = 0

    def value(self, event_id: str) -> str:
        """The context value of an occurrence of ``event_id`` here (:data:`NO_CONTEXT` when the
        event has no context)."""
        context = self._machine.event(event_id).context
        if context is None:
            return NO_CONTEXT
        runs = [(*self._last[s], s) for s in context.sources if s in self._last]
        if runs:
            _, algorithm, source = max(runs)  # the source that ran last decides
            return context.value_of(source, algorithm)
        otherwise = context.otherwise
        if otherwise is None:
            raise MachineError("an occurrence without context value")
        return otherwise

    def ran(self, event_id: str, algorithm: str) -> None:
        """The occurrence of ``event_id`` here ran ``algorithm``."""
        self._last[event_id] = (self._step, algorithm)
        self._step += 1

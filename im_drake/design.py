"""Off-line optimal design per environment state, by enumeration.

A *design* is a task (one complete derivation of the machine's grammar) together with an algorithm
for each of its event occurrences. It is scored like everything else in the library
(``docs/design.md``, "Bottom-up propagation" and "Contexts"): the events run in series and fail
independently given their contexts, so

    R = prod R(e, a | c)  over the occurrences,   C = sum C(a)  over the occurrences,
    J = 1 - R + rho * C                          (eq. 1; the cost of every event is paid, even
                                                  when an earlier event failed)

Two readings of the design space (the ``per`` argument):

- ``per="event"`` (default): one algorithm per event, the same at each of its occurrences. These
  are the designs the HLSA can converge to: its Coordination level has one learning automaton
  per event, so an event that occurs twice in a task (``e1`` and ``e4`` in Grab-Strut) is
  translated by the algorithm that automaton settles on, at both occurrences. (Keyed by
  context, it has one automaton per learning key: an event with a context that occurs twice in
  a task, in two keys, may be translated by two algorithms there. No shipped machine has such a
  task.) :func:`optimal_design` takes here the HLSA's decision rule on the true reliabilities,
  one automaton per (event, context value) (docs/design.md, "Decisions for what follows");
  :func:`enumerate_designs` ranks every design.
- ``per="occurrence"``: an algorithm per occurrence (``e1(PD) ... e1(PI)`` allowed). A superset
  of the above, so its optimum is never worse; it is what a planner free of the HLSA's structure
  could choose.

``c`` is the occurrence's context value (:class:`~im_drake.machine.Context`: which earlier event
of the design ran, with which algorithm; ``""`` for events without a context). Reliabilities come
from a :data:`ReliabilitySource` -- Table 1 of the machine file by default
(:func:`table_reliability`), or any mapping or callable (event id, algorithm name, state index)
-> R, e.g. model-based predictions or Monte Carlo estimates. Costs always come from the machine.

Designs are ranked by J; designs whose J agree within :data:`TIE_TOLERANCE` are tied and keep file
order (tasks in the grammar's production order, then algorithms in file order, earlier occurrences
varying slowest), so the optimum of a tie is the first design in file order.
"""

from __future__ import annotations

import itertools
import math
import numbers
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from im_drake.hierarchy import VALUE_KEYING, hierarchy_of
from im_drake.machine import Event, Machine, MachineError, Task

Per = Literal["event", "occurrence"]
"""How algorithms are assigned: one per event (what the HLSA can choose) or one per occurrence."""

ReliabilitySource = (
    Mapping[tuple[str, str, int], float]
    | Mapping[tuple[str, str, int, str], float]
    | Callable[..., float]
)
"""Success probability of (event id, algorithm name, state index[, context value]): a dict or a
callable. For an event with a context (:class:`~im_drake.machine.Context`) the key
``(event, algorithm, state, context value)`` is looked up first, then the key without the value
(the same reliability in every context); a callable is called with the context value as a fourth
argument for such events only. Events without a context have the context value ``""``."""

TIE_TOLERANCE = 1e-12
"""Designs whose J differ by at most this much are tied (the first in file order wins)."""


# ---------------------------------------------------------------------------------------------
# Reliability sources


def table_reliability(machine: Machine) -> dict[tuple, float]:
    """The reliabilities written in the machine file (the paper's Table 1), as a source keyed
    ``(event, algorithm, state)``, and ``(event, algorithm, state, context value)`` for events
    with a context."""
    _check_table(machine)
    return {
        (event.id, algorithm.name, state, *([context] if context else [])): (
            algorithm.reliability_in(context, state)
        )
        for event in machine.events
        for algorithm in event.algorithms
        for context in event.context_values
        for state in range(len(machine.states))
    }


def _check_table(machine: Machine) -> None:
    """Raise :class:`MachineError` naming the algorithms without reliabilities, if any."""
    if not machine.has_reliabilities:
        raise MachineError(
            f"machine {machine.name!r} gives no reliability for "
            f"{machine.missing_reliabilities_listed()}: add "
            f"'reliability = [...]' there, or pass another reliability source"
        )


def _look_up(source: ReliabilitySource, event: Event, algorithm: str, state: int, context: str):
    if not isinstance(source, Mapping):
        if event.context is None:
            return source(event.id, algorithm, state)
        return source(event.id, algorithm, state, context)
    key = (event.id, algorithm, state, context)
    if key in source:
        return source[key]
    return source[key[:3]]


def conditional_reliabilities(
    machine: Machine, state: str | int, source: ReliabilitySource | None = None
) -> dict[tuple[str, str, str], float]:
    """Validated reliability of every (event id, algorithm name, context value) in ``state``.

    ``source`` defaults to :func:`table_reliability`. Events without a context have the one value
    ``""``. Raises :class:`ValueError` naming the event, algorithm, context value and state that
    the source does not cover or maps outside [0, 1].
    """
    state_index = machine.state_index(state)
    if source is None:  # the machine file's values, checked at load
        _check_table(machine)
        return {
            (event.id, algorithm.name, context): algorithm.reliability_in(context, state_index)
            for event in machine.events
            for algorithm in event.algorithms
            for context in event.context_values
        }
    where = f"state {state_index} ({machine.states[state_index]})"
    values: dict[tuple[str, str, str], float] = {}
    for event in machine.events:
        for algorithm in event.algorithms:
            for context in event.context_values:
                what = f"event {event.id!r}, algorithm {algorithm.name!r}" + (
                    f", context {context!r}" if context else ""
                )
                try:
                    value = _look_up(source, event, algorithm.name, state_index, context)
                except KeyError:
                    raise ValueError(
                        f"the reliability source has no value for {what} in {where}"
                    ) from None
                if isinstance(value, bool) or not isinstance(value, numbers.Real):
                    raise ValueError(
                        f"the reliability of {what} in {where} must be a number, got {value!r}"
                    )
                if not 0.0 <= value <= 1.0:
                    raise ValueError(
                        f"the reliability of {what} in {where} is {value!r}, outside [0, 1]"
                    )
                values[(event.id, algorithm.name, context)] = float(value)
    return values


def reliabilities_in_state(
    machine: Machine, state: str | int, source: ReliabilitySource | None = None
) -> dict[tuple[str, str], float]:
    """Validated reliability of every (event id, algorithm name) of ``machine`` in ``state``, for
    a machine whose reliabilities do not depend on context (:func:`conditional_reliabilities` is
    the general case). Raises :class:`ValueError` for an event whose reliability differs between
    its context values."""
    values: dict[tuple[str, str], float] = {}
    for (event, algorithm, context), value in conditional_reliabilities(
        machine, state, source
    ).items():
        if values.setdefault((event, algorithm), value) != value:
            raise ValueError(
                f"the reliability of event {event!r}, algorithm {algorithm!r} depends on its "
                f"context (value {context!r}): use conditional_reliabilities"
            )
    return values


# ---------------------------------------------------------------------------------------------
# Designs


@dataclass(frozen=True)
class Design:
    """A task with an algorithm per event occurrence, and its reliability, cost and J.

    ``algorithms[i]`` translates ``task.events[i]``. ``label`` is the paper-style string, e.g.
    ``e3(M0) e4 e1(PI) e2(MSD4) e4 e1(PI)`` (events with a single algorithm are written bare).
    """

    task: Task
    algorithms: tuple[str, ...]
    reliability: float
    cost: float
    objective: float
    label: str

    def __str__(self) -> str:
        return self.label

    @property
    def task_string(self) -> str:
        """The task's events, e.g. ``e3 e4 e1 e2 e4 e1``."""
        return str(self.task)

    @property
    def choice(self) -> tuple[tuple[int, ...], tuple[str, ...]]:
        """What identifies the design: the productions used and the algorithm per occurrence."""
        return self.task.productions, self.algorithms

    @property
    def algorithm_per_event(self) -> dict[str, str]:
        """The algorithm of each event of the task (a design of the ``per="event"`` reading).

        Raises :class:`ValueError` for a per-occurrence design that translates one event by two
        different algorithms.
        """
        chosen: dict[str, str] = {}
        for event_id, algorithm in zip(self.task.events, self.algorithms, strict=True):
            if chosen.setdefault(event_id, algorithm) != algorithm:
                raise ValueError(
                    f"design {self.label!r} translates event {event_id!r} by both "
                    f"{chosen[event_id]!r} and {algorithm!r}: it has no single algorithm per event"
                )
        return chosen


def design_label(machine: Machine, task: Task, algorithms: Sequence[str]) -> str:
    """Paper-style label: ``e3(M0) e4 e1(PI)``; events with one algorithm are written bare."""
    words = []
    for event_id, algorithm in zip(task.events, algorithms, strict=True):
        alternatives = machine.event(event_id).algorithms
        words.append(event_id if len(alternatives) == 1 else f"{event_id}({algorithm})")
    return " ".join(words)


def _objective(reliability: float, cost: float, rho: float) -> float:
    """Eq. 1, ``J = 1 - R + rho * C``."""
    return 1.0 - reliability + rho * cost


def _score(
    machine: Machine,
    task: Task,
    algorithms: tuple[str, ...],
    reliabilities: Mapping[tuple[str, str, str], float],
    rho: float,
) -> Design:
    """Score a design; each occurrence's reliability is taken in its own context value."""
    contexts = machine.occurrence_contexts(task, algorithms)
    reliability = math.prod(
        reliabilities[(e, a, c)] for e, a, c in zip(task.events, algorithms, contexts, strict=True)
    )
    cost = math.fsum(
        machine.event(e).algorithms[machine.event(e).algorithm_index(a)].cost
        for e, a in zip(task.events, algorithms, strict=True)
    )
    return Design(
        task=task,
        algorithms=algorithms,
        reliability=reliability,
        cost=cost,
        objective=_objective(reliability, cost, rho),
        label=design_label(machine, task, algorithms),
    )


def _assignments(machine: Machine, task: Task, per: Per) -> Iterator[tuple[str, ...]]:
    """Every algorithm assignment of ``task`` under the reading ``per``, in file order."""
    if per == "occurrence":
        options = [[a.name for a in machine.event(e).algorithms] for e in task.events]
        yield from itertools.product(*options)
    elif per == "event":
        distinct = tuple(dict.fromkeys(task.events))
        options = [[a.name for a in machine.event(e).algorithms] for e in distinct]
        for combination in itertools.product(*options):
            chosen = dict(zip(distinct, combination, strict=True))
            yield tuple(chosen[e] for e in task.events)
    else:
        raise ValueError(f"per must be 'event' or 'occurrence', got {per!r}")


def rank_designs(designs: Sequence[Design]) -> tuple[Design, ...]:
    """Sort designs given in file order by J; ties (:data:`TIE_TOLERANCE`) keep file order."""
    by_value = sorted(range(len(designs)), key=lambda i: designs[i].objective)
    group_of: dict[int, int] = {}
    group, anchor = -1, -math.inf
    for i in by_value:
        if designs[i].objective - anchor > TIE_TOLERANCE:
            group, anchor = group + 1, designs[i].objective
        group_of[i] = group
    return tuple(designs[i] for i in sorted(range(len(designs)), key=lambda i: (group_of[i], i)))


ENUMERATION_LIMIT = 50_000
"""The most designs :func:`enumerate_designs` lists; beyond it :func:`optimal_design` searches by
dynamic programming over the reliability-cost front instead of listing designs."""


def _unit_sizes(machine: Machine, per: Per) -> np.ndarray:
    """``[task, position]``: the number of algorithms to choose from at each *unit* (an event's
    first occurrence with ``per="event"``, every occurrence with ``per="occurrence"``), 1 at the
    other positions and after the task's end, so that a task's designs are the product of a row."""
    if per not in ("event", "occurrence"):
        raise ValueError(f"per must be 'event' or 'occurrence', got {per!r}")
    table = machine.task_table
    sizes = np.array([len(e.algorithms) for e in machine.events], dtype=np.int64)
    units = table.events >= 0
    if per == "event":
        units &= table.first_position == np.arange(table.events.shape[1])
    return np.where(units, sizes[np.maximum(table.events, 0)], 1)


def _task_design_counts(sizes: np.ndarray) -> list[int]:
    """The designs of each task (exact integers) from :func:`_unit_sizes`."""
    bits = np.log2(sizes).sum(axis=1)
    small = bits < 62  # the product fits an int64
    counts = np.ones(len(sizes), dtype=object)
    counts[small] = np.prod(sizes[small], axis=1).tolist()
    for task in np.flatnonzero(~small):
        counts[task] = math.prod(int(n) for n in sizes[task])
    return counts.tolist()


def design_count(machine: Machine, per: Per = "event") -> int:
    """The number of designs (every task times its algorithm assignments), without listing them."""
    return sum(_task_design_counts(_unit_sizes(machine, per)))


def enumerate_designs(
    machine: Machine,
    state: str | int,
    source: ReliabilitySource | None = None,
    *,
    per: Per = "event",
    rho: float | None = None,
) -> tuple[Design, ...]:
    """All designs of ``machine`` in ``state``, least J first; ``rho`` defaults to the machine's.

    Raises :class:`ValueError` naming the count when there are more than
    :data:`ENUMERATION_LIMIT` designs (:func:`optimal_design` still finds the optimum)."""
    count = design_count(machine, per)
    if count > ENUMERATION_LIMIT:
        raise ValueError(
            f"machine {machine.name!r} has {count} designs, more than the {ENUMERATION_LIMIT} "
            f"that are listed; its optimum is found without listing them (optimal_design)"
        )
    reliabilities = conditional_reliabilities(machine, state, source)
    weight = machine.rho if rho is None else rho
    designs = [
        _score(machine, task, algorithms, reliabilities, weight)
        for task in machine.grammar.tasks()
        for algorithms in _assignments(machine, task, per)
    ]
    return rank_designs(designs)


def optimal_design(
    machine: Machine,
    state: str | int,
    source: ReliabilitySource | None = None,
    *,
    per: Per = "event",
    rho: float | None = None,
) -> Design:
    """The least-J design in ``state`` (the first in file order among ties).

    ``per="event"``: the design the HLSA's decision rule takes on the true reliabilities
    (:meth:`Hierarchy.decide <im_drake.hierarchy.Hierarchy.decide>`, the one function the
    learners apply to their estimates; docs/design.md, "Decisions for what follows"): the tasks
    and the algorithms of the context sources are searched, every other event takes its
    algorithm of least ``1 - R + rho C`` in its context. It is the least J of
    :func:`enumerate_designs` except where an event outside the context sources trades
    reliability for cost so that another of its algorithms gives its task a lower J (the rule,
    as the paper's, rates an event by its own J); :func:`enumerate_designs` ranks every design.

    ``per="occurrence"``: the least J over every design, an algorithm per occurrence. Up to
    :data:`ENUMERATION_LIMIT` designs every design is scored in numpy (the same design as
    ``enumerate_designs(...)[0]``, with the same numbers). Beyond it, each task's optimum without
    listing its designs: in numpy for the tasks whose every event has an algorithm of both the
    highest reliability and the least cost (and no context), else by dynamic programming over
    the task's reliability-cost Pareto front, visiting those tasks by increasing lower bound of
    J and stopping at the first bound above the best J found. The optimum is then the first task
    in file order within :data:`TIE_TOLERANCE` of the least J, with the algorithms its search
    found (among designs of one task tied in J, the programme's may differ from the file-order
    rule)."""
    if per not in ("event", "occurrence"):
        raise ValueError(f"per must be 'event' or 'occurrence', got {per!r}")
    reliabilities = conditional_reliabilities(machine, state, source)
    weight = machine.rho if rho is None else rho
    if per == "event":
        return _decided_optimum(machine, reliabilities, weight)
    scoring = _Scoring(machine, reliabilities)
    sizes = _unit_sizes(machine, "occurrence")
    counts = _task_design_counts(sizes)
    if sum(counts) <= ENUMERATION_LIMIT:
        return scoring.first_least(sizes, counts, weight)
    return scoring.best_over_tasks(weight)


def _decided_optimum(
    machine: Machine, reliabilities: Mapping[tuple[str, str, str], float], rho: float
) -> Design:
    """The decision rule on the true reliabilities: one automaton per (event, context value),
    every design row rated, the first row in file order within :data:`TIE_TOLERANCE` of the
    least J."""
    hierarchy = hierarchy_of(machine, VALUE_KEYING, rho)
    values = np.zeros((*hierarchy.valid.shape, 1))
    for i, automaton in enumerate(hierarchy.automata):
        event = machine.events[automaton.event]
        for j, algorithm in enumerate(event.algorithms):
            values[i, j, 0] = reliabilities[(event.id, algorithm.name, automaton.key)]
    decisions = hierarchy.decide(values)
    row_cost = decisions.row_cost[:, 0]
    winner = int(np.flatnonzero(row_cost <= row_cost.min() + TIE_TOLERANCE)[0])
    slots = decisions.slots(np.array([winner]))[:, 0]
    task = machine.grammar.tasks()[hierarchy.row_task[winner]]
    names = tuple(
        machine.event(e).algorithms[int(j)].name for e, j in zip(task.events, slots, strict=False)
    )
    return _score(machine, task, names, reliabilities, rho)


class _Scoring:
    """One state's reliabilities and costs as arrays over the machine's algorithms, to score many
    designs of :attr:`Machine.task_table`'s tasks at once.

    An algorithm is a *row*: event ``k``'s algorithm ``j`` is row ``start[k] + j``.
    ``reliability[row, value]`` is its R in the event's context value of that index (column 0
    for an event without a context).
    """

    CHUNK = 2**21
    """Designs times positions scored per numpy pass (bounds the memory of a large listing)."""

    def __init__(self, machine: Machine, reliabilities: Mapping[tuple[str, str, str], float]):
        self.machine = machine
        self.reliabilities = reliabilities
        self.table = machine.task_table
        events = machine.events
        self.size = np.array([len(e.algorithms) for e in events], dtype=np.int64)
        self.start = np.cumsum(self.size) - self.size
        width = max(len(e.context_values) for e in events)
        self.reliability = np.ones((int(self.size.sum()), width))
        self.cost = np.array([a.cost for e in events for a in e.algorithms])
        for k, event in enumerate(events):
            for c, value in enumerate(event.context_values):
                self.reliability[self.start[k] : self.start[k] + self.size[k], c] = [
                    reliabilities[(event.id, a.name, value)] for a in event.algorithms
                ]
        self.contextual = np.array([e.context is not None for e in events])
        self.sources = machine.occurrence_sources if machine.has_contexts else None
        self.values = machine.context_lookup if machine.has_contexts else None

    def _context_index(self, tasks: np.ndarray, slots: np.ndarray, position: int) -> np.ndarray:
        """The context value index of ``position`` of designs ``(tasks, slots)`` (0 without)."""
        if self.sources is None:
            return np.zeros(len(tasks), dtype=np.int64)
        source = self.sources[tasks, position]
        source_event = self.table.events[tasks, np.maximum(source, 0)]
        source_slot = np.take_along_axis(slots, np.maximum(source, 0)[:, None], axis=1)[:, 0]
        row_of, values = self.values
        event = self.table.events[tasks, position]
        return values[
            row_of[event], np.where(source >= 0, source_event, -1), np.maximum(source_slot, 0)
        ]

    def score(self, tasks: np.ndarray, slots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Reliability (the product in task order, as :func:`_score` takes it) and cost (summed
        in task order: within rounding of :func:`_score`'s exact sum) of the designs
        ``slots[design, position]`` (-1 after the end) of ``tasks[design]``."""
        reliability = np.ones(len(tasks))
        cost = np.zeros(len(tasks))
        for position in range(slots.shape[1]):
            event = self.table.events[tasks, position]
            alive = event >= 0
            if not alive.any():
                break
            row = self.start[np.maximum(event, 0)] + np.maximum(slots[:, position], 0)
            value = self._context_index(tasks, slots, position)
            reliability *= np.where(alive, self.reliability[row, value], 1.0)
            cost += np.where(alive, self.cost[row], 0.0)
        return reliability, cost

    def _designs(
        self, designs: np.ndarray, sizes: np.ndarray, offsets: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Task and slots ``[design, position]`` of the designs (an algorithm per occurrence)
        numbered ``designs`` in file order (tasks in order, then assignments as
        :func:`_assignments` lists them)."""
        tasks = np.searchsorted(offsets, designs, side="right") - 1
        local = designs - offsets[tasks]
        row_sizes = sizes[tasks]
        strides = np.cumprod(row_sizes[:, ::-1], axis=1)[:, ::-1]
        strides = np.concatenate([strides[:, 1:], np.ones((len(tasks), 1), np.int64)], axis=1)
        choice = (local[:, None] // strides) % row_sizes
        events = self.table.events[tasks]
        return tasks, np.where(events >= 0, choice, -1)

    def first_least(self, sizes: np.ndarray, counts: list[int], rho: float) -> Design:
        """The first design in file order within :data:`TIE_TOLERANCE` of the least J: the
        enumeration's optimum, every design scored in numpy (J to rounding of the cost sum, the
        designs near the least then re-scored with the exact sum)."""
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        total, width = int(offsets[-1]), sizes.shape[1]
        step = max(1, self.CHUNK // max(width, 1))
        reliability, cost = np.empty(total), np.empty(total)
        for first in range(0, total, step):
            numbers = np.arange(first, min(total, first + step))
            reliability[numbers], cost[numbers] = self.score(
                *self._designs(numbers, sizes, offsets[:-1])
            )
        objective = 1.0 - reliability + rho * cost
        # a bound on the rounding of the cost sum (<= `width` additions of non-negative terms)
        slack = 2 * TIE_TOLERANCE + 4 * width * np.finfo(float).eps * (1.0 + rho * cost.max())
        near = np.flatnonzero(objective <= objective.min() + slack)
        tasks, slots = self._designs(near, sizes, offsets[:-1])
        rows = self.start[np.maximum(self.table.events[tasks], 0)] + np.maximum(slots, 0)
        exact = [
            1.0 - r + rho * math.fsum(self.cost[row][:n])
            for r, row, n in zip(reliability[near], rows, self.table.lengths[tasks], strict=True)
        ]
        least = min(exact)
        winner = next(i for i, value in enumerate(exact) if value - least <= TIE_TOLERANCE)
        return self.design(int(tasks[winner]), slots[winner], rho)

    def design(self, task: int, slots: np.ndarray, rho: float) -> Design:
        """The :class:`Design` of ``task`` (an index) with ``slots`` per position, scored."""
        machine = self.machine
        resolved = machine.grammar.tasks()[task]
        names = tuple(
            machine.event(e).algorithms[int(j)].name
            for e, j in zip(resolved.events, slots, strict=False)
        )
        return _score(machine, resolved, names, self.reliabilities, rho)

    def best_over_tasks(self, rho: float) -> Design:
        """The optimum without listing designs (see :func:`optimal_design`)."""
        machine, table = self.machine, self.table
        events = table.events
        alive = events >= 0
        n_events = len(machine.events)
        owner = np.repeat(np.arange(n_events), self.size)
        best_r = np.full(n_events, -np.inf)
        np.maximum.at(best_r, owner, self.reliability.max(axis=1))
        least_c = np.full(n_events, np.inf)
        np.minimum.at(least_c, owner, self.cost)
        # an algorithm both most reliable and cheapest (the first in file order), else -1
        both = (self.reliability[:, 0] == best_r[owner]) & (self.cost == least_c[owner])
        both &= ~self.contextual[owner]
        dominant = np.full(n_events, -1)
        for row in np.flatnonzero(both)[::-1]:
            dominant[owner[row]] = row - self.start[owner[row]]
        index = np.maximum(events, 0)
        bound_r = np.ones(len(events))
        bound_c = np.zeros(len(events))
        for position in range(events.shape[1]):
            bound_r *= np.where(alive[:, position], best_r[index[:, position]], 1.0)
            bound_c += np.where(alive[:, position], least_c[index[:, position]], 0.0)
        # a lower bound of each task's J; its optimum where every event has a dominant algorithm
        bound = 1.0 - bound_r + rho * bound_c
        exact = (np.where(alive, dominant[index], 0) >= 0).all(axis=1)
        objective = np.where(exact, bound, np.inf)
        least = objective.min()
        searched: dict[int, Design] = {}
        tasks = machine.grammar.tasks()
        for task in sorted(np.flatnonzero(~exact), key=lambda d: bound[d]):
            if bound[task] > least + TIE_TOLERANCE:
                break
            searched[int(task)] = found = _best_in_task(
                machine, tasks[task], self.reliabilities, rho
            )
            objective[task] = found.objective
            least = min(least, found.objective)
        winner = int(np.flatnonzero(objective <= least + TIE_TOLERANCE)[0])
        if winner in searched:
            return searched[winner]
        return self.design(winner, dominant[index[winner]], rho)


MAX_SOURCE_ASSIGNMENTS = 10_000
"""The most assignments of a task's context-source events the dynamic programme branches on."""


def _best_in_task(
    machine: Machine,
    task: Task,
    reliabilities: Mapping[tuple[str, str, str], float],
    rho: float,
) -> Design:
    """The least-J design of one task, an algorithm per occurrence, without listing its designs.

    The occurrences of context sources are branched on; given them, every other occurrence's
    reliability and cost are fixed per algorithm and independent, so the (R, C) pairs are
    combined occurrence by occurrence keeping only the Pareto front (no pair with less C and more
    R), whose least ``1 - R + rho C`` is the optimum.
    """
    units = [[p] for p in range(len(task.events))]
    sources = {
        source
        for e in task.events
        if machine.event(e).context is not None
        for source in machine.event(e).context.sources
    }
    source_units = [u for u in units if task.events[u[0]] in sources]
    free_units = [u for u in units if task.events[u[0]] not in sources]
    names = [[a.name for a in machine.event(task.events[u[0]]).algorithms] for u in units]
    options = {id(u): n for u, n in zip(units, names, strict=True)}
    branches = math.prod(len(options[id(u)]) for u in source_units)
    if branches > MAX_SOURCE_ASSIGNMENTS:
        raise ValueError(
            f"task '{task}' has {branches} assignments of its context sources, more than "
            f"{MAX_SOURCE_ASSIGNMENTS}: its optimum cannot be searched"
        )
    best: tuple[float, list[str]] | None = None
    for chosen in itertools.product(*(options[id(u)] for u in source_units)):
        algorithms = [""] * len(task.events)
        for unit, name in zip(source_units, chosen, strict=True):
            for p in unit:
                algorithms[p] = name
        contexts = machine.occurrence_contexts(task, algorithms)

        def unit_value(
            unit: list[int], name: str, contexts: tuple[str, ...] = contexts
        ) -> tuple[float, float]:
            event = machine.event(task.events[unit[0]])
            cost = event.algorithms[event.algorithm_index(name)].cost * len(unit)
            r = math.prod(reliabilities[(event.id, name, contexts[p])] for p in unit)
            return r, cost

        base_r, base_c = 1.0, 0.0
        for unit, name in zip(source_units, chosen, strict=True):
            r, c = unit_value(unit, name)
            base_r, base_c = base_r * r, base_c + c
        front: list[tuple[float, float, tuple[str, ...]]] = [(base_r, base_c, ())]
        for unit in free_units:
            values = [(*unit_value(unit, name), name) for name in options[id(unit)]]
            combined = sorted(
                (
                    (r * vr, c + vc, picks + (name,))
                    for r, c, picks in front
                    for vr, vc, name in values
                ),
                key=lambda item: (item[1], -item[0]),
            )
            front, highest = [], -1.0
            for item in combined:
                if item[0] > highest:
                    front.append(item)
                    highest = item[0]
        for r, c, picks in front:
            objective = 1.0 - r + rho * c
            if best is None or objective < best[0] - TIE_TOLERANCE:
                full = list(algorithms)
                for unit, name in zip(free_units, picks, strict=True):
                    for p in unit:
                        full[p] = name
                best = (objective, full)
    assert best is not None
    return _score(machine, task, tuple(best[1]), reliabilities, rho)


def optimal_designs(
    machine: Machine,
    source: ReliabilitySource | None = None,
    *,
    per: Per = "event",
    rho: float | None = None,
) -> dict[str, Design]:
    """The optimal design of every environment state, keyed by state name."""
    return {
        name: optimal_design(machine, index, source, per=per, rho=rho)
        for index, name in enumerate(machine.states)
    }


def resolve_task(machine: Machine, task: Task | str) -> Task:
    """The derivation named by ``task``: a :class:`Task` or its events as a string (``"e3 e4"``)."""
    tasks = machine.grammar.tasks()
    if isinstance(task, Task):
        if machine.grammar.task_of.get(task.productions) != task:
            raise ValueError(f"{task.productions} ({task}) is not a derivation of the grammar")
        return task
    wanted = tuple(task.split())
    matches = [t for t in tasks if t.events == wanted]
    if not matches:
        known = "; ".join(str(t) for t in tasks)
        raise ValueError(f"{task!r} is not a task of the grammar (tasks: {known})")
    if len(matches) > 1:
        derivations = "; ".join(str(t.productions) for t in matches)
        raise ValueError(
            f"{task!r} has several derivations (productions {derivations}): pass the Task itself"
        )
    return matches[0]


def evaluate_design(
    machine: Machine,
    state: str | int,
    task: Task | str,
    algorithms: Mapping[str, str] | Sequence[str],
    source: ReliabilitySource | None = None,
    *,
    rho: float | None = None,
) -> Design:
    """Score one design: ``algorithms`` is a mapping event id -> algorithm (events with a single
    algorithm may be left out) or a sequence with one algorithm per occurrence of the task."""
    resolved = resolve_task(machine, task)
    if isinstance(algorithms, Mapping):
        per_occurrence = []
        for event_id in resolved.events:
            alternatives = machine.event(event_id).algorithms
            if event_id in algorithms:
                per_occurrence.append(algorithms[event_id])
            elif len(alternatives) == 1:
                per_occurrence.append(alternatives[0].name)
            else:
                known = ", ".join(a.name for a in alternatives)
                raise ValueError(
                    f"no algorithm given for event {event_id!r} (choose one of {known})"
                )
        chosen = tuple(per_occurrence)
    else:
        chosen = tuple(algorithms)
        if len(chosen) != len(resolved.events):
            raise ValueError(
                f"task {resolved} has {len(resolved.events)} event occurrences but "
                f"{len(chosen)} algorithms were given"
            )
    for event_id, algorithm in zip(resolved.events, chosen, strict=True):
        machine.event(event_id).algorithm_index(algorithm)
    reliabilities = conditional_reliabilities(machine, state, source)
    weight = machine.rho if rho is None else rho
    return _score(machine, resolved, chosen, reliabilities, weight)


# ---------------------------------------------------------------------------------------------
# Learned machines


@dataclass(frozen=True)
class DesignComparison:
    """A learned design against the enumerated optimum of the same state and source.

    ``rank`` is 1 for a design as good as the optimum (within :data:`TIE_TOLERANCE`), else 1 + the
    number of designs strictly better; ``regret`` is ``J_learned - J_optimum`` (>= 0).
    """

    learned: Design
    optimum: Design
    rank: int
    regret: float
    designs: int

    @property
    def is_optimal(self) -> bool:
        """True when the learned design's J equals the optimum's (ties count as optimal)."""
        return self.rank == 1

    @property
    def is_the_optimum(self) -> bool:
        """True when the learned design is the very design the tie rule selects."""
        return self.learned.choice == self.optimum.choice


def compare_with_optimum(
    machine: Machine,
    state: str | int,
    learned: Design,
    source: ReliabilitySource | None = None,
    *,
    per: Per = "event",
    rho: float | None = None,
) -> DesignComparison:
    """Rank a learned design (e.g. :func:`im_drake.learned.most_probable_design`'s) among all
    designs of ``state``, re-scored with ``source`` and ``rho``."""
    scored = evaluate_design(machine, state, learned.task, learned.algorithms, source, rho=rho)
    designs = enumerate_designs(machine, state, source, per=per, rho=rho)
    better = sum(d.objective < scored.objective - TIE_TOLERANCE for d in designs)
    return DesignComparison(
        learned=scored,
        optimum=designs[0],
        rank=better + 1,
        regret=max(0.0, scored.objective - designs[0].objective),
        designs=len(designs),
    )

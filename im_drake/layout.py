"""The machine laid out for the batched engine: index arrays built once per machine.

:class:`MachineLayout` turns a :class:`~im_drake.machine.Machine` into the row layout the batched
HLSA (:mod:`im_drake.hlsa`), its compiled kernel (:mod:`im_drake.accelerated`) and the table
environment (:mod:`im_drake.environment`) share: which automaton each algorithm row and production
row belongs to, each task's event sequence and derivation, and the initial probabilities. It
depends only on the machine and on :mod:`im_drake.learning`'s :class:`~im_drake.learning.Groups`,
so every module above can use it without importing the HLSA.
"""

from __future__ import annotations

import numpy as np

from im_drake.learning import Coordination, Groups
from im_drake.machine import Event, Machine, Task


class MachineLayout:
    """Index arrays describing a machine for the batched engine (built once per machine).

    The Coordination level has one automaton per event (``coordination="event"``, the paper's) or
    one per (task, event) pair (``"task"``: the automaton, and the reliability estimates of its
    algorithms, are keyed by the task being executed, so a grasp after stereo and a grasp after the
    prior pose learn apart). ``automata[i] = (task index or None, event index)`` in caller order.
    Rows follow :class:`~im_drake.learning.Groups`' fast layout; ``algorithm_rows`` and
    ``production_rows`` give the row of each algorithm (automaton by automaton) and of each
    production (file order).
    """

    def __init__(self, machine: Machine, coordination: Coordination = "event") -> None:
        self.machine = machine
        grammar = machine.grammar
        self.tasks: tuple[Task, ...] = grammar.tasks()
        event_index = {e.id: k for k, e in enumerate(machine.events)}
        if coordination == "event":
            self.automata = tuple((None, k) for k in range(len(machine.events)))
        else:
            self.automata = tuple(
                (d, event_index[event_id])
                for d, task in enumerate(self.tasks)
                for event_id in dict.fromkeys(task.events)
            )
        self.events = events = Groups(
            tuple(len(machine.events[k].algorithms) for _, k in self.automata)
        )
        self.conflict_sets = sets = Groups(
            tuple(len(grammar.conflict_set(x)) for x in grammar.nonterminals)
        )
        self.algorithms = tuple(
            machine.events[k].algorithms[j]
            for _, k in self.automata
            for j in range(len(machine.events[k].algorithms))
        )
        """The algorithm of each caller-order alternative (automaton by automaton)."""
        file_costs = np.array([a.cost for a in self.algorithms])
        self.cost = file_costs[events.alternative][:, None]
        """Algorithm cost per row ``[row, 1]``."""
        self.algorithm_rows = events.rows
        by_conflict_set = np.concatenate([grammar.conflict_set(x) for x in grammar.nonterminals])
        self.production_rows = np.argsort(by_conflict_set[sets.alternative])
        self.block_starts = np.array([block.start for block in events.blocks])
        """Row of (internal automaton k, slot j) is ``block_starts[j] + k``."""
        internal = {self.automata[a]: i for i, a in enumerate(events.order)}

        def automaton(d: int, event_id: str) -> int:
            return internal[(None if coordination == "event" else d, event_index[event_id])]

        n_tasks = len(self.tasks)
        self.task_event_counts = np.zeros((n_tasks, len(self.automata)), dtype=int)
        """Occurrences ``[task, internal automaton]``."""
        self.task_sequences = np.full(machine.task_table.events.shape, -1)
        """Internal automaton ``[task, position]``, -1 after the task's end."""
        self.task_rows = np.full(machine.task_table.productions.shape, -1)
        """Production rows of each task's derivation, -1 after its end."""
        self.task_passes = np.zeros((n_tasks, len(grammar.nonterminals)), dtype=bool)
        """Internal conflict sets each task's derivation passes through."""
        self.production_in_task = np.zeros((len(grammar.productions), n_tasks), dtype=bool)
        """``[production row, task]``."""
        used = machine.task_table.productions
        d, position = np.nonzero(used >= 0)
        rows = self.production_rows[used[d, position]]
        self.task_rows[d, position] = rows
        self.task_passes[d, sets.owner[rows]] = True
        self.production_in_task[rows, d] = True
        if coordination == "event":
            by_event = np.array([internal[(None, k)] for k in range(len(machine.events))])
            occurs = machine.task_table.events >= 0
            self.task_sequences[occurs] = by_event[machine.task_table.events[occurs]]
            flat = np.arange(n_tasks)[:, None] * len(self.automata) + self.task_sequences
            self.task_event_counts[...] = np.bincount(
                flat[occurs], minlength=self.task_event_counts.size
            ).reshape(self.task_event_counts.shape)
        else:
            for d, task in enumerate(self.tasks):
                for position, event_id in enumerate(task.events):
                    self.task_sequences[d, position] = automaton(d, event_id)
                    self.task_event_counts[d, automaton(d, event_id)] += 1
        self.initial_production_probability = np.array(
            [grammar.productions[p].p for p in by_conflict_set[sets.alternative]]
        )[:, None]
        self.initial_algorithm_probability = 1.0 / events.sorted_sizes[events.owner][:, None]
        self.max_occurrences = int(self.task_event_counts.max())
        nonterminals = set(grammar.nonterminals)
        self.production_words = np.zeros(len(grammar.productions), dtype=np.int64)
        """Events emitted by the production of each row."""
        self.production_words[self.production_rows] = [
            sum(symbol not in nonterminals for symbol in p.rhs) for p in grammar.productions
        ]

    def event(self, internal: int) -> Event:
        """The machine's event behind internal automaton ``internal``."""
        return self.machine.events[self.automata[self.events.order[internal]][1]]

    def decision(self, automaton: int) -> str:
        """Label of caller-order automaton ``automaton``: ``e2``, or ``e2 @ <task>`` by task."""
        task, k = self.automata[automaton]
        event_id = self.machine.events[k].id
        return event_id if task is None else f"{event_id} @ {self.tasks[task]}"

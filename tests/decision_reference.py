"""A brute-force reference of the decision rule (docs/design.md, "Decisions for what follows").

It lists every design of a small machine (a task and an algorithm per occurrence), keeps those
the rule can take, scores each on given values, and takes the least, in plain Python and written
from the machine's own definitions (its contexts and learning keys), not from the engine's index
arrays. The engine (:meth:`im_drake.hierarchy.Hierarchy.decide`) must make exactly its choices.

- An occurrence's *automaton* is (event, key): the key ``""`` by event, the task by task, the
  context value's learning key by context, the value itself by value (the off-line optimum's
  keying).
- A position *decides* when two algorithms of it give a later occurrence whose context source it
  is two different automata.
- A design is *admissible* when it runs one algorithm per automaton, and every automaton that
  serves no deciding position of the task runs its algorithm of least ``1 - v + rho C`` (the
  first in file order among ties).
- A task's J is the least J of its admissible designs; the design chosen is the first admissible
  design of least J, tasks in file order, algorithms varying with the earliest occurrence
  slowest. An algorithm of an automaton that decides somewhere is rated by the least J of the
  admissible designs in which the automaton serves a deciding position with that algorithm.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

from im_drake.machine import NO_CONTEXT, Machine, Task

Automaton = tuple[str, str]
"""(event id, key)."""


def automata_of(machine: Machine, keying: str, task: Task, algorithms: tuple[str, ...]):
    """The automaton serving each occurrence of ``task`` run with ``algorithms``."""
    contexts = machine.occurrence_contexts(task, algorithms)
    served = []
    for event_id, value in zip(task.events, contexts, strict=True):
        context = machine.event(event_id).context
        if keying == "task":
            key = str(task)
        elif context is None or keying == "event":
            key = NO_CONTEXT
        elif keying == "value":
            key = value
        elif keying == "context":
            key = context.learned[value]
        else:
            raise ValueError(keying)
        served.append((event_id, key))
    return tuple(served)


def deciding_positions(machine: Machine, keying: str, task: Task) -> set[int]:
    """The positions whose algorithm changes a later occurrence's automaton (all others fixed)."""
    options = [[a.name for a in machine.event(e).algorithms] for e in task.events]
    deciding = set()
    base = tuple(names[0] for names in options)
    for p in range(len(task.events)):
        for name in options[p][1:]:
            changed = base[:p] + (name,) + base[p + 1 :]
            before = automata_of(machine, keying, task, base)
            after = automata_of(machine, keying, task, changed)
            if any(before[q] != after[q] for q in range(p + 1, len(task.events))):
                deciding.add(p)
    return deciding


@dataclass(frozen=True)
class Choice:
    """The rule's choices on one set of values."""

    task: int
    algorithms: tuple[str, ...]
    objective: float
    task_objective: tuple[float, ...]
    """The least J of each task's admissible designs."""
    through: dict[tuple[Automaton, str], float]
    """(deciding automaton, algorithm) -> least J of the designs through it."""


Values = Callable[[Automaton, str], float]
"""The value (a reliability: draw, optimistic value, point estimate or truth) of an algorithm of
an automaton."""


def reference_choice(
    machine: Machine,
    keying: str,
    value: Values,
    rho: float | None = None,
    design_objective: Callable[[int, tuple[Automaton, ...], tuple[str, ...]], float] | None = None,
) -> Choice:
    """The rule's choice by brute force. ``design_objective(task, automata, algorithms)`` rates a
    design (default: ``1 - prod v + rho sum C`` in task order); ESCB passes its own bound."""
    weight = machine.rho if rho is None else rho

    def cost(event_id: str, name: str) -> float:
        event = machine.event(event_id)
        return event.algorithms[event.algorithm_index(name)].cost

    def local_best(automaton: Automaton) -> str:
        event = machine.event(automaton[0])
        scores = [1.0 - value(automaton, a.name) + weight * a.cost for a in event.algorithms]
        return event.algorithms[scores.index(min(scores))].name

    def product_objective(_: int, automata: tuple[Automaton, ...], names: tuple[str, ...]):
        reliability = 1.0
        total = 0.0
        for automaton, name in zip(automata, names, strict=True):
            reliability *= value(automaton, name)
            total += weight * cost(automaton[0], name)
        return 1.0 - reliability + total

    rate = design_objective or product_objective
    best: tuple[float, int, tuple[str, ...]] | None = None
    task_objective: list[float] = []
    through: dict[tuple[Automaton, str], float] = {}
    for d, task in enumerate(machine.grammar.tasks()):
        deciding = deciding_positions(machine, keying, task)
        options = [[a.name for a in machine.event(e).algorithms] for e in task.events]
        least = math.inf
        for names in itertools.product(*options):
            automata = automata_of(machine, keying, task, names)
            run_by: dict[Automaton, str] = {}
            if any(run_by.setdefault(a, n) != n for a, n in zip(automata, names, strict=True)):
                continue  # one automaton, two algorithms
            free = {a for p, a in enumerate(automata) if p not in deciding} - {
                automata[p] for p in deciding
            }
            if any(run_by[a] != local_best(a) for a in free):
                continue
            objective = rate(d, automata, names)
            least = min(least, objective)
            if best is None or objective < best[0]:
                best = (objective, d, names)
            for p in deciding:
                key = (automata[p], names[p])
                through[key] = min(through.get(key, math.inf), objective)
        task_objective.append(least)
    assert best is not None
    return Choice(best[1], best[2], best[0], tuple(task_objective), through)


def local_rule_choice(machine: Machine, keying: str, value: Values) -> tuple[int, tuple[str, ...]]:
    """The previous rule, for the tests that show it fails: every automaton, deciding or not,
    takes its own least-J algorithm as the task is walked; the task of least J."""
    weight = machine.rho
    best: tuple[float, int, tuple[str, ...]] | None = None
    for d, task in enumerate(machine.grammar.tasks()):
        names: list[str] = []
        reliability, total = 1.0, 0.0
        for p, event_id in enumerate(task.events):
            provisional = tuple(names) + tuple(
                machine.event(e).algorithms[0].name for e in task.events[p:]
            )
            automaton = automata_of(machine, keying, task, provisional)[p]
            event = machine.event(event_id)
            scores = [1.0 - value(automaton, a.name) + weight * a.cost for a in event.algorithms]
            chosen = event.algorithms[scores.index(min(scores))]
            names.append(chosen.name)
            reliability *= value(automaton, chosen.name)
            total += weight * chosen.cost
        objective = 1.0 - reliability + total
        if best is None or objective < best[0]:
            best = (objective, d, tuple(names))
    assert best is not None
    return best[1], best[2]

"""Learned machines for the model checker: a learned machine's probabilities in one state.

:class:`Learned` holds the probabilities of a learned machine's productions and of its
Coordination automata, keyed by event (the paper's), by task or by context learning key, as
:class:`im_drake.hierarchy.Hierarchy` keys them. :func:`read_learned` reads them from a ``learn``
output's ``summary.json``; :func:`most_probable_design` is the design the learned machine runs
along its most probable choices. :func:`analysis.prism.prism_dtmc` writes the learned machine as a
DTMC and :func:`analysis.storm.verify_learned` checks it.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from im_drake.design import (
    Design,
    LearnedProbabilities,
    ReliabilitySource,
    evaluate_design,
    normalised_probabilities,
)
from im_drake.hierarchy import KEYINGS, Hierarchy, Keying
from im_drake.inputs import read_text_input
from im_drake.machine import Machine, Task


@dataclass(frozen=True)
class Learned:
    """A learned machine's probabilities for one environment state.

    ``productions`` maps a production's string (``"S -> e3 A"``) to its probability in its
    conflict set. ``algorithms`` maps (event id, key, algorithm name) to the probability of the
    algorithm in the Coordination automaton ``(event, key)``; the key is ``""`` (``keying="event"``,
    the paper's one automaton per event, and events without a context under ``"context"``), the
    task's events (``"task"``: ``"e3 e4 e1 e2 e4 e1"``) or the context's learning key
    (``"context"``: ``"stereo"``), as :class:`im_drake.hierarchy.Hierarchy` keys its automata.
    Conflict sets with one production and events with one algorithm may be left out.
    """

    productions: Mapping[str, float]
    algorithms: Mapping[tuple[str, str, str], float]
    keying: Keying = "event"

    @classmethod
    def per_event(cls, learned: LearnedProbabilities) -> Learned:
        """The same probabilities with one automaton per event."""
        return cls(
            learned.productions,
            {(e, "", a): p for (e, a), p in learned.algorithms.items()},
            "event",
        )

    def production_probabilities(self, machine: Machine) -> tuple[float, ...]:
        """Validated probability of every production, by production index."""
        return LearnedProbabilities(self.productions, {}).production_probabilities(machine)

    def automata(self, machine: Machine) -> dict[tuple[str, str], str]:
        """Every automaton ``(event, key)`` of the machine under this keying, with its label
        (``e2``, ``e2 @ <task>``, ``e2 [<key>]``)."""
        if self.keying not in KEYINGS:
            raise ValueError(f"keying must be one of {', '.join(KEYINGS)}, got {self.keying!r}")
        hierarchy = Hierarchy(machine, self.keying)
        return {(machine.events[a.event].id, a.key): a.label for a in hierarchy.automata}

    def algorithm_probabilities(self, machine: Machine) -> dict[tuple[str, str], tuple[float, ...]]:
        """Validated probabilities of each automaton's algorithms (file order), by (event, key)."""
        automata = self.automata(machine)
        known = {(e, key, a.name) for (e, key) in automata for a in machine.event(e).algorithms}
        unknown = sorted(set(self.algorithms) - known)
        if unknown:
            raise ValueError(
                f"unknown (event, key, algorithm) triple(s) {unknown} for {self.keying}-keyed "
                f"automata (known automata: {', '.join(automata.values())})"
            )
        result: dict[tuple[str, str], tuple[float, ...]] = {}
        for (event_id, key), label in automata.items():
            event = machine.event(event_id)
            given = [self.algorithms.get((event_id, key, a.name)) for a in event.algorithms]
            if len(given) == 1 and given[0] is None:
                given = [1.0]
            missing = [a.name for a, p in zip(event.algorithms, given, strict=True) if p is None]
            if missing:
                raise ValueError(f"automaton {label!r}: no probability for algorithm(s) {missing}")
            result[(event_id, key)] = normalised_probabilities(
                [float(p) for p in given], f"automaton {label!r}"
            )
        return result

    def occurrence_keys(
        self, machine: Machine, task: Task, algorithms: Sequence[str]
    ) -> tuple[str, ...]:
        """The key of the automaton serving each occurrence of ``task`` run with ``algorithms``
        (an occurrence's key depends on the algorithms of earlier occurrences only)."""
        if self.keying == "event":
            return ("",) * len(task.events)
        if self.keying == "task":
            return (str(task),) * len(task.events)
        contexts = machine.occurrence_contexts(task, algorithms)
        keys = []
        for event_id, value in zip(task.events, contexts, strict=True):
            context = machine.event(event_id).context
            keys.append("" if context is None else context.learned[value])
        return tuple(keys)


def as_learned(learned: Learned | LearnedProbabilities) -> Learned:
    """``learned`` keyed: per-event probabilities (:mod:`im_drake.design`'s) as :class:`Learned`."""
    return learned if isinstance(learned, Learned) else Learned.per_event(learned)


def most_probable_design(
    machine: Machine,
    state: str | int,
    learned: Learned | LearnedProbabilities,
    source: ReliabilitySource | None = None,
    *,
    rho: float | None = None,
) -> Design:
    """The design a learned machine runs most often along its most probable choices: the most
    probable production at each conflict set it passes, then, occurrence by occurrence, the most
    probable algorithm of the automaton that serves it (ties: first in file order). A design with
    an algorithm per occurrence (two occurrences of an event may be served by two automata)."""
    keyed = as_learned(learned)
    production_p = keyed.production_probabilities(machine)
    algorithm_p = keyed.algorithm_probabilities(machine)
    grammar = machine.grammar
    used: list[int] = []
    symbol: str | None = grammar.start
    while symbol is not None:
        chosen = max(grammar.conflict_set(symbol), key=lambda i: (production_p[i], -i))
        used.append(chosen)
        tail = grammar.productions[chosen].rhs[-1]
        symbol = tail if tail in grammar.nonterminals else None
    task = next(t for t in grammar.tasks() if t.productions == tuple(used))
    algorithms: list[str] = []
    for position, event_id in enumerate(task.events):
        event = machine.event(event_id)
        padded = algorithms + [machine.event(e).algorithms[0].name for e in task.events[position:]]
        key = keyed.occurrence_keys(machine, task, padded)[position]
        probabilities = algorithm_p[(event_id, key)]
        best = max(range(len(event.algorithms)), key=lambda j: (probabilities[j], -j))
        algorithms.append(event.algorithms[best].name)
    return evaluate_design(machine, state, task, algorithms, source, rho=rho)


def read_learned(
    summary_path: str | Path, machine: Machine, states: Sequence[int] | None = None
) -> dict[int, Learned]:
    """The final probabilities of a ``learn`` output folder's ``summary.json``, per state index
    (of ``states``, every state by default).

    Each state takes the set of automata named after it (the state was observed), else the one
    ``shared`` set. The keying is read off the Coordination decisions' labels (``e2``,
    ``e2 @ <task>``, ``e2 [<key>]``). Raises :class:`ValueError` naming the file and what is
    wrong: unreadable JSON, another machine, an unknown decision, a missing state.
    """
    path = Path(summary_path)
    where = f"{path}"
    try:
        summary = json.loads(read_text_input(path, "summary"))
    except OSError as error:
        raise ValueError(f"{where}: cannot read it ({error.strerror})") from None
    except json.JSONDecodeError as error:
        raise ValueError(f"{where}: not valid JSON ({error.msg}, line {error.lineno})") from None
    except UnicodeDecodeError as error:
        raise ValueError(
            f"{where}: not UTF-8 text (byte {error.start}); give an `im-drake learn` summary.json"
        ) from None
    try:
        learned_on = summary["machine"]["name"]
        final = summary["final"]
        if not isinstance(final, Mapping):
            raise TypeError
    except (KeyError, TypeError):
        raise ValueError(
            f"{where}: no 'machine' name and 'final' probabilities: not a learn output's "
            "summary.json"
        ) from None
    if learned_on != machine.name:
        raise ValueError(
            f"{where}: learned on machine {learned_on!r}, not {machine.name!r}: verify it with "
            "the machine it was learned on"
        )
    labels = {
        keying: {label: key for key, label in Learned({}, {}, keying).automata(machine).items()}
        for keying in ("event", "context", "task")
    }
    result: dict[int, Learned] = {}
    for index in range(len(machine.states)) if states is None else states:
        state = machine.states[index]
        set_name = state if state in final else "shared"
        if set_name not in final:
            raise ValueError(
                f"{where}: 'final' has no probabilities for state {state!r} (sets: "
                f"{', '.join(final)})"
            )
        productions: dict[str, float] = {}
        decisions: dict[str, dict[str, float]] = {}
        try:
            for row in final[set_name]:
                level, decision, name = row["level"], row["decision"], row["alternative"]
                probability = row["probability"]
                if isinstance(probability, bool) or not isinstance(probability, int | float):
                    raise TypeError
                if level == "organization":
                    productions[name] = float(probability)
                elif level == "coordination":
                    decisions.setdefault(decision, {})[name] = float(probability)
                else:
                    raise TypeError
        except (KeyError, TypeError):
            raise ValueError(
                f"{where}: final.{set_name} must list rows with 'level' (organization or "
                "coordination), 'decision', 'alternative' and a numeric 'probability'"
            ) from None
        keying = next((k for k, known in labels.items() if set(decisions) <= set(known)), None)
        if keying is None:
            unknown = sorted(set(decisions) - set(labels["event"]) - set(labels["context"]))
            raise ValueError(
                f"{where}: Coordination decision(s) {unknown[:3]} are no automata of machine "
                f"{machine.name!r} (keyed by event, task or context)"
            )
        algorithms = {
            (*labels[keying][decision], name): p
            for decision, row in decisions.items()
            for name, p in row.items()
        }
        learned = Learned(productions, algorithms, keying)  # type: ignore[arg-type]
        try:
            learned.production_probabilities(machine)
            learned.algorithm_probabilities(machine)
        except ValueError as error:
            raise ValueError(f"{where}: final.{set_name}: {error}") from None
        result[index] = learned
    return result

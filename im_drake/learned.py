"""A learned machine: the probabilities of its productions and of its Coordination automata in one
environment state, keyed by automaton as :class:`im_drake.hierarchy.Hierarchy` keys them (by
event, the paper's; by task; by context learning key).

:class:`Learned` holds them and validates them against the machine; :func:`most_probable_design`
is the design the learned machine runs along its most probable choices (an algorithm per
occurrence, each from the automaton that serves it); :func:`read_learned` reads them from a
``learn`` output's ``summary.json``, :func:`im_drake.results.learned_probabilities` from a result.
The model checker writes a learned machine as a DTMC (:func:`analysis.prism.prism_dtmc`) and
checks it (:func:`analysis.storm.verify_learned`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from im_drake.design import Design, ReliabilitySource, evaluate_design
from im_drake.hierarchy import KEYINGS, Hierarchy, Keying
from im_drake.inputs import read_text_input
from im_drake.machine import ContextWalk, Machine, Task

PROBABILITY_SUM_TOLERANCE = 1e-6
"""How far from 1 one automaton's learned probabilities may sum (they are then renormalised)."""


def production_keys(machine: Machine) -> list[str]:
    """The key of each production in learned probabilities: its string, ``"S -> e3 A"`` (unique:
    the machine file rejects repeated productions)."""
    return [str(p) for p in machine.grammar.productions]


def automaton_labels(machine: Machine, keying: Keying) -> dict[tuple[str, str], str]:
    """Every automaton ``(event, key)`` of the machine under ``keying``, with its label (``e2``,
    ``e2 @ <task>``, ``e2 [<key>]``)."""
    if keying not in KEYINGS:
        raise ValueError(f"keying must be one of {', '.join(KEYINGS)}, got {keying!r}")
    hierarchy = Hierarchy(machine, keying)
    return {(machine.events[a.event].id, a.key): a.label for a in hierarchy.automata}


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
    def per_event(
        cls, productions: Mapping[str, float], algorithms: Mapping[tuple[str, str], float]
    ) -> Learned:
        """One automaton per event (the paper's keying): ``algorithms`` maps (event id,
        algorithm name) to its probability."""
        return cls(productions, {(e, "", a): p for (e, a), p in algorithms.items()}, "event")

    @classmethod
    def converged_on(cls, machine: Machine, design: Design) -> Learned:
        """The probabilities of a machine that has converged on ``design`` (a per-event design):
        1 on its productions and algorithms, 0 elsewhere. A conflict set the design does not pass
        through, and an event it does not contain, put probability 1 on their first alternative."""
        chosen_algorithms = design.algorithm_per_event
        used = set(design.task.productions)
        grammar = machine.grammar
        names = production_keys(machine)
        productions = {}
        for lhs in grammar.nonterminals:
            members = grammar.conflict_set(lhs)
            preferred = next((k for k in members if k in used), members[0])
            for k in members:
                productions[names[k]] = 1.0 if k == preferred else 0.0
        algorithms = {}
        for event in machine.events:
            preferred_name = chosen_algorithms.get(event.id, event.algorithms[0].name)
            for algorithm in event.algorithms:
                algorithms[(event.id, "", algorithm.name)] = float(algorithm.name == preferred_name)
        return cls(productions, algorithms, "event")

    def production_probabilities(self, machine: Machine) -> tuple[float, ...]:
        """Validated probability of every production of ``machine``, by production index."""
        names = production_keys(machine)
        unknown = sorted(set(self.productions) - set(names))
        if unknown:
            raise ValueError(f"unknown production(s) {unknown} (known: {names})")
        probabilities = [0.0] * len(names)
        for lhs in machine.grammar.nonterminals:
            members = machine.grammar.conflict_set(lhs)
            given = [self.productions.get(names[i]) for i in members]
            if len(members) == 1 and given[0] is None:
                given = [1.0]
            missing = [names[i] for i, p in zip(members, given, strict=True) if p is None]
            if missing:
                raise ValueError(f"conflict set {lhs!r}: no probability for {missing}")
            normalised = normalised_probabilities(
                [float(p) for p in given if p is not None], f"conflict set {lhs!r}"
            )
            for i, p in zip(members, normalised, strict=True):
                probabilities[i] = p
        return tuple(probabilities)

    def automata(self, machine: Machine) -> dict[tuple[str, str], str]:
        """Every automaton ``(event, key)`` of the machine under this keying, with its label."""
        return automaton_labels(machine, self.keying)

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


def normalised_probabilities(probabilities: list[float], where: str) -> tuple[float, ...]:
    """``probabilities`` rescaled to sum to exactly 1; a :class:`ValueError` naming ``where`` if
    one lies outside [0, 1] or they sum to more than :data:`PROBABILITY_SUM_TOLERANCE` off 1."""
    if any(not 0.0 <= p <= 1.0 for p in probabilities):
        raise ValueError(f"{where}: probabilities {probabilities} must lie in [0, 1]")
    total = math.fsum(probabilities)
    if abs(total - 1.0) > PROBABILITY_SUM_TOLERANCE:
        raise ValueError(f"{where}: probabilities {probabilities} sum to {total!r}, not 1")
    return tuple(p / total for p in probabilities)


def most_probable_task(machine: Machine, learned: Learned) -> Task:
    """The task of the most probable production at each conflict set along the walk (ties: first
    in file order)."""
    grammar = machine.grammar
    production_p = learned.production_probabilities(machine)
    used: list[int] = []
    symbol: str | None = grammar.start
    while symbol is not None:
        members = grammar.conflict_set(symbol)
        chosen = max(members, key=lambda i: (production_p[i], -i))
        used.append(chosen)
        tail = grammar.productions[chosen].rhs[-1]
        symbol = tail if tail in grammar.nonterminals else None
    return grammar.task_of[tuple(used)]


def most_probable_design(
    machine: Machine,
    state: str | int,
    learned: Learned,
    source: ReliabilitySource | None = None,
    *,
    rho: float | None = None,
) -> Design:
    """The design a learned machine runs most often along its most probable choices: the most
    probable production at each conflict set it passes, then, occurrence by occurrence, the most
    probable algorithm of the automaton that serves it (ties: first in file order). A design with
    an algorithm per occurrence (two occurrences of an event may be served by two automata)."""
    task = most_probable_task(machine, learned)
    algorithm_p = learned.algorithm_probabilities(machine)
    algorithms: list[str] = []
    walk = ContextWalk(machine)  # each occurrence's key from the algorithms before it
    for event_id in task.events:
        event = machine.event(event_id)
        if learned.keying == "task":
            key = str(task)
        elif learned.keying == "event" or event.context is None:
            key = ""
        else:
            key = event.context.learned[walk.value(event_id)]
        probabilities = algorithm_p[(event_id, key)]
        best = max(range(len(event.algorithms)), key=lambda j: (probabilities[j], -j))
        algorithms.append(event.algorithms[best].name)
        walk.ran(event_id, algorithms[-1])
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
        keying: {label: key for key, label in automaton_labels(machine, keying).items()}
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

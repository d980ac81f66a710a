"""An Intelligent Machine's description: events, their algorithms, a stochastic regular grammar.

A machine file is TOML (see README "Machine file"). :func:`load_machine` parses and validates it;
every problem is reported as a :class:`MachineError` whose message names the offending key or
production and says how to fix it.
"""

from __future__ import annotations

import difflib
import functools
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

PROBABILITY_TOLERANCE = 1e-9

MAX_RHO = 1e6
"""Largest ``rho`` a machine file may give: with costs up to :data:`MAX_COST` every ``J`` stays a
finite float (``rho * C`` at most 1e12 per event)."""

MAX_COST = 1e6
"""Largest cost of an algorithm a machine file may give (see :data:`MAX_RHO`)."""

KNOWN_KEYS: dict[str, tuple[str, ...]] = {
    "top level": ("machine", "events", "grammar"),
    "machine": ("name", "rho", "states"),
    "event": ("description", "algorithms", "context"),
    "algorithm": ("cost", "reliability"),
    "grammar": ("start", "productions"),
    "production": ("lhs", "rhs", "p"),
}
"""The keys each table of a machine file may hold; any other key is an error (a typo)."""

RESERVED_IN_NAMES: dict[str, str] = {
    "@": "'e2 @ <task>' (a Coordination automaton keyed by task)",
    "(": "'e2(MSD4)' (a design)",
    ")": "'e2(MSD4)' (a design)",
    ":": "'e3:M0' (a design given to replay)",
    "->": "'S -> e3 A' (a production)",
}
"""Separators the labels of outputs are built with, so forbidden in event ids, algorithm names and
non-terminals (as is white space, which separates the words of a task, ``e3 e4 e1``)."""


class MachineError(ValueError):
    """A machine description is invalid. The message names the place and the fix."""


@dataclass(frozen=True)
class Algorithm:
    """A primitive algorithm that translates one event.

    ``reliability`` holds one success probability per environment state; it is only used by the
    table environment (the HLSA itself never reads it). ``None`` when the machine file gives none.
    """

    name: str
    cost: float
    reliability: tuple[float, ...] | None = None


@dataclass(frozen=True)
class Event:
    """A primitive event (a terminal of the grammar) and its algorithms, in file order."""

    id: str
    description: str
    algorithms: tuple[Algorithm, ...]

    def algorithm_index(self, name: str) -> int:
        for index, algorithm in enumerate(self.algorithms):
            if algorithm.name == name:
                return index
        known = ", ".join(a.name for a in self.algorithms)
        raise MachineError(f"event {self.id!r} has no algorithm {name!r} (known: {known})")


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
                prefix = (used + (index,), emitted + words)
                stack.extend((nxt, *prefix) for nxt in reversed(members[tail]))
        return tuple(found)


@dataclass(frozen=True)
class Machine:
    """An Intelligent Machine for one command: states, events with algorithms, grammar, ``rho``."""

    name: str
    rho: float
    states: tuple[str, ...]
    events: tuple[Event, ...]
    grammar: Grammar

    def event(self, event_id: str) -> Event:
        for event in self.events:
            if event.id == event_id:
                return event
        known = ", ".join(e.id for e in self.events)
        raise MachineError(f"unknown event {event_id!r} (known: {known})")

    def event_index(self, event_id: str) -> int:
        return self.events.index(self.event(event_id))

    def state_index(self, state: str | int) -> int:
        if isinstance(state, int) and not isinstance(state, bool):
            if 0 <= state < len(self.states):
                return state
        elif state in self.states:
            return self.states.index(state)
        known = ", ".join(f"{i} ({s})" for i, s in enumerate(self.states))
        raise MachineError(f"unknown environment state {state!r} (known: {known})")

    def cost_function(self, reliability: float, cost: float) -> float:
        """Eq. 1: ``J = 1 - R + rho * C``."""
        return 1.0 - reliability + self.rho * cost

    @property
    def has_reliabilities(self) -> bool:
        """True when every algorithm carries a reliability per state (the table environment)."""
        return all(a.reliability is not None for e in self.events for a in e.algorithms)


# ---------------------------------------------------------------------------------------------
# Loading and validation


SHIPPED_MACHINES = {"grab-strut": "grab_strut.toml", "grab-strut-drake": "grab_strut_drake.toml"}
"""Machines shipped in the package, by name: the paper's (Table 1) and its Drake twin (no
reliabilities, ``rho = 0.5``)."""


def default_machine_path() -> Path:
    """The paper's Grab-Strut machine (with DESIGN.md's a-priori pseudo-event ``e0``)."""
    return shipped_machine_path("grab-strut")


def shipped_machine_path(name: str) -> Path:
    return Path(str(resources.files("im_drake") / "data" / SHIPPED_MACHINES[name]))


def load_machine(path: str | Path | None = None) -> Machine:
    """Load and validate a machine file (the paper's Grab-Strut machine when ``path`` is None).

    ``path`` may also name a shipped machine (:data:`SHIPPED_MACHINES`) when no such file exists.
    """
    if path is None:
        path = default_machine_path()
    elif not Path(path).exists() and str(path) in SHIPPED_MACHINES:
        path = shipped_machine_path(str(path))
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise MachineError(f"{path}: cannot read the machine file ({error.strerror})") from None
    except UnicodeDecodeError as error:
        raise MachineError(
            f"{path}: not a UTF-8 text file (byte {error.object[error.start]:#04x} at offset "
            f"{error.start}): a machine file is TOML, saved as UTF-8"
        ) from None
    return parse_machine(text, source=str(path))


def parse_machine(text: str, source: str = "<machine>") -> Machine:
    """Parse and validate machine TOML text; ``source`` names the file in error messages."""
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise MachineError(f"{source}: not valid TOML: {error}") from None
    return machine_from_dict(document, source)


def machine_from_dict(document: Mapping[str, Any], source: str = "<machine>") -> Machine:
    """Build a validated :class:`Machine` from the parsed TOML document."""
    where = _Where(source)
    _check_known_keys(document, where)
    header = _table(document, "machine", where)
    name = _string(header, "name", where.key("machine"))
    rho_place = where.key("machine.rho")
    rho = _at_most(_non_negative(header.get("rho"), rho_place), MAX_RHO, rho_place)
    states = _states(header.get("states"), where.key("machine.states"))
    events = _events(_table(document, "events", where), len(states), where)
    grammar = _grammar(_table(document, "grammar", where), {e.id for e in events}, where)
    machine = Machine(name=name, rho=rho, states=states, events=events, grammar=grammar)
    _check_names(machine, where)
    return machine


def _check_known_keys(document: Mapping[str, Any], where: _Where) -> None:
    """Raise naming the first key that no table of a machine file has (see :data:`KNOWN_KEYS`).

    Only tables are looked into; a value of the wrong type is left to the validators after.
    """
    _known(document, "top level", where)
    for table in ("machine", "grammar"):
        if isinstance(document.get(table), Mapping):
            _known(document[table], table, where.key(table))
    events = document.get("events")
    for event_id, body in events.items() if isinstance(events, Mapping) else ():
        if not isinstance(body, Mapping):
            continue
        _known(body, "event", where.key(f"events.{event_id}"))
        algorithms = body.get("algorithms")
        for name, spec in algorithms.items() if isinstance(algorithms, Mapping) else ():
            if isinstance(spec, Mapping):
                _known(spec, "algorithm", where.key(f"events.{event_id}.algorithms.{name}"))
    grammar = document.get("grammar")
    productions = grammar.get("productions") if isinstance(grammar, Mapping) else None
    for index, item in enumerate(productions if isinstance(productions, list) else ()):
        if isinstance(item, Mapping):
            _known(item, "production", where.key("grammar"), f"production {index}: ")


def _known(table: Mapping[str, Any], kind: str, where: _Where, prefix: str = "") -> None:
    allowed = KNOWN_KEYS[kind]
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(key, allowed, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise where.error(f"{prefix}unknown key {key!r}: {hint}(known: {', '.join(allowed)})")


def _check_names(machine: Machine, where: _Where) -> None:
    """Raise naming a state, event, algorithm or non-terminal whose name cannot be written in the
    labels and files of the outputs (see :data:`RESERVED_IN_NAMES`)."""
    if not machine.name.isprintable():
        raise where.key("machine").error(
            f"name {machine.name!r} holds a control character: give a printable name"
        )
    for state in machine.states:
        if not state.isprintable():
            raise where.key("machine.states").error(
                f"state name {state!r} holds a control character (e.g. a NUL or a line break): "
                f"give printable names"
            )
    for event in machine.events:
        _symbol(event.id, "event id", where.key(f"events.{event.id}"))
        for algorithm in event.algorithms:
            place = where.key(f"events.{event.id}.algorithms.{algorithm.name}")
            _symbol(algorithm.name, "algorithm name", place)
    for lhs in machine.grammar.nonterminals:
        _symbol(lhs, "non-terminal", where.key("grammar"))


def _symbol(name: str, what: str, where: _Where) -> None:
    rule = "names are one word of printable characters without '@', '(', ')', ':' or '->'"
    for separator, usage in RESERVED_IN_NAMES.items():
        if separator in name:
            raise where.error(
                f"{what} {name!r} contains {separator!r}, the separator of labels such as "
                f"{usage}: rename it ({rule})"
            )
    if not name.isprintable() or any(c.isspace() for c in name):
        raise where.error(
            f"{what} {name!r} holds white space or a control character, which separates the words "
            f"of a task ('e3 e4 e1'): rename it ({rule})"
        )


@dataclass(frozen=True)
class _Where:
    source: str
    place: str = ""

    def key(self, place: str) -> _Where:
        return _Where(self.source, place)

    def error(self, message: str) -> MachineError:
        location = f"{self.source}: [{self.place}]" if self.place else f"{self.source}:"
        return MachineError(f"{location} {message}")


def _table(document: Mapping[str, Any], key: str, where: _Where) -> Mapping[str, Any]:
    value = document.get(key)
    if not isinstance(value, Mapping):
        raise where.error(f"missing table [{key}]: add it (see the README's machine file format)")
    return value


def _string(table: Mapping[str, Any], key: str, where: _Where) -> str:
    value = table.get(key)
    if not isinstance(value, str) or not value.strip():
        raise where.error(f"'{key}' must be a non-empty string")
    return value


def _number(value: Any, where: _Where, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise where.error(f"{what} must be a finite number, got {value!r}")
    return float(value)


def _at_most(value: float, limit: float, where: _Where) -> float:
    """``value`` unless it exceeds ``limit`` (an error naming the limit)."""
    if value > limit:
        raise where.error(
            f"must be <= {limit:g} (the limit that keeps J = 1 - R + rho C finite), got {value!r}"
        )
    return value


def _non_negative(value: Any, where: _Where) -> float:
    if value is None:
        raise where.error("is missing: give a number >= 0")
    number = _number(value, where, "the value")
    if number < 0:
        raise where.error(f"must be >= 0, got {number!r}")
    return number


def _states(value: Any, where: _Where) -> tuple[str, ...]:
    if value is None:
        return ("default",)
    if (
        not isinstance(value, list)
        or not value
        or not all(isinstance(s, str) and s.strip() for s in value)
    ):
        raise where.error('must be a non-empty list of state names, e.g. ["lights-on"]')
    if len(set(value)) != len(value):
        raise where.error(f"state names must be distinct, got {value!r}")
    return tuple(value)


def _events(table: Mapping[str, Any], n_states: int, where: _Where) -> tuple[Event, ...]:
    if not table:
        raise where.key("events").error("the machine has no events: add [events.<id>] tables")
    events = []
    for event_id, body in table.items():
        place = where.key(f"events.{event_id}")
        if not isinstance(body, Mapping):
            raise place.error("must be a table with 'description' and [algorithms]")
        description = str(body.get("description", event_id))
        algorithms_table = body.get("algorithms")
        if not isinstance(algorithms_table, Mapping) or not algorithms_table:
            raise place.error(
                f"event {event_id!r} has no algorithm: add [events.{event_id}.algorithms.<name>]"
            )
        algorithms = tuple(
            _algorithm(name, spec, n_states, where.key(f"events.{event_id}.algorithms.{name}"))
            for name, spec in algorithms_table.items()
        )
        events.append(Event(event_id, description, algorithms))
    return tuple(events)


def _algorithm(name: str, spec: Any, n_states: int, where: _Where) -> Algorithm:
    if not isinstance(spec, Mapping):
        raise where.error("must be a table with 'cost' (and 'reliability' for the table env)")
    if "cost" not in spec:
        raise where.error("missing 'cost': add cost = <number >= 0>")
    cost_place = where.key(f"{where.place}.cost")
    cost = _at_most(_non_negative(spec["cost"], cost_place), MAX_COST, cost_place)
    reliability = spec.get("reliability")
    if reliability is None:
        return Algorithm(name, cost, None)
    place = where.key(f"{where.place}.reliability")
    if isinstance(reliability, int | float) and not isinstance(reliability, bool):
        reliability = [reliability] * n_states if n_states == 1 else reliability
    if not isinstance(reliability, list) or len(reliability) != n_states:
        raise place.error(
            f"must be a list of {n_states} reliabilities, one per state in machine.states"
        )
    values = tuple(_number(r, place, "each reliability") for r in reliability)
    for state, r in enumerate(values):
        if not 0.0 <= r <= 1.0:
            raise place.error(f"reliability {r!r} for state {state} is outside [0, 1]")
    return Algorithm(name, cost, values)


def _grammar(table: Mapping[str, Any], events: set[str], where: _Where) -> Grammar:
    place = where.key("grammar")
    start = _string(table, "start", place)
    raw = table.get("productions")
    if not isinstance(raw, list) or not raw:
        raise place.error("'productions' must be a non-empty list of {lhs, rhs, p} tables")
    productions = tuple(_production(i, item, place) for i, item in enumerate(raw))
    lhs_set = {p.lhs for p in productions}
    label = {i: f"production {i} ({p})" for i, p in enumerate(productions)}

    for i, p in enumerate(productions):
        if p.lhs in events:
            raise place.error(f"{label[i]}: left-hand side {p.lhs!r} is an event (a terminal)")
        for position, symbol in enumerate(p.rhs):
            if symbol not in events and symbol not in lhs_set:
                raise place.error(
                    f"{label[i]}: unknown symbol {symbol!r} on the right-hand side: it is neither "
                    f"an event in [events] nor the left-hand side of a production"
                )
            if symbol in lhs_set and position != len(p.rhs) - 1:
                raise place.error(
                    f"{label[i]}: non-terminal {symbol!r} must be the last symbol (a stochastic "
                    f"regular grammar is right-linear: X -> e1 e2 Y)"
                )
    seen: dict[tuple[str, tuple[str, ...]], int] = {}
    for i, p in enumerate(productions):
        first = seen.setdefault((p.lhs, p.rhs), i)
        if first != i:
            raise place.error(
                f"{label[i]} repeats production {first}: merge them into one production"
            )
    if start not in lhs_set:
        raise place.error(f"start symbol {start!r} has no production: add one with lhs = {start!r}")

    for lhs in dict.fromkeys(p.lhs for p in productions):
        members = [i for i, p in enumerate(productions) if p.lhs == lhs]
        total = math.fsum(productions[i].p for i in members)
        if abs(total - 1.0) > PROBABILITY_TOLERANCE:
            listed = ", ".join(f"{productions[i].p:g} ({productions[i]})" for i in members)
            raise place.error(
                f"conflict set {lhs!r}: probabilities sum to {total:.12g}, not 1: {listed}; "
                f"make them sum to 1"
            )

    successors = {lhs: set() for lhs in lhs_set}
    for p in productions:
        if p.rhs[-1] in lhs_set:
            successors[p.lhs].add(p.rhs[-1])

    reachable = {start}
    frontier = [start]
    while frontier:
        for nxt in successors[frontier.pop()]:
            if nxt not in reachable:
                reachable.add(nxt)
                frontier.append(nxt)
    unreachable = [x for x in dict.fromkeys(p.lhs for p in productions) if x not in reachable]
    if unreachable:
        raise place.error(
            f"non-terminal(s) {', '.join(map(repr, unreachable))} cannot be reached from the start "
            f"symbol {start!r}: remove their productions or derive them from {start!r}"
        )

    productive: set[str] = set()
    changed = True
    while changed:
        changed = False
        for p in productions:
            if p.lhs not in productive and (p.rhs[-1] not in lhs_set or p.rhs[-1] in productive):
                productive.add(p.lhs)
                changed = True
    unproductive = [x for x in dict.fromkeys(p.lhs for p in productions) if x not in productive]
    if unproductive:
        raise place.error(
            f"non-terminal(s) {', '.join(map(repr, unproductive))} never derive a string of events "
            f"(unproductive): give each a production that ends without a non-terminal"
        )

    cycle = _find_cycle(successors, start)
    if cycle:
        raise place.error(
            f"the grammar is recursive ({' -> '.join(cycle)}), so its language is infinite; the "
            f"HLSA needs a finite set of tasks: remove the cycle"
        )
    return Grammar(start=start, productions=productions)


def _production(index: int, item: Any, where: _Where) -> Production:
    if not isinstance(item, Mapping):
        raise where.error(
            f"production {index} must be a table {{ lhs = ..., rhs = [...], p = ... }}"
        )
    lhs = item.get("lhs")
    rhs = item.get("rhs")
    if not isinstance(lhs, str) or not lhs:
        raise where.error(f"production {index}: 'lhs' must be a non-terminal name")
    if isinstance(rhs, str):
        rhs = rhs.split()
    if not isinstance(rhs, list) or not rhs or not all(isinstance(s, str) and s for s in rhs):
        raise where.error(
            f"production {index} ({lhs} -> ...): 'rhs' must be a non-empty list of symbols"
        )
    if "p" not in item:
        raise where.error(f"production {index} ({lhs} -> {' '.join(rhs)}): missing probability 'p'")
    p = _number(item["p"], where, f"production {index} ({lhs} -> {' '.join(rhs)}): 'p'")
    if not 0.0 <= p <= 1.0:
        raise where.error(
            f"production {index} ({lhs} -> {' '.join(rhs)}): probability {p!r} is outside [0, 1]"
        )
    return Production(lhs=lhs, rhs=tuple(rhs), p=p)


def _find_cycle(successors: Mapping[str, set[str]], start: str) -> list[str] | None:
    """A cycle of non-terminals reachable from ``start`` (as a closed path), or None.

    Depth first with an explicit stack (successors in sorted order), so any depth is fine.
    """
    on_path: list[str] = [start]
    position = {start: 0}
    pending = [iter(sorted(successors[start]))]
    done: set[str] = set()
    while pending:
        node = next(pending[-1], None)
        if node is None:
            pending.pop()
            finished = on_path.pop()
            del position[finished]
            done.add(finished)
        elif node in position:
            return on_path[position[node] :] + [node]
        elif node not in done:
            position[node] = len(on_path)
            on_path.append(node)
            pending.append(iter(sorted(successors[node])))
    return None

"""The machine file: TOML (its format and every validation rule: ``docs/machine-file.md``).

:func:`load_machine` reads a file, or a shipped machine by name (:data:`SHIPPED_MACHINES`);
:func:`parse_machine` parses TOML text and :func:`machine_from_dict` validates the parsed document
into a :class:`~im_drake.machine.Machine`. Every problem is reported as a
:class:`~im_drake.machine.MachineError` whose message names the offending key or production and
says how to fix it.
"""

from __future__ import annotations

import functools
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from im_drake.inputs import did_you_mean, read_text_input
from im_drake.machine import (
    Algorithm,
    Context,
    Event,
    Grammar,
    Machine,
    MachineError,
    Production,
    Task,
)

PROBABILITY_TOLERANCE = 1e-9

MAX_TASKS = 200_000
"""The most tasks (complete derivations) a grammar may derive: the learner rates every task at
every iteration, so a larger grammar is refused at load, naming its count."""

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


SHIPPED_MACHINES = {
    "grab-strut": "grab_strut.toml",
    "grab-strut-drake": "grab_strut_drake.toml",
    "grab-strut-drake-table": "grab_strut_drake_table.toml",
    "reactor-drake": "reactor_drake.toml",
    "reactor-drake-table": "reactor_drake_table.toml",
    "sense-filter-control": "sense_filter_control.toml",
}
"""Machines shipped in the package, by name: the paper's (Table 1), its Drake twin (no
reliabilities, ``rho = 0.5``) and the Drake twin with the Drake Monte Carlo's reliabilities as its
table; the CSTR in Drake (``docs/reactor.md``) and its Monte Carlo table; and a small
process-control machine whose sensor decides which filter works (the decision rule's example,
docs/design.md)."""


def default_machine_path() -> Path:
    """The paper's Grab-Strut machine (with ``docs/design.md``'s a-priori pseudo-event ``e0``)."""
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
        text = read_text_input(path, "machine file", MachineError)
    except FileNotFoundError:
        shipped = list(SHIPPED_MACHINES)
        raise MachineError(
            f"{path}: no such machine file, nor a shipped machine of that name: "
            f"{did_you_mean(str(path), shipped)}(shipped machines: {', '.join(shipped)})"
        ) from None
    except UnicodeDecodeError as error:
        raise MachineError(
            f"{path}: not a UTF-8 text file (byte {error.object[error.start]:#04x} at offset "
            f"{error.start}): a machine file is TOML, saved as UTF-8"
        ) from None
    return parse_machine(text, source=str(path))


def parse_machine(text: str, source: str = "<machine>") -> Machine:
    """Parse and validate machine TOML text; ``source`` names the file in error messages."""
    if not isinstance(text, str):
        raise MachineError(
            f"{source}: the machine text must be a str (TOML), got {type(text).__name__}"
        )
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise MachineError(f"{source}: not valid TOML: {error}") from None
    return machine_from_dict(document, source)


def machine_from_dict(document: Mapping[str, Any], source: str = "<machine>") -> Machine:
    """Build a validated :class:`Machine` from the parsed TOML document."""
    where = _Where(source)
    if not isinstance(document, Mapping):
        raise where.error(
            f"the document must be a table (a mapping of 'machine', 'events' and 'grammar'), "
            f"got {type(document).__name__}"
        )
    _check_known_keys(document, where)
    header = _table(document, "machine", where)
    name = _string(header, "name", where.key("machine"))
    rho_place = where.key("machine.rho")
    rho = _at_most(_non_negative(header.get("rho"), rho_place), MAX_RHO, rho_place)
    states = _states(header.get("states"), where.key("machine.states"))
    events = _events(_table(document, "events", where), len(states), where)
    grammar = _grammar(_table(document, "grammar", where), {e.id for e in events}, where)
    machine = Machine(name=name, rho=rho, states=states, events=events, grammar=grammar)
    _check_events_used(machine, where)
    _check_names(machine, where)
    _check_contexts(machine, where)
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
            hint = did_you_mean(key, allowed)
            raise where.error(f"{prefix}unknown key {key!r}: {hint}(known: {', '.join(allowed)})")


def _check_events_used(machine: Machine, where: _Where) -> None:
    """Raise naming every declared event that no production uses (placed at the first one's
    table): such an event would never run."""
    used = {symbol for production in machine.grammar.productions for symbol in production.rhs}
    unused = [event.id for event in machine.events if event.id not in used]
    if unused:
        raise where.key(f"events.{unused[0]}").error(
            f"event(s) {', '.join(map(repr, unused))} declared but used by no production of the "
            f"grammar: use each in a production or remove its [events.ID] table"
        )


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
    if not name:
        raise where.error(f"{what} is empty: give it a name ({rule})")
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
    if key not in document:
        raise where.error(f"missing table [{key}]: add it (see docs/machine-file.md)")
    value = document[key]
    if not isinstance(value, Mapping):
        raise where.key(key).error(
            f"must be a table, got {value!r}: replace '{key} = ...' by the table "
            f"(see docs/machine-file.md)"
        )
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
        if not event_id:
            raise place.error('event id is empty: give it a name ([events.e1], not [events.""])')
        if not isinstance(body, Mapping):
            raise place.error("must be a table with 'description' and [algorithms]")
        description = str(body.get("description", event_id))
        algorithms_table = body.get("algorithms")
        if not isinstance(algorithms_table, Mapping) or not algorithms_table:
            raise place.error(
                f"event {event_id!r} has no algorithm: add [events.{event_id}.algorithms.<name>]"
            )
        context = (
            None
            if body.get("context") is None
            else _context(body["context"], where.key(f"events.{event_id}.context"))
        )
        values = None if context is None else tuple(context.values)
        if "" in algorithms_table:
            raise where.key(f"events.{event_id}.algorithms.").error(
                f"algorithm name is empty: give it a name ([events.{event_id}.algorithms.A], "
                f'not [events.{event_id}.algorithms.""])'
            )
        algorithms = tuple(
            _algorithm(
                name, spec, n_states, values, where.key(f"events.{event_id}.algorithms.{name}")
            )
            for name, spec in algorithms_table.items()
        )
        events.append(Event(event_id, description, algorithms, context))
    return tuple(events)


def _context(table: Any, where: _Where) -> Context:
    example = 'values = { prior = ["e0"], stereo = ["e3:M0", "e3:M1"] }'
    if not isinstance(table, Mapping):
        raise where.error(f"must be a table such as {{ {example} }}")
    unknown = sorted(set(table) - {"values", "learn"})
    if unknown:
        raise where.error(
            f"unknown key(s) {', '.join(unknown)}: a context has 'values' and 'learn'"
        )
    raw = table.get("values")
    if not isinstance(raw, Mapping) or not raw:
        raise where.error(f"needs 'values', a table of context values, e.g. {example}")
    values: dict[str, tuple[tuple[str, str | None], ...]] = {}
    for name, patterns in raw.items():
        _context_name(name, where)
        if not isinstance(patterns, list) or not all(isinstance(p, str) for p in patterns):
            raise where.error(
                f"value {name!r} must be a list of 'event' or 'event:algorithm' strings"
            )
        parsed = []
        for pattern in patterns:
            event, _, algorithm = pattern.partition(":")
            if not event or (":" in pattern and not algorithm):
                raise where.error(
                    f"value {name!r}: {pattern!r} is neither 'event' nor 'event:algorithm'"
                )
            parsed.append((event, algorithm or None))
        values[name] = tuple(parsed)
    if sum(not patterns for patterns in values.values()) > 1:
        empty = ", ".join(repr(n) for n, p in values.items() if not p)
        raise where.error(
            f"values {empty} are all empty: only one value may apply when no source event ran"
        )
    learned = {name: name for name in values}
    pools = table.get("learn", {})
    if not isinstance(pools, Mapping):
        raise where.error('\'learn\' must be a table such as { stereo = ["M0", "M1"] }')
    pooled: dict[str, str] = {}  # value -> the pool that lists it
    for pool, members in pools.items():
        _context_name(pool, where)
        if not isinstance(members, list) or not all(isinstance(m, str) for m in members):
            raise where.error(f"learn.{pool} must be a list of context value names")
        if not members:
            raise where.error(
                f"learn.{pool} is empty: list the context values it pools, or remove it"
            )
        if pool in values and pool not in members:
            raise where.error(
                f"learn.{pool}: the pool's name is the name of another context value: rename it"
            )
        for member in members:
            if member not in values:
                raise where.error(
                    f"learn.{pool}: {member!r} is not a context value (values: {', '.join(values)})"
                )
            if pooled.get(member) == pool:
                raise where.error(f"learn.{pool}: value {member!r} is listed twice: list it once")
            if member in pooled:
                raise where.error(
                    f"learn: value {member!r} is in two pools ({pooled[member]!r}, {pool!r})"
                )
            pooled[member] = learned[member] = pool
    return Context(values=values, learned=learned)


def _context_name(name: str, where: _Where) -> None:
    """Context values and pools name automata (``e2 [stereo]``): one printable word."""
    if not name or not name.isprintable() or any(c.isspace() or c in "[]" for c in name):
        raise where.error(
            f"context name {name!r} must be one word of printable characters without '[' or ']' "
            f"(it names the learner's automata, e.g. 'e2 [stereo]')"
        )
    _symbol(name, "context name", where)


def _check_contexts(machine: Machine, where: _Where) -> None:
    """Contexts name known events and algorithms, cover every algorithm of a source event once,
    form no cycle, and give every occurrence of their event in every task a value."""
    known = {e.id: e for e in machine.events}

    @functools.cache
    def walked() -> dict[str, tuple[set[str], Task | None]]:
        """Per event with a context, in one walk along every task: the sources that run before
        one of its occurrences, and the first task with an occurrence that none precedes."""
        sources = {e.id: set(e.context.sources) for e in machine.events if e.context is not None}
        found: dict[str, tuple[set[str], Task | None]] = {e: (set(), None) for e in sources}
        for task in machine.grammar.tasks():
            seen: set[str] = set()
            for e in task.events:
                if e in sources:
                    before = sources[e] & seen
                    found[e][0].update(before)
                    if not before and found[e][1] is None:
                        found[e] = (found[e][0], task)
                seen.add(e)
        return found

    for event in machine.events:
        context = event.context
        if context is None:
            continue
        place = where.key(f"events.{event.id}.context")
        covered: dict[tuple[str, str], str] = {}
        for name, patterns in context.values.items():
            for source, algorithm in patterns:
                if source not in known:
                    raise place.error(
                        f"value {name!r}: unknown event {source!r} (events: {', '.join(known)})"
                    )
                names = [a.name for a in known[source].algorithms]
                if algorithm is not None and algorithm not in names:
                    raise place.error(
                        f"value {name!r}: event {source!r} has no algorithm {algorithm!r} "
                        f"(algorithms: {', '.join(names)})"
                    )
                for a in names if algorithm is None else [algorithm]:
                    if covered.setdefault((source, a), name) != name:
                        raise place.error(
                            f"{source}:{a} gives two context values ({covered[(source, a)]!r} "
                            f"and {name!r}): each execution must give one"
                        )
        for source in context.sources:
            missing = [a.name for a in known[source].algorithms if (source, a.name) not in covered]
            if missing:
                raise place.error(
                    f"event {source!r} is a source of this context but its algorithm(s) "
                    f"{', '.join(missing)} give no value: add them to a value (or name the event "
                    f"alone, '{source}', for all of its algorithms)"
                )
            if source not in walked()[event.id][0]:
                raise place.error(
                    f"event {source!r} never runs before {event.id!r} in any task, so it cannot "
                    f"be part of its context: remove it"
                )
        unvalued = walked()[event.id][1]
        if context.otherwise is None and unvalued is not None:
            raise place.error(
                f"in task '{unvalued}', {event.id} runs before any of its context's "
                f"events ({', '.join(context.sources)}): add a value with an empty "
                f"list for that case, e.g. none = []"
            )
    cycle = _find_cycle(
        {e.id: set() if e.context is None else set(e.context.sources) for e in machine.events},
        None,
    )
    if cycle:
        raise where.key("events").error(
            f"contexts form a cycle ({' -> '.join(cycle)}): an event's outcome cannot depend on "
            f"itself; remove one of these dependencies"
        )


def _algorithm(
    name: str, spec: Any, n_states: int, contexts: tuple[str, ...] | None, where: _Where
) -> Algorithm:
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
    if isinstance(reliability, Mapping):
        if contexts is None:
            raise place.error(
                "a table of reliabilities per context value needs a [context] on the event; "
                "give a list with one reliability per state instead"
            )
        if set(reliability) != set(contexts):
            missing = [c for c in contexts if c not in reliability]
            extra = [c for c in reliability if c not in contexts]
            raise place.error(
                f"needs one entry per context value ({', '.join(contexts)})"
                + (f"; missing {', '.join(missing)}" if missing else "")
                + (f"; unknown {', '.join(extra)}" if extra else "")
            )
        conditional = {
            c: _state_reliabilities(reliability[c], n_states, place.key(f"{place.place}.{c}"))
            for c in contexts
        }
        return Algorithm(name, cost, None, conditional)
    values = _state_reliabilities(reliability, n_states, place)
    if contexts is not None:
        return Algorithm(name, cost, values, {c: values for c in contexts})
    return Algorithm(name, cost, values)


def _state_reliabilities(reliability: Any, n_states: int, place: _Where) -> tuple[float, ...]:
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
    return values


def _grammar(table: Mapping[str, Any], events: set[str], where: _Where) -> Grammar:
    place = where.key("grammar")
    start = _string(table, "start", place)
    raw = table.get("productions")
    if not isinstance(raw, list) or not raw:
        raise place.error("'productions' must be a non-empty list of {lhs, rhs, p} tables")
    productions = tuple(_production(i, item, place) for i, item in enumerate(raw))
    lhs_set = {p.lhs for p in productions}
    label = {i: f"production {i} ({p})" for i, p in enumerate(productions)}

    # Left-hand sides first: an event there would pass for a non-terminal on right-hand sides.
    for i, p in enumerate(productions):
        if p.lhs in events:
            raise place.error(
                f"{label[i]}: left-hand side {p.lhs!r} is an event (a terminal); use a "
                f"non-terminal (a name that is not in [events])"
            )
    for i, p in enumerate(productions):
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
    if start in events:
        raise place.error(
            f"start symbol {start!r} is an event (a terminal); start must be a non-terminal, "
            f"a left-hand side such as {productions[0].lhs!r}"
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
    tasks = _count_tasks(productions, lhs_set, start)
    if tasks > MAX_TASKS:
        raise place.error(
            f"the grammar derives {tasks} tasks, more than the limit of {MAX_TASKS} (the "
            f"learner rates every task at every iteration): make the grammar smaller"
        )
    return Grammar(start=start, productions=productions)


def _count_tasks(productions: tuple[Production, ...], nonterminals: set[str], start: str) -> int:
    """The number of complete derivations from ``start`` of an acyclic grammar, without listing
    them: ``count(X)`` is the sum over X's productions of the count of its tail (1 without)."""
    count: dict[str, int] = {}
    by_lhs: dict[str, list[Production]] = {}
    for production in productions:
        by_lhs.setdefault(production.lhs, []).append(production)
    stack = [start]
    while stack:
        symbol = stack[-1]
        tails = [p.rhs[-1] for p in by_lhs[symbol] if p.rhs[-1] in nonterminals]
        pending = [t for t in tails if t not in count]
        if pending:
            stack.extend(pending)
            continue
        stack.pop()
        count[symbol] = sum(
            count[p.rhs[-1]] if p.rhs[-1] in nonterminals else 1 for p in by_lhs[symbol]
        )
    return count[start]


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


def _find_cycle(successors: Mapping[str, set[str]], start: str | None) -> list[str] | None:
    """A cycle of nodes reachable from ``start`` (from any node when None), as a closed path.

    Depth first with an explicit stack (successors in sorted order), so any depth is fine.
    """
    done: set[str] = set()
    for root in [start] if start is not None else list(successors):
        if root in done:
            continue
        on_path: list[str] = [root]
        position = {root: 0}
        pending = [iter(sorted(successors[root]))]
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

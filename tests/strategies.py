"""Hypothesis strategies shared by the test modules: random small machines, with and without
contexts."""

from __future__ import annotations

from typing import Any

from hypothesis import strategies as st

from im_drake.machine import Machine
from im_drake.machine_file import machine_from_dict

# Names with characters PRISM identifiers cannot hold, and pairs that sanitise alike ("e.2",
# "e_2"), so that the model-checking tests exercise the identifier mapping too.
EVENT_NAMES = ("e1", "move-arm", "e.2", "e_2")
ALGORITHM_NAMES = ("PI", "M-0", "a.b", "a_b")

unit = st.floats(min_value=0.0, max_value=1.0, allow_nan=False)


@st.composite
def machines(draw: st.DrawFn, max_nonterminals: int = 3) -> Machine:
    """Random small machines: 1-3 events with 1-3 algorithms, 1-2 states, and an acyclic
    right-linear grammar whose non-terminal N_i only derives later ones (N_i -> N_i+1 first, so
    every non-terminal is reachable and productive)."""
    n_states = draw(st.integers(1, 2))
    event_ids = draw(st.lists(st.sampled_from(EVENT_NAMES), min_size=1, max_size=3, unique=True))
    events: dict[str, Any] = {}
    for event_id in event_ids:
        names = draw(
            st.lists(st.sampled_from(ALGORITHM_NAMES), min_size=1, max_size=3, unique=True)
        )
        events[event_id] = {
            "description": f"random event {event_id}",
            "algorithms": {
                name: {
                    "cost": draw(unit),
                    "reliability": draw(st.lists(unit, min_size=n_states, max_size=n_states)),
                }
                for name in names
            },
        }
    n_nonterminals = draw(st.integers(1, max_nonterminals))
    symbols = [f"N{i}" for i in range(n_nonterminals)]
    productions = []
    for i, lhs in enumerate(symbols):
        later = symbols[i + 1 :]
        alternatives: list[list[str]] = []
        for m in range(draw(st.integers(1, 3))):
            if m == 0 and later:
                tail: str | None = later[0]
            elif later:
                tail = draw(st.none() | st.sampled_from(later))
            else:
                tail = None
            words = draw(
                st.lists(st.sampled_from(event_ids), min_size=0 if tail else 1, max_size=2)
            )
            rhs = words + ([tail] if tail else [])
            if rhs not in alternatives:  # a duplicate production would be ambiguous
                alternatives.append(rhs)
        productions += [
            {"lhs": lhs, "rhs": rhs, "p": 1.0 / len(alternatives)} for rhs in alternatives
        ]
    used = {symbol for production in productions for symbol in production["rhs"]}
    events = {event_id: body for event_id, body in events.items() if event_id in used}
    document = {
        "machine": {
            "name": "random",
            "rho": draw(st.floats(0.0, 2.0, allow_nan=False)),
            "states": [f"s{i}" for i in range(n_states)],
        },
        "events": events,
        "grammar": {"start": "N0", "productions": productions},
    }
    return machine_from_dict(document, source="<hypothesis>")


# ---------------------------------------------------------------------------------------------
# Random machines with contexts

VALUE_NAMES = ("a", "b-1", "b_1")


@st.composite
def context_machines(draw: st.DrawFn) -> Machine:
    """Random small machines (test_design.machines, two events or more) where events declare a
    context (the first that can, and others at random): sources
    drawn among the events that precede them in some task (no cycle), each source or each of its
    algorithms giving a value, an empty value where an occurrence can come before every source,
    and sometimes two values pooled for learning; reliabilities per value and state."""
    base = draw(machines().filter(lambda m: len(m.events) >= 2))
    tasks = base.grammar.tasks()
    document: dict[str, Any] = {
        "machine": {"name": base.name, "rho": base.rho, "states": list(base.states)},
        "events": {
            e.id: {
                "description": e.description,
                "algorithms": {a.name: {"cost": a.cost} for a in e.algorithms},
            }
            for e in base.events
        },
        "grammar": {
            "start": base.grammar.start,
            "productions": [
                {"lhs": p.lhs, "rhs": list(p.rhs), "p": p.p} for p in base.grammar.productions
            ],
        },
    }
    depends: dict[str, set[str]] = {e.id: set() for e in base.events}

    def reaches(start: str, goal: str) -> bool:
        frontier, seen = [start], set()
        while frontier:
            node = frontier.pop()
            if node == goal:
                return True
            if node not in seen:
                seen.add(node)
                frontier.extend(depends[node])
        return False

    n_states = len(base.states)
    for event in base.events:
        candidates = [
            s.id
            for s in base.events
            if s.id != event.id
            and not reaches(s.id, event.id)
            and any(
                s.id in task.events[:position]
                for task in tasks
                for position, e in enumerate(task.events)
                if e == event.id
            )
        ]
        body = document["events"][event.id]
        first = not any("context" in b for b in document["events"].values())
        if not candidates or not (first or draw(st.booleans())):
            for algorithm in event.algorithms:
                body["algorithms"][algorithm.name]["reliability"] = draw(
                    st.lists(unit, min_size=n_states, max_size=n_states)
                )
            continue
        sources = draw(st.lists(st.sampled_from(candidates), min_size=1, unique=True))
        depends[event.id] = set(sources)
        values: dict[str, list[str]] = {}
        for source in sources:
            algorithms = [a.name for a in base.event(source).algorithms]
            if draw(st.booleans()):
                values.setdefault(draw(st.sampled_from(VALUE_NAMES)), []).append(source)
            else:
                for algorithm in algorithms:
                    name = draw(st.sampled_from(VALUE_NAMES))
                    values.setdefault(name, []).append(f"{source}:{algorithm}")
        uncovered = any(
            not set(sources) & set(task.events[:position])
            for task in tasks
            for position, e in enumerate(task.events)
            if e == event.id
        )
        if uncovered or draw(st.booleans()):
            values["none"] = []
        context: dict[str, Any] = {"values": values}
        if len(values) >= 2 and draw(st.booleans()):
            context["learn"] = {"pooled": draw(st.sampled_from([list(values)[:2], list(values)]))}
        body["context"] = context
        for algorithm in event.algorithms:
            body["algorithms"][algorithm.name]["reliability"] = {
                value: draw(st.lists(unit, min_size=n_states, max_size=n_states))
                for value in values
            }
    return machine_from_dict(document, source="<hypothesis contexts>")

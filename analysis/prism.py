"""The PRISM text of a machine's decision structure: an MDP of its designs, a DTMC of a learned one.

The machine, in one environment state and with one reliability source, is written as a PRISM
program in phases (the text carries comments that say the same):

1. *derive* -- a production is chosen at each conflict set the derivation reaches (the grammar is
   acyclic, so each conflict set is reached at most once and its choice is kept in ``p_<X>``);
2. *choose* (MDP only) -- an algorithm is chosen for each *slot* that the task contains, before
   anything runs, and kept in ``alg_<slot>``. A slot is an event (``per="event"``: every
   occurrence of the event reuses the choice, as the HLSA's per-event Coordination automata do)
   or an event occurrence (``per="occurrence"``). The costs of all occurrences are charged here;
3. *run* -- the events execute in task order, each succeeding with its algorithm's reliability
   *in its context*; a failure clears ``ok`` and the task goes on, as the learner runs it (every
   event runs and is paid, as ``J`` charges: ``docs/design.md``, "Bottom-up propagation");
4. *failed* -- the task ended with a failure: pays the failure term 1 of ``J``;
5. *done* -- absorbing; labels ``"done"`` and ``"success"`` (done without a failure).

Reward ``"J"`` is ``rho * cost + [failure]`` and reward ``"cost"`` the cost, so for any policy
``E[J] = 1 - R + rho * C`` and ``P(F "success") = R``. As an MDP (:func:`prism_mdp`) every choice
is nondeterministic and made before any outcome is known, so the deterministic schedulers are
exactly the designs of :mod:`im_drake.design` (under the same ``per`` reading): Storm's
``R{"J"}min=? [F "done"]`` is :func:`im_drake.design.optimal_design`'s optimum
(:func:`analysis.storm.storm_optimum`). As a DTMC (:func:`prism_dtmc`) the learned machine
draws: the productions with their probabilities, then each occurrence, when it runs, its
algorithm from the automaton that serves it (:class:`~im_drake.learned.Learned`:
one per event, per (event, task) or per (event, context learning key)), as the learner does.

*Contexts* (:class:`im_drake.machine.Context`). An event with a context succeeds with a
reliability per context value. The PRISM text declares one constant
``R_<event>_<algorithm>_<value>`` per (event, algorithm, context value), and a formula
``R_<event>_<algorithm>`` that selects among them by a state variable ``ctx_<event>``: the run
phase sets it whenever a source event of the context executes (to the value that execution
gives), so it holds the value of the last source event the task ran before the occurrence, as
:meth:`~im_drake.machine.Machine.occurrence_contexts` defines it. Events with equal contexts (e.g.
both grasps of the Drake machine, keyed by the pose source) share one variable. Events without a
context have one constant ``R_<event>_<algorithm>``. Reliabilities come from any
:data:`~im_drake.design.ReliabilitySource` (keyed per context value where an event has one), the
machine file's table by default.

This module writes text only and never imports stormpy: the models can be written, read and
tested where Storm is not installed. :mod:`analysis.storm` builds and checks them.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from im_drake.design import Per, ReliabilitySource, conditional_reliabilities
from im_drake.hierarchy import Keying
from im_drake.learned import Learned, automaton_labels
from im_drake.machine import Context, Event, Machine

DERIVE, CHOOSE, RUN, FAILED, DONE = range(5)
"""Values of the PRISM variable ``phase``."""


class _Namer:
    """Hands out PRISM identifiers: the name with unsupported characters replaced, made unique."""

    def __init__(self, reserved: set[str]) -> None:
        self._taken = set(reserved)

    def take(self, name: str) -> str:
        base = re.sub(r"[^A-Za-z0-9_]", "_", name)
        candidate, suffix = base, 2
        while candidate in self._taken:
            candidate, suffix = f"{base}_{suffix}", suffix + 1
        self._taken.add(candidate)
        return candidate


def _comment(text: str) -> str:
    return " ".join(text.split())


def _select(cases: Sequence[tuple[str, str]], otherwise: str) -> str:
    """``(c1 ? v1 : (c2 ? v2 : otherwise))``: the value of the first true condition."""
    expression = otherwise
    for condition, value in reversed(cases):
        expression = f"({condition} ? {value} : {expression})"
    return expression


@dataclass(frozen=True)
class _Slot:
    """One algorithm choice: an event or one occurrence; ``occurrences``: (production, position)."""

    stem: str
    variable: str
    count: str
    event: Event
    occurrences: tuple[tuple[int, int], ...]
    description: str


@dataclass(frozen=True)
class _ContextVariable:
    """The state variable holding the context value of the events that share ``context``."""

    variable: str
    events: tuple[str, ...]
    context: Context

    @property
    def values(self) -> tuple[str, ...]:
        return tuple(self.context.values)

    @property
    def initial(self) -> int:
        """The value before any source ran (the value with an empty list, else the first: the
        machine file guarantees that a source runs before every occurrence then)."""
        otherwise = self.context.otherwise
        return 0 if otherwise is None else self.values.index(otherwise)

    def is_value(self, names: Sequence[str]) -> str:
        """The condition that the variable holds one of the values ``names``."""
        return " | ".join(f"{self.variable}={self.values.index(n)}" for n in names)


Kind = Literal["MDP", "DTMC"]


class Encoding:
    """The identifiers and structure of one machine's MDP or DTMC (also what
    :mod:`analysis.storm` reads a scheduler's design back with: ``choice_variable``, ``tail``,
    ``words``, ``slot_of``)."""

    def __init__(self, machine: Machine, kind: Kind, per: Per, keying: Keying = "event") -> None:
        if per not in ("event", "occurrence"):
            raise ValueError(f"per must be 'event' or 'occurrence', got {per!r}")
        self.machine = machine
        self.kind = kind
        self.keying = keying
        grammar = machine.grammar
        fixed = {"phase", "nt", "pos", "slot", "ok", "rho"}
        namer = _Namer(fixed | {f"prod_{k}" for k in range(len(grammar.productions))})
        self.nonterminals = grammar.nonterminals
        self.choice_variable = {x: namer.take(f"p_{x}") for x in self.nonterminals}
        self.used = [namer.take(f"used_{k}") for k in range(len(grammar.productions))]
        self.words: list[tuple[str, ...]] = []
        self.tail: list[str | None] = []
        for production in grammar.productions:
            last = production.rhs[-1]
            has_tail = last in self.nonterminals
            self.tail.append(last if has_tail else None)
            self.words.append(production.rhs[:-1] if has_tail else production.rhs)
        # Contexts: one variable per distinct context, shared by the events that declare it.
        self.context_variables: list[_ContextVariable] = []
        self.context_of: dict[str, _ContextVariable] = {}
        for event in machine.events:
            if event.context is None:
                continue
            same = next(
                (v for v in self.context_variables if v.context.values == event.context.values),
                None,
            )
            if same is None:
                same = _ContextVariable(namer.take(f"ctx_{event.id}"), (), event.context)
                self.context_variables.append(same)
            index = self.context_variables.index(same)
            same = _ContextVariable(same.variable, same.events + (event.id,), same.context)
            self.context_variables[index] = same
            for e in same.events:
                self.context_of[e] = same
        # Reliability and cost identifiers: R_<e>_<a> is a constant, or for an event with a
        # context a formula selecting among the constants R_<e>_<a>_<value>.
        self.reliability: dict[tuple[str, str], str] = {}
        self.context_reliability: dict[tuple[str, str, str], str] = {}
        self.cost: dict[tuple[str, str], str] = {}
        for event in machine.events:
            for algorithm in event.algorithms:
                stem = f"{event.id}_{algorithm.name}"
                self.reliability[(event.id, algorithm.name)] = namer.take(f"R_{stem}")
                for value in event.context_values if event.context is not None else ():
                    self.context_reliability[(event.id, algorithm.name, value)] = namer.take(
                        f"R_{stem}_{value}"
                    )
                self.cost[(event.id, algorithm.name)] = namer.take(f"C_{stem}")
        occurrences = [
            (k, j, event_id)
            for k, words in enumerate(self.words)
            for j, event_id in enumerate(words)
        ]
        in_some_task = {e for _, _, e in occurrences}
        self.run_events = tuple(e for e in machine.events if e.id in in_some_task)
        """The events some task runs (the DTMC draws and charges only these)."""
        slots: list[_Slot] = []
        if kind == "DTMC":
            pass  # the DTMC draws each occurrence's algorithm when it runs: no slots
        elif per == "event":
            for event in machine.events:
                where = tuple((k, j) for k, j, e in occurrences if e == event.id)
                if where:
                    slots.append(
                        _Slot(
                            stem=event.id,
                            variable=namer.take(f"alg_{event.id}"),
                            count=namer.take(f"n_{event.id}"),
                            event=event,
                            occurrences=where,
                            description=f"event {event.id}",
                        )
                    )
        else:
            for k, j, event_id in occurrences:
                slots.append(
                    _Slot(
                        stem=f"o{k}_{j}",
                        variable=namer.take(f"alg_o{k}_{j}"),
                        count=namer.take(f"n_o{k}_{j}"),
                        event=machine.event(event_id),
                        occurrences=((k, j),),
                        description=(
                            f"event {event_id} at position {j} of production {k} "
                            f"({grammar.productions[k]})"
                        ),
                    )
                )
        self.slots = tuple(slots)
        self.slot_of = {where: slot for slot in self.slots for where in slot.occurrences}
        self.actions = {
            (slot.variable, algorithm.name): namer.take(f"pick_{slot.stem}_{algorithm.name}")
            for slot in self.slots
            for algorithm in slot.event.algorithms
        }
        # DTMC: learned probabilities. P_<k> per production; Q_<e>_<a> per algorithm, a constant
        # (one automaton for the event) or a formula selecting by the automaton's key among the
        # constants Q_<e>_<a>_<key>.
        self.production_constant = [namer.take(f"P_{k}") for k in range(len(grammar.productions))]
        self.draw_action = {e.id: namer.take(f"run_{e.id}") for e in machine.events}
        self.keys: dict[str, tuple[str, ...]] = {}
        self.task_formula: dict[str, str] = {}
        self.draw: dict[tuple[str, str], str] = {}
        self.draw_constant: dict[tuple[str, str, str], str] = {}
        if kind == "DTMC":
            run_ids = {e.id for e in self.run_events}
            for event_id, key in automaton_labels(machine, keying):
                if event_id not in run_ids:
                    continue
                self.keys.setdefault(event_id, ())
                self.keys[event_id] += (key,)
            if keying == "task":
                for index, task in enumerate(dict.fromkeys(str(t) for t in grammar.tasks())):
                    self.task_formula[task] = namer.take(f"task_{index + 1}")
            for event in self.run_events:
                keys = self.keys[event.id]
                for algorithm in event.algorithms:
                    stem = f"Q_{event.id}_{algorithm.name}"
                    self.draw[(event.id, algorithm.name)] = namer.take(stem)
                    if len(keys) == 1:
                        self.draw_constant[(event.id, keys[0], algorithm.name)] = self.draw[
                            (event.id, algorithm.name)
                        ]
                        continue
                    for n, key in enumerate(keys):
                        suffix = f"t{n + 1}" if keying == "task" else key
                        self.draw_constant[(event.id, key, algorithm.name)] = namer.take(
                            f"{stem}_{suffix}"
                        )

    def reliability_selection(self, event_id: str, algorithm_name: str) -> str:
        """The expression of ``R_<e>_<a>`` for an event with a context: its context variable
        selects the constant of the value it holds."""
        variable = self.context_of[event_id]
        constants = [
            self.context_reliability[(event_id, algorithm_name, value)] for value in variable.values
        ]
        cases = [
            (variable.is_value([v]), c) for v, c in zip(variable.values, constants, strict=True)
        ][1:]
        return _select(cases, constants[0])

    def draw_selection(self, event_id: str, algorithm_name: str) -> str:
        """The expression of ``Q_<e>_<a>`` when several automata serve the event: the context
        variable (context keying) or the task (task keying) selects the automaton."""
        keys = self.keys[event_id]
        constants = [self.draw_constant[(event_id, key, algorithm_name)] for key in keys]
        if self.keying == "task":
            conditions = [self.task_formula[key] for key in keys]
        else:
            variable = self.context_of[event_id]
            # The event's own pools: events with the same context values share one variable
            # (``context_of``), each keeping its own learning pools.
            learned = self.machine.event(event_id).context.learned
            conditions = [
                variable.is_value([v for v in variable.values if learned[v] == key]) for key in keys
            ]
            conditions = [f"({c})" if "|" in c else c for c in conditions]
        return _select(list(zip(conditions, constants, strict=True))[1:], constants[0])

    def context_updates(self, event_id: str, algorithm_name: str) -> str:
        """`` & (ctx'=v)`` for every context of which the execution is a source."""
        updates = [
            f" & ({variable.variable}'="
            f"{variable.values.index(variable.context.value_of(event_id, algorithm_name))})"
            for variable in self.context_variables
            if event_id in variable.context.sources
        ]
        return "".join(updates)

    # -- pieces of commands -------------------------------------------------------------------

    def production_guard(self, k: int) -> str:
        """``p_X = m``: production ``k`` is the ``m``-th of its conflict set ``X``."""
        lhs = self.machine.grammar.productions[k].lhs
        position = self.machine.grammar.conflict_set(lhs).index(k) + 1
        return f"{self.choice_variable[lhs]}={position}"

    def production_update(self, k: int) -> str:
        """``(p_X'=m)``: record that conflict set ``X`` chose production ``k``."""
        lhs = self.machine.grammar.productions[k].lhs
        position = self.machine.grammar.conflict_set(lhs).index(k) + 1
        return f"({self.choice_variable[lhs]}'={position})"

    def start_run(self) -> str:
        start = self.nonterminals.index(self.machine.grammar.start)
        return f"(phase'={RUN}) & (nt'={start}) & (pos'=0)"

    def after_derivation(self, k: int) -> str:
        tail = self.tail[k]
        if tail is not None:
            return f"(nt'={self.nonterminals.index(tail)})"
        return f"(phase'={CHOOSE}) & (slot'=0)" if self.kind == "MDP" else self.start_run()

    def after_slot(self, index: int) -> str:
        if index + 1 < len(self.slots):
            return f"(slot'={index + 1})"
        return self.start_run()

    def after_occurrence(self, k: int, j: int, failed: bool) -> str:
        """Where the run goes after position ``j`` of production ``k`` (``j = -1``: the
        production has no events); ``failed``: that event has just failed."""
        if j + 1 < len(self.words[k]):
            step = f"(pos'={j + 1})"
        elif self.tail[k] is not None:
            step = f"(nt'={self.nonterminals.index(self.tail[k])}) & (pos'=0)"
        elif failed:
            step = f"(phase'={FAILED})"
        else:
            step = f"(phase'=(ok ? {DONE} : {FAILED}))"
        return step + (" & (ok'=false)" if failed else "")

    def outcome_branches(self, k: int, j: int, event_id: str, algorithm: str, weight: str) -> str:
        """``w*R : success + w*(1-R) : failure`` of one execution (``weight`` ``w`` may be "")."""
        r = self.reliability[(event_id, algorithm)]
        updates = self.context_updates(event_id, algorithm)
        return (
            f"{weight}{r} : {self.after_occurrence(k, j, False)}{updates} + "
            f"{weight}(1-{r}) : {self.after_occurrence(k, j, True)}{updates}"
        )


def _header(encoding: Encoding, state_index: int, per: str, rho: float, what: str) -> list[str]:
    machine = encoding.machine
    lines = [
        f"// {encoding.kind} of machine {machine.name!r} in environment state {state_index} "
        f"({machine.states[state_index]}), rho = {rho!r}; written by analysis.model_checking.",
        f"// {what}",
        "// phase 0 derive: one production per conflict set reached (p_<X> = its rank in the set);",
    ]
    if encoding.kind == "MDP":
        lines += [
            "// phase 1 choose: one algorithm per "
            + ("event" if per == "event" else "event occurrence")
            + " of the task, before anything runs (alg_<slot>, 0 = not in the task);",
            "//                 the costs of all its occurrences are charged here (reward n * C);",
        ]
    lines += [
        "// phase 2 run:    the events execute in task order, each drawing its algorithm from its "
        "automaton (its cost charged then);"
        if encoding.kind == "DTMC"
        else "// phase 2 run:    the events execute in task order;",
        "//                 a failure clears ok and the task goes on (every event runs, is paid);",
        "// phase 3 failed: the task ended with a failure: pays the failure term 1 of J;",
        '// phase 4 done:   absorbing. E[reward "J"] = 1 - R + rho*C, P[F "success"] = R.',
    ]
    for variable in encoding.context_variables:
        lines.append(
            f"// Context of {', '.join(variable.events)}: {variable.variable} holds the value "
            f"given by the last of {', '.join(variable.context.sources)} to run; "
            "R_<event>_<algorithm> selects R_<event>_<algorithm>_<value> by it."
        )
    return lines + [""]


def _context_description(context: Context) -> str:
    """``prior = after e0, M0 = after e3(M0), none = before any source``."""
    parts = []
    for name, patterns in context.values.items():
        if not patterns:
            parts.append(f"{name} = before any of them")
        else:
            sources = " or ".join(e if a is None else f"{e}({a})" for e, a in patterns)
            parts.append(f"{name} = after {sources}")
    return ", ".join(parts)


def _constants(
    encoding: Encoding, reliabilities: Mapping[tuple[str, str, str], float], rho: float
) -> list[str]:
    lines = [f"const double rho = {rho!r};  // weight of the cost in J = 1 - R + rho*C", ""]
    lines.append("// reliability R and cost C of every algorithm")
    for event in encoding.machine.events:
        lines.append(f"// event {event.id}: {_comment(event.description)}")
        if event.context is not None:
            lines.append(
                f"// R_{event.id}_<algorithm>_<value>: its reliability in each context value "
                f"({_context_description(event.context)})"
            )
        for algorithm in event.algorithms:
            key = (event.id, algorithm.name)
            if event.context is not None:
                for value in event.context_values:
                    lines.append(
                        f"const double {encoding.context_reliability[(*key, value)]} = "
                        f"{reliabilities[(*key, value)]!r};  // {_comment(algorithm.name)} "
                        f"in context {value}"
                    )
            else:
                lines.append(
                    f"const double {encoding.reliability[key]} = {reliabilities[(*key, '')]!r};"
                    f"  // {_comment(algorithm.name)}"
                )
            lines.append(f"const double {encoding.cost[key]} = {algorithm.cost!r};")
    lines.append("")
    return lines


def _formulas(encoding: Encoding) -> list[str]:
    grammar = encoding.machine.grammar
    lines = ["// which productions the derivation used"]
    for k, production in enumerate(grammar.productions):
        lines.append(
            f"formula {encoding.used[k]} = {encoding.production_guard(k)};  // {production}"
        )
    if encoding.slots:
        lines.append("// how often each slot occurs in the task")
    for slot in encoding.slots:
        terms = " + ".join(f"({encoding.used[k]} ? 1 : 0)" for k, _ in slot.occurrences)
        lines.append(f"formula {slot.count} = {terms};  // {slot.description}")
    lines.append("")
    for event in encoding.machine.events:
        if event.context is None:
            continue
        variable = encoding.context_of[event.id]
        lines.append(
            f"// reliability of {event.id} in the context value held by {variable.variable}"
        )
        for algorithm in event.algorithms:
            lines.append(
                f"formula {encoding.reliability[(event.id, algorithm.name)]} = "
                f"{encoding.reliability_selection(event.id, algorithm.name)};"
            )
        lines.append("")
    return lines


def _context_variables(encoding: Encoding) -> list[str]:
    lines = []
    for variable in encoding.context_variables:
        listed = ", ".join(f"{i} = {v}" for i, v in enumerate(variable.values))
        lines.append(
            f"  {variable.variable} : [0..{len(variable.values) - 1}] init {variable.initial};  "
            f"// context value of {', '.join(variable.events)}: {listed}"
        )
    return lines


def _variables(encoding: Encoding) -> list[str]:
    grammar = encoding.machine.grammar
    start = encoding.nonterminals.index(grammar.start)
    names = ", ".join(f"{i} = {x}" for i, x in enumerate(encoding.nonterminals))
    longest = max(len(words) for words in encoding.words)
    lines = [
        f"  phase : [0..{DONE}] init {DERIVE};",
        f"  nt : [0..{len(encoding.nonterminals) - 1}] init {start};  // non-terminal: {names}",
        f"  pos : [0..{max(longest - 1, 0)}] init 0;  // position in the production's events",
    ]
    if encoding.slots:
        lines.append(f"  slot : [0..{len(encoding.slots) - 1}] init 0;  // next algorithm choice")
    lines.append("  ok : bool init true;  // no event has failed")
    for x in encoding.nonterminals:
        members = grammar.conflict_set(x)
        listed = ", ".join(f"{m + 1} = {grammar.productions[k]}" for m, k in enumerate(members))
        lines.append(f"  {encoding.choice_variable[x]} : [0..{len(members)}] init 0;  // {listed}")
    for slot in encoding.slots:
        listed = ", ".join(f"{a + 1} = {alg.name}" for a, alg in enumerate(slot.event.algorithms))
        lines.append(
            f"  {slot.variable} : [0..{len(slot.event.algorithms)}] init 0;  "
            f"// {slot.description}: {listed}"
        )
    lines += _context_variables(encoding)
    lines.append("")
    return lines


def _run_commands(encoding: Encoding) -> list[str]:
    grammar = encoding.machine.grammar
    lines = ["  // phase 2: run the task's events in order"]
    for k, production in enumerate(grammar.productions):
        lhs = encoding.nonterminals.index(production.lhs)
        at = f"phase={RUN} & nt={lhs} & {encoding.production_guard(k)}"
        if not encoding.words[k]:
            lines.append(
                f"  [] {at} & pos=0 -> {encoding.after_occurrence(k, -1, False)};  // {production}"
            )
            continue
        for j, event_id in enumerate(encoding.words[k]):
            event = encoding.machine.event(event_id)
            if encoding.kind == "DTMC":
                branches = " + ".join(
                    encoding.outcome_branches(
                        k, j, event_id, a.name, f"{encoding.draw[(event_id, a.name)]} * "
                    )
                    for a in event.algorithms
                )
                lines.append(
                    f"  [{encoding.draw_action[event_id]}] {at} & pos={j} -> {branches};"
                    f"  // {production}: {event_id}"
                )
                continue
            slot = encoding.slot_of[(k, j)]
            for a, algorithm in enumerate(event.algorithms):
                lines.append(
                    f"  [] {at} & pos={j} & {slot.variable}={a + 1} -> "
                    f"{encoding.outcome_branches(k, j, event_id, algorithm.name, '')};"
                    f"  // {production}: {event_id}({algorithm.name})"
                )
    lines += [
        f"  [] phase={FAILED} -> (phase'={DONE});",
        f"  [] phase={DONE} -> true;",
        "endmodule",
        "",
        f'label "done" = phase={DONE};',
        f'label "success" = phase={DONE} & ok;',
        "",
    ]
    return lines


def check_rho(machine: Machine, rho: float | None) -> float:
    """The cost weight of a model: ``rho``, or the machine's when None; refused unless finite and
    >= 0 (:class:`ValueError`)."""
    weight = machine.rho if rho is None else rho
    if not (math.isfinite(weight) and weight >= 0.0):
        raise ValueError(f"rho must be a finite number >= 0, got {weight!r}")
    return float(weight)


def prism_mdp(
    machine: Machine,
    state: str | int,
    source: ReliabilitySource | None = None,
    *,
    per: Per = "event",
    rho: float | None = None,
) -> str:
    """PRISM MDP text whose deterministic schedulers are the designs of ``state`` (``per``).

    Reliabilities come from ``source`` (the machine file's by default), per context value for an
    event with a context; a missing or invalid value raises :class:`ValueError` naming it.
    """
    weight = check_rho(machine, rho)
    state_index = machine.state_index(state)
    reliabilities = conditional_reliabilities(machine, state_index, source)
    encoding = Encoding(machine, "MDP", per)
    return mdp_text(encoding, state_index, reliabilities, per, weight)


def mdp_text(
    encoding: Encoding,
    state_index: int,
    reliabilities: Mapping[tuple[str, str, str], float],
    per: Per,
    weight: float,
) -> str:
    """The text of :func:`prism_mdp`, for validated reliabilities and ``weight`` (rho)."""
    grammar = encoding.machine.grammar
    lines = _header(
        encoding,
        state_index,
        per,
        weight,
        "Every choice is nondeterministic; deterministic schedulers = designs (task + algorithms).",
    )
    lines += ["mdp", ""] + _constants(encoding, reliabilities, weight) + _formulas(encoding)
    lines += ["module machine"] + _variables(encoding)
    lines.append("  // phase 0: derive the task, one production per conflict set")
    for k, production in enumerate(grammar.productions):
        lhs = encoding.nonterminals.index(production.lhs)
        lines.append(
            f"  [prod_{k}] phase={DERIVE} & nt={lhs} -> "
            f"{encoding.production_update(k)} & {encoding.after_derivation(k)};  // {production}"
        )
    lines.append("  // phase 1: choose the algorithms (skip the slots the task does not contain)")
    for index, slot in enumerate(encoding.slots):
        at = f"phase={CHOOSE} & slot={index}"
        for a, algorithm in enumerate(slot.event.algorithms):
            action = encoding.actions[(slot.variable, algorithm.name)]
            lines.append(
                f"  [{action}] {at} & {slot.count}>0 -> ({slot.variable}'={a + 1}) & "
                f"{encoding.after_slot(index)};"
            )
        lines.append(f"  [] {at} & {slot.count}=0 -> {encoding.after_slot(index)};")
    lines += _run_commands(encoding)
    for name, weight_text in (("J", "rho * "), ("cost", "")):
        what = "rho * cost + 1 on failure" if name == "J" else "cost of the task"
        lines.append(f'rewards "{name}"  // {what}')
        for slot in encoding.slots:
            for algorithm in slot.event.algorithms:
                action = encoding.actions[(slot.variable, algorithm.name)]
                c = encoding.cost[(slot.event.id, algorithm.name)]
                lines.append(f"  [{action}] true : {weight_text}{c} * {slot.count};")
        if name == "J":
            lines.append(f"  phase={FAILED} : 1;")
        lines += ["endrewards", ""]
    return "\n".join(lines)


def _distribution(names: Sequence[str], probabilities: Sequence[float]) -> list[tuple[int, str]]:
    """(index, defining expression) of one distribution's constants, in the order to write them.

    The largest entry is written last, as 1 minus the others, so that the constants sum to 1
    exactly for Storm's exact engine.
    """
    largest = max(range(len(probabilities)), key=lambda i: probabilities[i])
    others = [i for i in range(len(names)) if i != largest]
    rest = f"1 - ({' + '.join(names[i] for i in others)})" if others else "1"
    return [(i, repr(probabilities[i])) for i in others] + [(largest, rest)]


def prism_dtmc(
    machine: Machine,
    state: str | int,
    learned: Learned,
    source: ReliabilitySource | None = None,
    *,
    rho: float | None = None,
) -> str:
    """PRISM DTMC text of the machine run with frozen learned probabilities in ``state``.

    Productions are drawn with their probabilities; each event *occurrence*, when it runs, draws
    its algorithm from the automaton that serves it (by event, by task, or by the context value
    the task has given it so far), independently of the other draws, as the learner does at every
    step; every occurrence runs, also after a failure. Reliabilities as in :func:`prism_mdp`.
    """
    weight = check_rho(machine, rho)
    state_index = machine.state_index(state)
    reliabilities = conditional_reliabilities(machine, state_index, source)
    return dtmc_text(machine, state_index, reliabilities, learned, weight)


def dtmc_text(
    machine: Machine,
    state_index: int,
    reliabilities: Mapping[tuple[str, str, str], float],
    learned: Learned,
    weight: float,
) -> str:
    """The text of :func:`prism_dtmc`, for validated reliabilities and ``weight`` (rho)."""
    production_p = learned.production_probabilities(machine)
    algorithm_p = learned.algorithm_probabilities(machine)
    encoding = Encoding(machine, "DTMC", "occurrence", learned.keying)
    grammar = machine.grammar
    automata = learned.automata(machine)
    lines = _header(
        encoding,
        state_index,
        "occurrence",
        weight,
        "Choices are drawn with the learned probabilities P_<production>, Q_<event>_<algorithm>"
        + {
            "event": " (one automaton per event).",
            "task": " (one automaton per (event, task): Q_<event>_<algorithm>_t<n> in task n).",
            "context": " (one automaton per (event, context learning key): "
            "Q_<event>_<algorithm>_<key>).",
        }[learned.keying],
    )
    lines += ["dtmc", ""] + _constants(encoding, reliabilities, weight)
    lines.append("// learned production probabilities, per conflict set")
    for x in encoding.nonterminals:
        members = grammar.conflict_set(x)
        names = [encoding.production_constant[k] for k in members]
        for i, value in _distribution(names, [production_p[k] for k in members]):
            lines.append(
                f"const double {names[i]} = {value};  // {grammar.productions[members[i]]}"
            )
    lines.append("// learned algorithm probabilities, per Coordination automaton")
    for (event_id, key), label in automata.items():
        event = machine.event(event_id)
        if event not in encoding.run_events:
            continue  # in no task: never drawn
        names = [encoding.draw_constant[(event_id, key, a.name)] for a in event.algorithms]
        for i, value in _distribution(names, algorithm_p[(event_id, key)]):
            lines.append(
                f"const double {names[i]} = {value};  // {label}: {event.algorithms[i].name}"
            )
    lines.append("")
    lines += _formulas(encoding)
    if encoding.task_formula:
        lines.append("// the task derived (its automata serve the task-keyed draws)")
        tasks = grammar.tasks()
        for task_string, name in encoding.task_formula.items():
            derivations = [
                " & ".join(encoding.used[k] for k in t.productions)
                for t in tasks
                if str(t) == task_string
            ]
            lines.append(
                f"formula {name} = {' | '.join(f'({d})' for d in derivations)};  // {task_string}"
            )
        lines.append("")
    selected = [e for e in encoding.run_events if len(encoding.keys[e.id]) > 1]
    for event in selected:
        by = "the task" if learned.keying == "task" else encoding.context_of[event.id].variable
        lines.append(f"// probabilities of {event.id}'s automaton, selected by {by}")
        for algorithm in event.algorithms:
            lines.append(
                f"formula {encoding.draw[(event.id, algorithm.name)]} = "
                f"{encoding.draw_selection(event.id, algorithm.name)};"
            )
        lines.append("")
    lines += ["module machine"] + _variables(encoding)
    lines.append("  // phase 0: derive the task with the learned production probabilities")
    for x in encoding.nonterminals:
        branches = " + ".join(
            f"{encoding.production_constant[k]} : "
            f"{encoding.production_update(k)} & {encoding.after_derivation(k)}"
            for k in grammar.conflict_set(x)
        )
        lines.append(f"  [] phase={DERIVE} & nt={encoding.nonterminals.index(x)} -> {branches};")
    lines += _run_commands(encoding)
    for name, weight_text in (("J", "rho * "), ("cost", "")):
        what = "rho * expected cost + 1 on failure" if name == "J" else "expected cost of the task"
        lines.append(f'rewards "{name}"  // {what}')
        for event in encoding.run_events:
            expected = " + ".join(
                f"{encoding.draw[(event.id, a.name)]} * {encoding.cost[(event.id, a.name)]}"
                for a in event.algorithms
            )
            lines.append(f"  [{encoding.draw_action[event.id]}] true : {weight_text}({expected});")
        if name == "J":
            lines.append(f"  phase={FAILED} : 1;")
        lines += ["endrewards", ""]
    return "\n".join(lines)


def write_prism(
    path: str | Path,
    machine: Machine,
    state: str | int,
    source: ReliabilitySource | None = None,
    *,
    per: Per = "event",
    learned: Learned | None = None,
    rho: float | None = None,
) -> Path:
    """Write the MDP of ``state`` (given ``learned``: the learned machine's DTMC) to ``path``."""
    if learned is None:
        text = prism_mdp(machine, state, source, per=per, rho=rho)
    else:
        text = prism_dtmc(machine, state, learned, source, rho=rho)
    target = Path(path)
    target.write_text(text, encoding="utf-8")
    return target

"""Probabilistic model checking of a machine's decision structure with Storm (stormpy).

The machine, in one environment state and with one reliability source, is written as a PRISM
program in four phases (the text carries comments that say the same):

1. *derive* -- a production is chosen at each conflict set the derivation reaches (the grammar is
   acyclic, so each conflict set is reached at most once and its choice is kept in ``p_<X>``);
2. *choose* -- an algorithm is chosen for each *slot* that the task contains, before anything
   runs, and kept in ``alg_<slot>``. A slot is an event (``per="event"``: every occurrence of the
   event reuses the choice, as the HLSA's per-event Coordination automata do) or an event
   occurrence (``per="occurrence"``). The costs of all occurrences are charged here, so a task
   pays for all its events whether or not an earlier one fails, as ``J`` does
   (``docs/design.md``, "Bottom-up propagation");
3. *run* -- the events execute in order; each succeeds with its algorithm's reliability; the
   first failure ends the run in the *failed* state, which pays the failure term 1 of ``J``;
4. *done* -- absorbing; labels ``"done"`` and ``"success"`` (done without a failure).

Reward ``"J"`` is ``rho * cost + [failure]`` and reward ``"cost"`` the cost, so for any policy
``E[J] = 1 - R + rho * C`` and ``P(F "success") = R``. As an MDP (:func:`prism_mdp`) every choice
is nondeterministic and made before any outcome is known, so the deterministic schedulers are
exactly the designs of :mod:`im_drake.design` (under the same ``per`` reading): Storm's
``R{"J"}min=? [F "done"]`` is the enumeration's optimum. As a DTMC (:func:`prism_dtmc`) the choices
are drawn with a learned machine's probabilities, one algorithm per occurrence, as the HLSA draws
them.

*Conditional reliabilities.* Every function takes its reliabilities from an unconditional
``source`` (event, algorithm, state) -> R, or, with ``conditional=``, from a
:data:`analysis.drake_design.ConditionalReliability`: the Drake machine's grasps (e2, e5) then
succeed with ``R(grasp | pose source)``, the pose source being the algorithm chosen for the
localisation event e3, or ``prior`` when the task has no e3 (it goes through e0). The PRISM text
declares one constant ``R_<grasp>_<algorithm>_<source>`` per pose source and makes
``R_<grasp>_<algorithm>`` a formula that selects among them by the e3 choice variable, which is
set in the choose phase, before the grasp runs; nothing else of the model changes. Designs are
then scored with their own pose source's table, as :func:`analysis.drake_design.conditional_designs`
does, so Storm's optimum is :func:`analysis.drake_design.conditional_optimum`'s.

All checks use Storm's exact (rational) engine: the models are small and acyclic, and the results
are then exact up to the decimal constants written in the PRISM text.
"""

from __future__ import annotations

import json
import math
import re
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import stormpy

from analysis.drake_design import (
    GRASP_EVENTS,
    LOCALISATION_EVENT,
    ConditionalReliability,
    source_table,
)
from im_drake.design import (
    TIE_TOLERANCE,
    Design,
    LearnedProbabilities,
    Per,
    ReliabilitySource,
    enumerate_designs,
    evaluate_design,
    most_probable_design,
    rank_designs,
    reliabilities_in_state,
)
from im_drake.machine import Event, Machine, Task

if TYPE_CHECKING:
    from matplotlib.axes import Axes

DERIVE, CHOOSE, RUN, FAILED, DONE = range(5)
"""Values of the PRISM variable ``phase``."""

MINIMAL_J = 'R{"J"}min=? [F "done"]'
SUCCESS_PROBABILITY = 'P=? [F "success"]'
EXPECTED_COST = 'R{"cost"}=? [F "done"]'
EXPECTED_J = 'R{"J"}=? [F "done"]'
PARETO_QUERY = 'multi(Pmax=? [F "success"], R{"cost"}min=? [F "done"])'


# ---------------------------------------------------------------------------------------------
# Reliabilities, unconditional or conditional on the pose source


class _Reliabilities:
    """The validated reliabilities of one check in one state, and how designs are scored with them.

    Unconditional (``conditional`` is None): one table, from ``source``. Conditional: one table per
    pose source (``prior``, then the localisation event's algorithms), each the table seen by a
    design whose grasps act on that pose (:func:`analysis.drake_design.source_table`, which names
    a missing key); ``conditions`` lists them, ``("",)`` when unconditional.
    """

    def __init__(
        self,
        machine: Machine,
        state: str | int,
        source: ReliabilitySource | None,
        conditional: ConditionalReliability | None,
    ) -> None:
        self.machine = machine
        self.state_index = machine.state_index(state)
        self.sources: dict[str, ReliabilitySource | None]
        if conditional is None:
            self.conditions: tuple[str, ...] = ("",)
            self.sources = {"": source}
        else:
            if source is not None:
                raise ValueError(
                    "pass either an unconditional reliability source or conditional "
                    "reliabilities (conditional=...), not both"
                )
            if LOCALISATION_EVENT not in {event.id for event in machine.events}:
                raise ValueError(
                    f"conditional reliabilities condition the grasps on the localisation event "
                    f"{LOCALISATION_EVENT!r}, which machine {machine.name!r} does not have"
                )
            localisation = machine.event(LOCALISATION_EVENT)
            self.conditions = ("prior",) + tuple(a.name for a in localisation.algorithms)
            self.sources = {c: source_table(machine, conditional, c) for c in self.conditions}
        self.values = {
            condition: reliabilities_in_state(machine, self.state_index, table)
            for condition, table in self.sources.items()
        }

    @property
    def conditional(self) -> bool:
        return self.conditions != ("",)

    def condition_of(self, task: Task, algorithms: Sequence[str]) -> str:
        """The pose source of a design: its localisation algorithm, or ``prior`` (``""`` when
        unconditional)."""
        if not self.conditional:
            return ""
        return next(
            (a for e, a in zip(task.events, algorithms, strict=True) if e == LOCALISATION_EVENT),
            "prior",
        )

    def evaluate(self, task: Task, algorithms: Sequence[str], rho: float) -> Design:
        """One design (an algorithm per occurrence), scored given its own pose source."""
        table = self.sources[self.condition_of(task, algorithms)]
        return evaluate_design(self.machine, self.state_index, task, algorithms, table, rho=rho)

    def designs(self, per: Per, rho: float) -> tuple[Design, ...]:
        """All designs, each scored given its own pose source, least J first (ties: pose sources
        in :attr:`conditions` order, then file order)."""
        return rank_designs(
            [
                design
                for condition, table in self.sources.items()
                for design in enumerate_designs(
                    self.machine, self.state_index, table, per=per, rho=rho
                )
                if self.condition_of(design.task, design.algorithms) == condition
            ]
        )


# ---------------------------------------------------------------------------------------------
# PRISM encoding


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


@dataclass(frozen=True)
class _Slot:
    """One algorithm choice: an event or one occurrence; ``occurrences``: (production, position)."""

    stem: str
    variable: str
    count: str
    event: Event
    occurrences: tuple[tuple[int, int], ...]
    description: str


class _Encoding:
    """The identifiers and structure shared by the MDP and the DTMC of one machine."""

    def __init__(self, machine: Machine, per: Per, conditions: Sequence[str] = ("",)) -> None:
        if per not in ("event", "occurrence"):
            raise ValueError(f"per must be 'event' or 'occurrence', got {per!r}")
        self.machine = machine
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
        self.reliability: dict[tuple[str, str], str] = {}
        self.cost: dict[tuple[str, str], str] = {}
        for event in machine.events:
            for algorithm in event.algorithms:
                stem = f"{event.id}_{algorithm.name}"
                self.reliability[(event.id, algorithm.name)] = namer.take(f"R_{stem}")
                self.cost[(event.id, algorithm.name)] = namer.take(f"C_{stem}")
        occurrences = [
            (k, j, event_id)
            for k, words in enumerate(self.words)
            for j, event_id in enumerate(words)
        ]
        slots: list[_Slot] = []
        if per == "event":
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
        self.learned_action = {
            slot.variable: namer.take(f"pick_{slot.stem}") for slot in self.slots
        }
        self.production_constant = [namer.take(f"P_{k}") for k in range(len(grammar.productions))]
        self.algorithm_constant = {
            key: namer.take(f"Q_{key[0]}_{key[1]}") for key in self.reliability
        }
        # Conditional reliabilities: R_<grasp>_<algorithm> becomes a formula selecting, by the
        # localisation slot's choice, among the constants R_<grasp>_<algorithm>_<pose source>.
        self.conditional = tuple(conditions) != ("",)
        self.conditions = tuple(conditions)
        self.conditional_reliability: dict[tuple[str, str, str], str] = {}
        self.pose_slot: _Slot | None = None
        if self.conditional:
            for event_id, algorithm_name in self.reliability:
                if event_id in GRASP_EVENTS:
                    for condition in self.conditions:
                        self.conditional_reliability[(event_id, algorithm_name, condition)] = (
                            namer.take(f"R_{event_id}_{algorithm_name}_{condition}")
                        )
            pose_slots = [s for s in self.slots if s.event.id == LOCALISATION_EVENT]
            if len(pose_slots) > 1:
                listed = "; ".join(s.description for s in pose_slots)
                raise ValueError(
                    f"the grasps' pose source must be one algorithm choice per task, but event "
                    f"{LOCALISATION_EVENT!r} has {len(pose_slots)} ({listed}); the MDP with "
                    "per='event' has one"
                )
            self.pose_slot = pose_slots[0] if pose_slots else None

    def pose_selection(self, event_id: str, algorithm_name: str) -> str:
        """The expression of a grasp's reliability given the pose source: the localisation slot's
        choice selects the constant (0, the task has no localisation: the prior)."""
        expression = self.conditional_reliability[(event_id, algorithm_name, "prior")]
        if self.pose_slot is None:
            return expression
        names = [a.name for a in self.pose_slot.event.algorithms]
        for a in reversed(range(len(names))):
            chosen = self.conditional_reliability[(event_id, algorithm_name, names[a])]
            expression = f"({self.pose_slot.variable}={a + 1} ? {chosen} : {expression})"
        return expression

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

    def after_derivation(self, k: int) -> str:
        tail = self.tail[k]
        if tail is not None:
            return f"(nt'={self.nonterminals.index(tail)})"
        return f"(phase'={CHOOSE}) & (slot'=0)"

    def after_slot(self, index: int) -> str:
        if index + 1 < len(self.slots):
            return f"(slot'={index + 1})"
        start = self.nonterminals.index(self.machine.grammar.start)
        return f"(phase'={RUN}) & (nt'={start}) & (pos'=0)"

    def after_occurrence(self, k: int, j: int) -> str:
        """Where the run goes when position ``j`` of production ``k`` succeeds (``j = -1``: the
        production has no events)."""
        if j + 1 < len(self.words[k]):
            return f"(pos'={j + 1})"
        tail = self.tail[k]
        if tail is not None:
            return f"(nt'={self.nonterminals.index(tail)}) & (pos'=0)"
        return f"(phase'={DONE})"


def _header(
    encoding: _Encoding, state_index: int, per: str, rho: float, kind: str, what: str
) -> list[str]:
    machine = encoding.machine
    lines = [
        f"// {kind} of machine {machine.name!r} in environment state {state_index} "
        f"({machine.states[state_index]}), rho = {rho!r}; written by analysis.model_checking.",
        f"// {what}",
    ]
    if encoding.conditional:
        grasps = ", ".join(e.id for e in machine.events if e.id in GRASP_EVENTS)
        lines += [
            f"// Conditional reliabilities: the grasps ({grasps}) succeed with R given the pose "
            f"source, the algorithm chosen for {LOCALISATION_EVENT}",
            f"// or the prior when the task has no {LOCALISATION_EVENT} "
            "(formulas R_<grasp>_<algorithm> below).",
        ]
    return lines + [
        "// phase 0 derive: one production per conflict set reached (p_<X> = its rank in the set);",
        "// phase 1 choose: one algorithm per "
        + ("event" if per == "event" else "event occurrence")
        + " of the task, before anything runs (alg_<slot>, 0 = not in the task);",
        "//                 the costs of all its occurrences are charged here (reward n * C);",
        "// phase 2 run:    the events execute in order; the first failure goes to phase 3;",
        "// phase 3 failed: pays the failure term 1 of J;",
        '// phase 4 done:   absorbing. E[reward "J"] = 1 - R + rho*C, P[F "success"] = R.',
        "",
    ]


def _pose_source_comment(condition: str) -> str:
    if condition == "prior":
        return f"after the prior pose (no {LOCALISATION_EVENT} in the task)"
    return f"after {LOCALISATION_EVENT}({condition})"


def _constants(encoding: _Encoding, reliabilities: _Reliabilities, rho: float) -> list[str]:
    lines = [f"const double rho = {rho!r};  // weight of the cost in J = 1 - R + rho*C", ""]
    lines.append("// reliability R and cost C of every algorithm")
    unconditional = reliabilities.values[reliabilities.conditions[0]]
    for event in encoding.machine.events:
        lines.append(f"// event {event.id}: {_comment(event.description)}")
        conditioned = encoding.conditional and event.id in GRASP_EVENTS
        if conditioned:
            lines.append(
                f"// R_{event.id}_<algorithm>_<source>: its reliability given the pose source "
                f"the grasp acts on"
            )
        for algorithm in event.algorithms:
            key = (event.id, algorithm.name)
            if conditioned:
                for condition in encoding.conditions:
                    name = encoding.conditional_reliability[(*key, condition)]
                    value = reliabilities.values[condition][key]
                    lines.append(
                        f"const double {name} = {value!r};  // {_comment(algorithm.name)} "
                        f"{_pose_source_comment(condition)}"
                    )
            else:
                lines.append(
                    f"const double {encoding.reliability[key]} = {unconditional[key]!r};  "
                    f"// {_comment(algorithm.name)}"
                )
            lines.append(f"const double {encoding.cost[key]} = {algorithm.cost!r};")
    lines.append("")
    return lines


def _formulas(encoding: _Encoding) -> list[str]:
    grammar = encoding.machine.grammar
    lines = ["// which productions the derivation used, and how often each slot occurs in the task"]
    for k, production in enumerate(grammar.productions):
        lines.append(
            f"formula {encoding.used[k]} = {encoding.production_guard(k)};  // {production}"
        )
    for slot in encoding.slots:
        terms = " + ".join(f"({encoding.used[k]} ? 1 : 0)" for k, _ in slot.occurrences)
        lines.append(f"formula {slot.count} = {terms};  // {slot.description}")
    lines.append("")
    if encoding.conditional:
        if encoding.pose_slot is None:
            chosen = f"the grammar has no {LOCALISATION_EVENT}: always the prior"
        else:
            listed = ", ".join(
                f"{a + 1} = {algorithm.name}"
                for a, algorithm in enumerate(encoding.pose_slot.event.algorithms)
            )
            chosen = f"{encoding.pose_slot.variable} = 0 (not in the task): the prior, {listed}"
        lines.append(f"// each grasp's reliability given the pose source, chosen by {chosen}")
        for event_id, algorithm_name in encoding.reliability:
            if event_id in GRASP_EVENTS:
                lines.append(
                    f"formula {encoding.reliability[(event_id, algorithm_name)]} = "
                    f"{encoding.pose_selection(event_id, algorithm_name)};"
                )
        lines.append("")
    return lines


def _variables(encoding: _Encoding) -> list[str]:
    grammar = encoding.machine.grammar
    start = encoding.nonterminals.index(grammar.start)
    names = ", ".join(f"{i} = {x}" for i, x in enumerate(encoding.nonterminals))
    longest = max(len(words) for words in encoding.words)
    lines = [
        f"  phase : [0..{DONE}] init {DERIVE};",
        f"  nt : [0..{len(encoding.nonterminals) - 1}] init {start};  // non-terminal: {names}",
        f"  pos : [0..{max(longest - 1, 0)}] init 0;  // position in the production's events",
        f"  slot : [0..{len(encoding.slots) - 1}] init 0;  // next algorithm choice",
        "  ok : bool init true;  // no event has failed",
    ]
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
    lines.append("")
    return lines


def _run_commands(encoding: _Encoding) -> list[str]:
    grammar = encoding.machine.grammar
    lines = ["  // phase 2: run the task's events in order"]
    for k, production in enumerate(grammar.productions):
        lhs = encoding.nonterminals.index(production.lhs)
        at = f"phase={RUN} & nt={lhs} & {encoding.production_guard(k)}"
        if not encoding.words[k]:
            lines.append(
                f"  [] {at} & pos=0 -> {encoding.after_occurrence(k, -1)};  // {production}"
            )
            continue
        for j, event_id in enumerate(encoding.words[k]):
            slot = encoding.slot_of[(k, j)]
            for a, algorithm in enumerate(slot.event.algorithms):
                r = encoding.reliability[(event_id, algorithm.name)]
                lines.append(
                    f"  [] {at} & pos={j} & {slot.variable}={a + 1} -> "
                    f"{r} : {encoding.after_occurrence(k, j)} + "
                    f"1-{r} : (phase'={FAILED}) & (ok'=false);"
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


def _check_rho(machine: Machine, rho: float | None) -> float:
    weight = machine.rho if rho is None else rho
    if not (math.isfinite(weight) and weight >= 0.0):
        raise ValueError(f"rho must be a finite number >= 0, got {weight!r}")
    return float(weight)


def prism_mdp(
    machine: Machine,
    state: str | int,
    source: ReliabilitySource | None = None,
    *,
    conditional: ConditionalReliability | None = None,
    per: Per = "event",
    rho: float | None = None,
) -> str:
    """PRISM MDP text whose deterministic schedulers are the designs of ``state`` (``per``).

    Reliabilities come from ``source`` or, for grasps conditional on the pose source, from
    ``conditional`` (not both; a missing key raises :class:`ValueError` naming it).
    """
    weight = _check_rho(machine, rho)
    reliabilities = _Reliabilities(machine, state, source, conditional)
    return _mdp_text(_Encoding(machine, per, reliabilities.conditions), reliabilities, per, weight)


def _mdp_text(encoding: _Encoding, reliabilities: _Reliabilities, per: Per, weight: float) -> str:
    """The text of :func:`prism_mdp`, for a validated ``weight`` (rho)."""
    grammar = encoding.machine.grammar
    lines = _header(
        encoding,
        reliabilities.state_index,
        per,
        weight,
        "MDP",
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
    learned: LearnedProbabilities,
    source: ReliabilitySource | None = None,
    *,
    conditional: ConditionalReliability | None = None,
    rho: float | None = None,
) -> str:
    """PRISM DTMC text of the machine run with frozen learned probabilities in ``state``.

    Productions are drawn with their probabilities; each event *occurrence* draws its algorithm
    from its event's probabilities, independently, as the HLSA does at every step. With
    ``conditional``, a grasp succeeds with its reliability given the localisation algorithm drawn
    for the task (the prior for a task without localisation).
    """
    weight = _check_rho(machine, rho)
    reliabilities = _Reliabilities(machine, state, source, conditional)
    return _dtmc_text(reliabilities, learned, weight)


def _dtmc_text(reliabilities: _Reliabilities, learned: LearnedProbabilities, weight: float) -> str:
    """The text of :func:`prism_dtmc`, for a validated ``weight`` (rho)."""
    machine = reliabilities.machine
    production_p = learned.production_probabilities(machine)
    algorithm_p = learned.algorithm_probabilities(machine)
    encoding = _Encoding(machine, "occurrence", reliabilities.conditions)
    grammar = machine.grammar
    lines = _header(
        encoding,
        reliabilities.state_index,
        "occurrence",
        weight,
        "DTMC",
        "Choices are drawn with the learned probabilities P_<production>, Q_<event>_<algorithm>.",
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
    lines.append("// learned algorithm probabilities, per event")
    for event in machine.events:
        names = [encoding.algorithm_constant[(event.id, a.name)] for a in event.algorithms]
        for i, value in _distribution(names, algorithm_p[event.id]):
            lines.append(
                f"const double {names[i]} = {value};  // {event.id}({event.algorithms[i].name})"
            )
    lines.append("")
    lines += _formulas(encoding) + ["module machine"] + _variables(encoding)
    lines.append("  // phase 0: derive the task with the learned production probabilities")
    for x in encoding.nonterminals:
        branches = " + ".join(
            f"{encoding.production_constant[k]} : "
            f"{encoding.production_update(k)} & {encoding.after_derivation(k)}"
            for k in grammar.conflict_set(x)
        )
        lines.append(f"  [] phase={DERIVE} & nt={encoding.nonterminals.index(x)} -> {branches};")
    lines.append("  // phase 1: draw an algorithm for every event occurrence of the task")
    for index, slot in enumerate(encoding.slots):
        at = f"phase={CHOOSE} & slot={index}"
        branches = " + ".join(
            f"{encoding.algorithm_constant[(slot.event.id, algorithm.name)]} : "
            f"({slot.variable}'={a + 1}) & {encoding.after_slot(index)}"
            for a, algorithm in enumerate(slot.event.algorithms)
        )
        lines.append(
            f"  [{encoding.learned_action[slot.variable]}] {at} & {slot.count}>0 -> {branches};"
        )
        lines.append(f"  [] {at} & {slot.count}=0 -> {encoding.after_slot(index)};")
    lines += _run_commands(encoding)
    for name, weight_text in (("J", "rho * "), ("cost", "")):
        what = "rho * expected cost + 1 on failure" if name == "J" else "expected cost of the task"
        lines.append(f'rewards "{name}"  // {what}')
        for slot in encoding.slots:
            expected = " + ".join(
                f"{encoding.algorithm_constant[(slot.event.id, a.name)]} * "
                f"{encoding.cost[(slot.event.id, a.name)]}"
                for a in slot.event.algorithms
            )
            lines.append(
                f"  [{encoding.learned_action[slot.variable]}] true : "
                f"{weight_text}({expected}) * {slot.count};"
            )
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
    conditional: ConditionalReliability | None = None,
    per: Per = "event",
    learned: LearnedProbabilities | None = None,
    rho: float | None = None,
) -> Path:
    """Write the MDP of ``state`` (given ``learned``: the learned machine's DTMC) to ``path``."""
    if learned is None:
        text = prism_mdp(machine, state, source, conditional=conditional, per=per, rho=rho)
    else:
        text = prism_dtmc(machine, state, learned, source, conditional=conditional, rho=rho)
    target = Path(path)
    target.write_text(text, encoding="utf-8")
    return target


# ---------------------------------------------------------------------------------------------
# Storm


def _build(text: str) -> tuple[Any, Any]:
    """Parse PRISM text and build Storm's exact sparse model with valuations, labels, rewards."""
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / "machine.prism"
        path.write_text(text, encoding="utf-8")
        program = stormpy.parse_prism_program(str(path))
    options = stormpy.BuilderOptions()
    options.set_build_state_valuations()
    options.set_build_choice_labels()
    options.set_build_all_reward_models()
    options.set_build_all_labels()
    return program, stormpy.build_model[stormpy.Rational](program, options=options)


def _check(program: Any, model: Any, formula: str, *, scheduler: bool = False) -> Any:
    prop = stormpy.parse_properties(formula, program)[0]
    return stormpy.model_checking(
        model, prop, only_initial_states=True, extract_scheduler=scheduler
    )


def _valuation(model: Any, state: int) -> dict[str, Any]:
    return json.loads(str(model.state_valuations.to_json(state)))


@dataclass(frozen=True)
class StormOptimum:
    """Storm's minimal expected J and the design its optimal scheduler chooses.

    Among designs tied at the optimum, Storm may choose another than the enumeration's tie rule
    (first in file order); ``design.objective`` is then the same. ``seconds`` covers writing,
    parsing, building and checking the model.
    """

    value: float
    design: Design
    states: int
    transitions: int
    seconds: float


def _decode_scheduler(
    reliabilities: _Reliabilities,
    rho: float,
    encoding: _Encoding,
    model: Any,
    scheduler: Any,
) -> Design:
    """Follow the scheduler through the derive and choose phases, read the design off the state
    and score it (given its own pose source when the reliabilities are conditional)."""
    current = model.initial_states[0]
    matrix = model.transition_matrix
    while _valuation(model, current)["phase"] < RUN:
        choice = scheduler.get_choice(current).get_deterministic_choice()
        row = matrix.get_row_group_start(current) + choice
        successors = [entry.column for entry in matrix.get_row(row)]
        if len(successors) != 1:
            raise RuntimeError(f"the derive/choose phases must be deterministic, got {successors}")
        current = successors[0]
    valuation = _valuation(model, current)
    grammar = encoding.machine.grammar
    used = []
    symbol: str | None = grammar.start
    while symbol is not None:
        k = grammar.conflict_set(symbol)[valuation[encoding.choice_variable[symbol]] - 1]
        used.append(k)
        symbol = encoding.tail[k]
    task = next(t for t in grammar.tasks() if t.productions == tuple(used))
    algorithms = []
    for k in task.productions:
        for j, _ in enumerate(encoding.words[k]):
            slot = encoding.slot_of[(k, j)]
            algorithms.append(slot.event.algorithms[valuation[slot.variable] - 1].name)
    return reliabilities.evaluate(task, algorithms, rho)


def storm_optimum(
    machine: Machine,
    state: str | int,
    source: ReliabilitySource | None = None,
    *,
    conditional: ConditionalReliability | None = None,
    per: Per = "event",
    rho: float | None = None,
) -> StormOptimum:
    """Storm's ``R{"J"}min=? [F "done"]`` on the MDP, with its scheduler decoded into a design.

    With ``conditional`` (grasps conditional on the pose source) and ``per="event"``, this is
    :func:`analysis.drake_design.conditional_optimum`'s design of ``state``.
    """
    weight = _check_rho(machine, rho)
    started = time.perf_counter()
    reliabilities = _Reliabilities(machine, state, source, conditional)
    encoding = _Encoding(machine, per, reliabilities.conditions)
    program, model = _build(_mdp_text(encoding, reliabilities, per, weight))
    result = _check(program, model, MINIMAL_J, scheduler=True)
    value = float(result.get_value(model.initial_states[0]))
    seconds = time.perf_counter() - started
    design = _decode_scheduler(reliabilities, weight, encoding, model, result.get_scheduler())
    return StormOptimum(value, design, model.nr_states, model.nr_transitions, seconds)


@dataclass(frozen=True)
class LearnedVerification:
    """What Storm computes for a learned machine's DTMC, against the enumerated optimum.

    ``properties`` holds each requested PCTL property's result: a bool for a bounded property
    (``P>=0.7 [F "success"]``), a float for a query (``P=? [...]``).
    """

    success_probability: float
    expected_cost: float
    expected_objective: float
    most_probable: Design
    optimum: Design
    properties: dict[str, bool | float]

    @property
    def converged_to_optimum(self) -> bool:
        """True when the learned machine's most probable design is as good as the optimum."""
        return self.most_probable.objective <= self.optimum.objective + TIE_TOLERANCE

    @property
    def objective_gap(self) -> float:
        """Expected J of the learned machine minus the optimal design's J (>= 0 up to rounding)."""
        return self.expected_objective - self.optimum.objective


def verify_learned(
    machine: Machine,
    state: str | int,
    learned: LearnedProbabilities,
    source: ReliabilitySource | None = None,
    *,
    conditional: ConditionalReliability | None = None,
    properties: Sequence[str] = (),
    rho: float | None = None,
) -> LearnedVerification:
    """Check the learned machine's DTMC with Storm: success probability, expected cost and J, and
    the given PCTL properties, next to the learned machine's most probable design and the
    enumeration's optimum per event (what the HLSA can reach).

    With ``conditional``, the grasps' reliability is the one given the pose source drawn in each
    task, and both designs are scored given their own pose source.
    """
    weight = _check_rho(machine, rho)
    reliabilities = _Reliabilities(machine, state, source, conditional)
    program, model = _build(_dtmc_text(reliabilities, learned, weight))
    initial = model.initial_states[0]
    # Which design is most probable depends on the probabilities only; score it afterwards.
    most_probable = most_probable_design(
        machine, state, learned, reliabilities.sources[reliabilities.conditions[0]], rho=weight
    )

    def value(formula: str) -> bool | float:
        result = _check(program, model, formula)
        if result.is_qualitative():
            return bool(result[initial])
        return float(result.get_value(initial))

    return LearnedVerification(
        success_probability=float(value(SUCCESS_PROBABILITY)),
        expected_cost=float(value(EXPECTED_COST)),
        expected_objective=float(value(EXPECTED_J)),
        most_probable=reliabilities.evaluate(most_probable.task, most_probable.algorithms, weight),
        optimum=reliabilities.designs("event", weight)[0],
        properties={formula: value(formula) for formula in properties},
    )


# ---------------------------------------------------------------------------------------------
# Reliability-cost Pareto front


@dataclass(frozen=True)
class ParetoFront:
    """The vertices of the reliability-cost Pareto front, by increasing cost.

    The front is convex (Storm's multi-objective schedulers may randomise); each vertex is a
    deterministic design. Between vertices, the front is the straight segment joining them.
    """

    reliability: np.ndarray
    cost: np.ndarray
    seconds: float

    def max_reliability(self, cost: float) -> float:
        """The highest reliability achievable at expected cost ``cost`` (-inf below the least)."""
        if cost < self.cost[0]:
            return -np.inf
        return float(np.interp(cost, self.cost, self.reliability))

    def covers(self, reliability: float, cost: float, tolerance: float = 1e-9) -> bool:
        """True when the point (cost, reliability) is on the front or dominated by it."""
        return reliability <= self.max_reliability(cost + tolerance) + tolerance


def pareto_front(
    machine: Machine,
    state: str | int,
    source: ReliabilitySource | None = None,
    *,
    conditional: ConditionalReliability | None = None,
    per: Per = "event",
    precision: float = 1e-9,
) -> ParetoFront:
    """Storm's ``multi(Pmax=? [F "success"], R{"cost"}min=? [F "done"])`` front of ``state``
    (with ``conditional``: of the designs scored given their own pose source)."""
    started = time.perf_counter()
    program, model = _build(prism_mdp(machine, state, source, conditional=conditional, per=per))
    environment = stormpy.environments.default(model)
    environment.modelchecker().multi().precision = stormpy.Rational(repr(precision))
    prop = stormpy.parse_properties(PARETO_QUERY, program)[0]
    result = stormpy.model_checking(model, prop, environment=environment)
    # Vertices come as (reliability, cost); keep the non-dominated ones, by increasing cost.
    points = sorted(
        ((float(c), float(r)) for r, c in result.get_under_approximation().vertices),
        key=lambda point: (point[0], -point[1]),
    )
    vertices: list[tuple[float, float]] = []
    for cost, reliability in points:
        if not vertices or reliability > vertices[-1][1]:
            vertices.append((cost, reliability))
    return ParetoFront(
        reliability=np.array([r for _, r in vertices]),
        cost=np.array([c for c, _ in vertices]),
        seconds=time.perf_counter() - started,
    )


def plot_pareto_front(
    front: ParetoFront,
    designs: Sequence[Design],
    rho: float,
    ax: Axes | None = None,
) -> Axes:
    """Plot every design, the Pareto front and the J-optimal design for ``rho`` with its iso-J
    line ``R = 1 - J* + rho * C``; returns the axes (a new pyplot figure when ``ax`` is None)."""
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots()
    best = min(designs, key=lambda d: 1.0 - d.reliability + rho * d.cost)
    best_objective = 1.0 - best.reliability + rho * best.cost
    ax.scatter(
        [d.cost for d in designs],
        [d.reliability for d in designs],
        s=14,
        color="0.6",
        label="designs",
        zorder=2,
    )
    ax.plot(front.cost, front.reliability, "o-", color="tab:blue", label="Pareto front", zorder=3)
    span = np.array([min(d.cost for d in designs), max(d.cost for d in designs)])
    ax.plot(
        span,
        1.0 - best_objective + rho * span,
        "--",
        color="tab:red",
        linewidth=1,
        label=f"J = {best_objective:.3f} (rho = {rho:g})",
    )
    ax.scatter([best.cost], [best.reliability], marker="*", s=180, color="tab:red", zorder=4)
    ax.annotate(
        best.label,
        (best.cost, best.reliability),
        textcoords="offset points",
        xytext=(6, -12),
        fontsize=8,
    )
    ax.set_xlabel("cost C")
    ax.set_ylabel("reliability R")
    ax.legend(loc="lower right", fontsize=8)
    return ax

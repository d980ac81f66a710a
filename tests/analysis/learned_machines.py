"""Learned machines for the model-checking tests (tests/analysis/test_storm.py, test_learned.py,
test_pareto.py, test_prism.py): hand-made learned probabilities of the shipped machines, an
independent exact enumeration of a learned machine's success and cost, and the checks of Storm's
optimum and Pareto front against the enumerated designs."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

import pytest
from hypothesis import strategies as st

from analysis.model_checking import Learned, pareto_front
from im_drake.design import Design, ReliabilitySource, enumerate_designs, evaluate_design
from im_drake.hierarchy import Hierarchy
from im_drake.machine import Machine


def mixed_learned() -> Learned:
    return Learned.per_event(
        productions={"S -> e3 A": 0.7, "S -> e0 A": 0.3, "B -> e2 C": 0.9, "B -> e5 C": 0.1},
        algorithms={
            ("e1", "PD"): 0.2,
            ("e1", "PI"): 0.8,
            ("e2", "MSD1"): 0.1,
            ("e2", "MSD2"): 0.1,
            ("e2", "MSD3"): 0.1,
            ("e2", "MSD4"): 0.7,
            ("e3", "M0"): 0.6,
            ("e3", "M1"): 0.4,
        },
    )


MSD = ("MSD1", "MSD2", "MSD3", "MSD4")


def context_learned(prior_msd: Sequence[float], stereo_msd: Sequence[float]) -> Learned:
    """Context-keyed probabilities of the Drake machine: e2's automaton after the prior and after
    stereo (M0 and M1 pooled)."""
    algorithms = {
        ("e1", "", "PD"): 0.3,
        ("e1", "", "PI"): 0.7,
        ("e3", "", "M0"): 0.45,
        ("e3", "", "M1"): 0.55,
        **{("e2", "prior", a): p for a, p in zip(MSD, prior_msd, strict=True)},
        **{("e2", "stereo", a): p for a, p in zip(MSD, stereo_msd, strict=True)},
    }
    productions = {"S -> e3 A": 0.6, "S -> e0 A": 0.4, "B -> e2 C": 0.8, "B -> e5 C": 0.2}
    return Learned(productions, algorithms, "context")


def task_learned(machine: Machine) -> Learned:
    """Task-keyed probabilities: each task's e2 automaton prefers another MSD."""
    algorithms: dict[tuple[str, str, str], float] = {}
    for n, task in enumerate(machine.grammar.tasks()):
        for event_id in dict.fromkeys(task.events):
            event = machine.event(event_id)
            weights = [
                1.0 + ((n + j) % len(event.algorithms)) for j in range(len(event.algorithms))
            ]
            for algorithm, w in zip(event.algorithms, weights, strict=True):
                algorithms[(event_id, str(task), algorithm.name)] = w / sum(weights)
    productions = {"S -> e3 A": 0.35, "S -> e0 A": 0.65, "B -> e2 C": 0.5, "B -> e5 C": 0.5}
    return Learned(productions, algorithms, "task")


# ---------------------------------------------------------------------------------------------
# An independent exact enumeration of a learned machine


def occurrence_key(learned: Learned, machine: Machine, task: Any, algorithms: Sequence[str]):
    """The automaton key of each occurrence, straight from the definitions."""
    if learned.keying == "event":
        return [""] * len(task.events)
    if learned.keying == "task":
        return [str(task)] * len(task.events)
    contexts = machine.occurrence_contexts(task, algorithms)
    return [
        "" if machine.event(e).context is None else machine.event(e).context.learned[c]
        for e, c in zip(task.events, contexts, strict=True)
    ]


def learned_by_enumeration(
    machine: Machine, state: int, learned: Learned, source: ReliabilitySource | None = None
) -> tuple[float, float]:
    """E[success], E[cost] of the learned machine: every task, and every algorithm per occurrence
    drawn from the automaton serving it, weighted by its probability and scored with each
    occurrence in its context."""
    success = cost = 0.0
    for task in machine.grammar.tasks():
        weight = math.prod(
            learned.productions.get(str(machine.grammar.productions[k]), 1.0)
            for k in task.productions
        )
        options = [[a.name for a in machine.event(e).algorithms] for e in task.events]
        for algorithms in itertools.product(*options):
            keys = occurrence_key(learned, machine, task, algorithms)
            p = weight * math.prod(
                learned.algorithms.get((e, key, a), 1.0)
                for e, key, a in zip(task.events, keys, algorithms, strict=True)
            )
            design = evaluate_design(machine, state, task, algorithms, source)
            success += p * design.reliability
            cost += p * design.cost
    return success, cost


@st.composite
def learned_machines(draw: st.DrawFn, machine: Machine) -> Learned:
    """Random learned probabilities of ``machine``'s automata, keyed by event, task or context."""
    keying = draw(st.sampled_from(["event", "task", "context"]))
    weights = st.floats(0.01, 1.0, allow_nan=False)

    def distribution(size: int) -> list[float]:
        drawn = draw(st.lists(weights, min_size=size, max_size=size))
        return [w / sum(drawn) for w in drawn]

    productions = {}
    for x in machine.grammar.nonterminals:
        members = machine.grammar.conflict_set(x)
        for k, p in zip(members, distribution(len(members)), strict=True):
            productions[str(machine.grammar.productions[k])] = p
    algorithms = {}
    for automaton in Hierarchy(machine, keying).automata:
        event = machine.events[automaton.event]
        for a, p in zip(event.algorithms, distribution(len(event.algorithms)), strict=True):
            algorithms[(event.id, automaton.key, a.name)] = p
    return Learned(productions, algorithms, keying)  # type: ignore[arg-type]


def assert_is_the_optimum(storm_value: float, storm_design: Design, designs: Sequence[Design]):
    """Storm's value is the least J; its design is an optimal one, the same when not tied."""
    best = designs[0]
    assert storm_value == pytest.approx(best.objective, abs=1e-9)
    assert storm_design.choice in {d.choice for d in designs}
    assert storm_design.objective == pytest.approx(best.objective, abs=1e-9)
    if sum(d.objective <= best.objective + 1e-9 for d in designs) == 1:
        assert storm_design.choice == best.choice


def assert_front_consistent(
    machine: Machine, state: int, source: ReliabilitySource | None = None
) -> None:
    """Storm's front against the enumerated designs, and the J-optimal design on it."""
    designs = enumerate_designs(machine, state, source)
    front = pareto_front(machine, state, source)
    assert list(front.cost) == sorted(front.cost)
    assert all(b > a for a, b in zip(front.reliability[:-1], front.reliability[1:], strict=True))
    for cost, reliability in zip(front.cost, front.reliability, strict=True):
        assert any(
            abs(d.cost - cost) <= 1e-9 and abs(d.reliability - reliability) <= 1e-9 for d in designs
        ), f"front vertex (C={cost}, R={reliability}) is no enumerated design"
    for d in designs:
        assert front.covers(d.reliability, d.cost), f"{d} lies above the front"
    # The J-optimal design minimises a linear function, so it lies on the front.
    optimum = designs[0]
    assert front.max_reliability(optimum.cost) == pytest.approx(optimum.reliability, abs=1e-9)
    vertex_best = min(
        1 - r + machine.rho * c for c, r in zip(front.cost, front.reliability, strict=True)
    )
    assert vertex_best == pytest.approx(optimum.objective, abs=1e-9)

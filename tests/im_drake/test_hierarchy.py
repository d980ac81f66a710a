"""The hierarchy's arrays (im_drake.hierarchy) on small machines worked by hand: the automata and
their labels, padding, costs with rho, the design rows of a deciding source, task probabilities,
production costs, and the cache of built hierarchies. The decision rule itself is checked against
the brute-force reference in test_decisions.py."""

from __future__ import annotations

import numpy as np
import pytest

from im_drake.hierarchy import MAX_DESIGN_ROWS, Hierarchy, hierarchy_of
from im_drake.machine import MachineError
from im_drake.machine_file import load_machine, parse_machine

# a (two algorithms) then b, whose automaton is keyed by a's algorithm; or c alone.
SOURCED = """
[machine]
name = "sourced"
rho = 0.5
states = ["s"]

[events.a]
description = "source"
[events.a.algorithms.a1]
cost = 0.2
reliability = [0.9]
[events.a.algorithms.a2]
cost = 0.0
reliability = [0.8]

[events.b]
description = "keyed by a"
[events.b.context]
values = { one = ["a:a1"], two = ["a:a2"] }
[events.b.algorithms.b1]
cost = 0.4
reliability = { one = [0.5], two = [0.9] }
[events.b.algorithms.b2]
cost = 0.0
reliability = { one = [0.6], two = [0.7] }
[events.b.algorithms.b3]
cost = 0.1
reliability = { one = [0.3], two = [0.2] }

[events.c]
description = "alone"
[events.c.algorithms.c1]
cost = 0.3
reliability = [0.99]

[grammar]
start = "S"
productions = [
  { lhs = "S", rhs = ["a", "b"], p = 0.7 },
  { lhs = "S", rhs = ["c"], p = 0.3 },
]
"""


@pytest.fixture(scope="module")
def machine():
    return parse_machine(SOURCED)


def test_the_arrays_of_a_machine_with_a_deciding_source(machine) -> None:
    h = Hierarchy(machine, "context")
    assert [a.label for a in h.automata] == ["a", "b [one]", "b [two]", "c"]
    assert h.decisions == ("a", "b [one]", "b [two]", "c", "S")
    assert h.slots == 3 and h.length == 2 and h.rounds == 1
    assert h.sizes.tolist() == [2, 3, 3, 1]
    assert h.valid.tolist() == [
        [True, True, False],
        [True, True, True],
        [True, True, True],
        [True, False, False],
    ]
    assert [str(t) for t in h.tasks] == ["a b", "c"]
    assert h.event_of.tolist() == [[0, 1], [2, -1]]  # c's task padded
    assert h.source_position.tolist() == [[-1, 0], [-1, -1]]
    assert h.automaton_of[0, 1].tolist()[:2] == [1, 2]  # b after a1: [one], after a2: [two]
    assert h.context_of[0, 1].tolist()[:2] == [0, 1]
    assert h.decides.tolist() == [[True, False], [False, False]]
    assert h.deciding.tolist() == [True, False, False, False]
    assert h.deciding_automata.tolist() == [0]
    # one row per slot of the source in the first task, one row for the second
    assert h.row_task.tolist() == [0, 0, 1]
    assert h.row_automaton.tolist() == [[0, 1], [0, 2], [3, -1]]
    assert h.row_fixed.tolist() == [[0, -1], [1, -1], [-1, -1]]
    assert h.task_rows.tolist() == [[0, 1], [2, -1]]
    np.testing.assert_array_equal(h.weighted_cost, 0.5 * h.cost)
    assert h.cost[1].tolist() == [0.4, 0.0, 0.1] and h.cost[3].tolist() == [0.3, 0.0, 0.0]
    assert h.cost_offset[3].tolist() == [1.15, np.inf, np.inf]
    assert h.event_cost.tolist() == [[0.2, 0.0, 0.0], [0.4, 0.0, 0.1], [0.3, 0.0, 0.0]]
    assert h.alternatives()[:3] == [
        ("coordination", "a", "a1"),
        ("coordination", "a", "a2"),
        ("coordination", "b [one]", "b1"),
    ]
    assert h.alternatives()[-2:] == [
        ("organization", "S", "S -> a b"),
        ("organization", "S", "S -> c"),
    ]
    automaton, slot = h.flat_index()
    assert automaton.tolist() == [0, 0, 1, 1, 1, 2, 2, 2, 3]
    assert slot.tolist() == [0, 1, 0, 1, 2, 0, 1, 2, 0]
    assert h.draw_row.tolist() == [2, 0, 1, 3]  # most algorithms first, ties in order


def test_every_row_is_rated_with_its_fixed_source_and_the_free_best(machine) -> None:
    h = Hierarchy(machine, "context")
    values = np.zeros((4, 3, 1))
    values[0, :2, 0] = [0.9, 0.85]
    values[1, :, 0] = [0.5, 0.6, 0.3]
    values[2, :, 0] = [0.9, 0.7, 0.2]
    values[3, 0, 0] = 0.99
    decisions = h.decide(values)
    # b [one]: J 1 - R + 0.5 C = 0.7, 0.4, 0.75 -> b2; b [two]: 0.3, 0.3, 0.85 -> b1 (first tie)
    assert decisions.best[:, 0].tolist() == [1, 1, 0, 0]
    row_a1 = 1 - 0.9 * 0.6 + 0.5 * (0.2 + 0.0)
    row_a2 = 1 - 0.85 * 0.9 + 0.5 * (0.0 + 0.4)
    row_c = 1 - 0.99 + 0.5 * 0.3
    np.testing.assert_allclose(decisions.row_cost[:, 0], [row_a1, row_a2, row_c], atol=1e-12)
    np.testing.assert_allclose(decisions.task_cost[:, 0], [min(row_a1, row_a2), row_c])
    assert decisions.task_row[:, 0].tolist() == [0 if row_a1 <= row_a2 else 1, 2]
    np.testing.assert_allclose(decisions.alternative_cost()[0, :2, 0], [row_a1, row_a2])
    assert decisions.alternative_cost()[0, 2, 0] == np.inf
    tasks, slots = decisions.recommended()
    best_task = int(np.argmin([min(row_a1, row_a2), row_c]))
    assert tasks.tolist() == [best_task]
    assert decisions.row_slots()[:, :, 0].tolist() == [[0, 1], [1, 0], [0, -1]]
    costs = h.production_costs(decisions.task_cost)
    np.testing.assert_allclose(costs[0, :, 0], [min(row_a1, row_a2), row_c])
    local = h.without_decisions().decide(values)
    # the previous rule keeps only the row whose source runs its own best (a2: J 0.15 < 0.2)
    assert local.row_cost[0, 0] == np.inf and local.row_cost[1, 0] == pytest.approx(row_a2)


def test_task_probability_is_the_product_of_the_productions_walked() -> None:
    paper = load_machine()
    h = Hierarchy(paper, "event")
    p = np.zeros((*h.production_valid.shape, 2))
    p[..., 0] = h.initial_production_probability
    p[0, :2, 1] = [0.9, 0.1]  # S -> e3 A, S -> e0 A
    p[2, :2, 1] = [0.25, 0.75]  # B -> e2 C, B -> e5 C
    p[1, 0, 1] = p[3, 0, 1] = 1.0
    tasks = [str(t) for t in h.tasks]
    probability = h.task_probability(p)
    np.testing.assert_allclose(probability[:, 0], [0.25] * 4)
    expected = {
        "e3 e4 e1 e2 e4 e1": 0.9 * 0.25,
        "e3 e4 e1 e5 e4 e1": 0.9 * 0.75,
        "e0 e4 e1 e2 e4 e1": 0.1 * 0.25,
        "e0 e4 e1 e5 e4 e1": 0.1 * 0.75,
    }
    np.testing.assert_allclose(probability[:, 1], [expected[t] for t in tasks])
    assert h.passes.sum(axis=1).tolist() == [4, 4, 4, 4]


def test_keyings_by_event_and_by_value_and_a_bad_keying(machine) -> None:
    assert [a.label for a in Hierarchy(machine, "event").automata] == ["a", "b", "c"]
    assert [a.label for a in Hierarchy(machine, "value").automata] == [
        "a",
        "b [one]",
        "b [two]",
        "c",
    ]
    assert [a.label for a in Hierarchy(machine, "task").automata] == ["a @ a b", "b @ a b", "c @ c"]
    assert not Hierarchy(machine, "event").deciding.any()
    with pytest.raises(ValueError, match="keying must be one of event, task, context, got 'x'"):
        Hierarchy(machine, "x")  # type: ignore[arg-type]
    assert Hierarchy(machine, rho=2.0).rho == 2.0 and Hierarchy(machine).rho == 0.5


def test_built_hierarchies_are_shared_per_machine_keying_and_rho(machine) -> None:
    h = hierarchy_of(machine, "context")
    assert hierarchy_of(machine, "context") is h and hierarchy_of(machine) is h
    assert hierarchy_of(machine, "context", 0.5) is h
    assert hierarchy_of(machine, "context", 1.0) is not h
    assert hierarchy_of(machine, "context", 1.0).rho == 1.0
    assert hierarchy_of(machine, "event") is not h
    assert hierarchy_of(machine, "value").keying == "value"
    paper = load_machine()
    assert hierarchy_of(paper, "value") is hierarchy_of(paper, "context")  # no contexts


def test_too_many_design_rows_are_refused_naming_the_machine(monkeypatch, machine) -> None:
    monkeypatch.setattr("im_drake.hierarchy.MAX_DESIGN_ROWS", 1)
    with pytest.raises(MachineError, match=r"machine 'sourced': its tasks have more than 1 "):
        Hierarchy(machine, "context")
    assert MAX_DESIGN_ROWS > 1


def test_the_true_cost_scores_each_occurrence_in_the_context_its_source_chose(machine) -> None:
    """A source at position 0: b after a2 is scored in context "two", after a1 in "one"; runs
    whose tasks all end early are scored to their end."""
    h = Hierarchy(machine, "context")
    truth = h.truth({(e, a, c): r for e, a, c, r in _reliabilities(machine)})
    tasks = np.array([0, 0, 1])
    slots = np.array([[1, 0, 0], [0, 2, -1]])  # a2 b1 | a1 b3 | c1
    reliability, cost = h.true_cost(truth, tasks, slots)
    np.testing.assert_allclose(reliability, [0.8 * 0.9, 0.9 * 0.3, 0.99])
    np.testing.assert_allclose(
        cost, 1.0 - reliability + 0.5 * np.array([0.0 + 0.4, 0.2 + 0.1, 0.3]), atol=1e-12
    )
    # All the runs' tasks end before the longest task (c alone): each scored up to its end.
    reliability, cost = h.true_cost(truth, np.array([1, 1]), np.array([[0, 0], [-1, -1]]))
    np.testing.assert_allclose(reliability, [0.99, 0.99])
    np.testing.assert_allclose(cost, 1.0 - 0.99 + 0.5 * 0.3, atol=1e-12)


def _reliabilities(machine):
    for event in machine.events:
        for algorithm in event.algorithms:
            for value in event.context_values:
                yield event.id, algorithm.name, value, algorithm.reliability_in(value, 0)

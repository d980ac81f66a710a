"""Off-line optimal design by enumeration (im_drake.design)."""

from __future__ import annotations

import math
from pathlib import Path
from unittest.mock import patch

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from im_drake.design import (
    ENUMERATION_LIMIT,
    Design,
    compare_with_optimum,
    conditional_reliabilities,
    design_count,
    enumerate_designs,
    evaluate_design,
    optimal_design,
    optimal_designs,
    reliabilities_in_state,
    resolve_task,
    table_reliability,
)
from im_drake.machine import Machine, MachineError
from im_drake.machine_file import load_machine, machine_from_dict, parse_machine
from im_drake.synthetic import chain_of_choices, wide_task
from tests.im_drake.commands import learn, run
from tests.strategies import machines

LIGHTS_ON, LIGHTS_OFF = 0, 1


# ---------------------------------------------------------------------------------------------
# The paper's machine (the optimum docs/design.md states, "Decisions the paper leaves open")


def test_lights_on_optimum_is_stereo_m0_with_msd4(grab_strut: Machine) -> None:
    designs = enumerate_designs(grab_strut, LIGHTS_ON)
    best = designs[0]
    assert best.label == "e3(M0) e4 e1(PI) e2(MSD4) e4 e1(PI)"
    assert best.objective == pytest.approx(1 - 0.85 * 0.95**3 + 0.7, abs=1e-12)
    assert round(best.objective, 3) == 0.971
    best_prior = next(d for d in designs if d.task.events[0] == "e0")
    assert best_prior.label == "e0 e4 e1(PI) e2(MSD4) e4 e1(PI)"
    assert round(best_prior.objective, 3) == 1.057


def test_lights_off_optimum_is_the_prior_with_msd1(grab_strut: Machine) -> None:
    designs = enumerate_designs(grab_strut, "lights-off")
    best = designs[0]
    assert best.label == "e0 e4 e1(PI) e2(MSD1) e4 e1(PI)"
    assert round(best.objective, 3) == 1.057
    best_stereo = next(d for d in designs if d.task.events[0] == "e3")
    assert best_stereo.label == "e3(M0) e4 e1(PI) e2(MSD1) e4 e1(PI)"
    assert round(best_stereo.objective, 3) == 1.100


def test_optimal_designs_per_state_and_design_fields(grab_strut: Machine) -> None:
    optima = optimal_designs(grab_strut)
    assert list(optima) == ["lights-on", "lights-off"]
    best = optima["lights-on"]
    assert best.task_string == "e3 e4 e1 e2 e4 e1"
    assert best.algorithm_per_event == {
        "e3": "M0",
        "e4": "Paul",
        "e1": "PI",
        "e2": "MSD4",
    }
    assert best.cost == pytest.approx(0.7)
    assert best.reliability == pytest.approx(0.85 * 0.95**3)
    assert str(best) == best.label


def test_design_counts_and_readings(grab_strut: Machine) -> None:
    per_event = enumerate_designs(grab_strut, LIGHTS_ON)
    per_occurrence = enumerate_designs(grab_strut, LIGHTS_ON, per="occurrence")
    # Tasks: e3 + e2 (2*2*4), e3 + e5 (2*2), e0 + e2 (2*4), e0 + e5 (2); e1 twice per task.
    assert len(per_event) == 16 + 4 + 8 + 2
    assert len(per_occurrence) == 32 + 8 + 16 + 4
    assert {d.choice for d in per_event} <= {d.choice for d in per_occurrence}
    for state in (LIGHTS_ON, LIGHTS_OFF):
        assert (
            optimal_design(grab_strut, state, per="occurrence").choice
            == optimal_design(grab_strut, state).choice
        )
    mixed = next(d for d in per_occurrence if d.algorithms[2] != d.algorithms[-1])
    with pytest.raises(ValueError, match="translates event 'e1' by both"):
        _ = mixed.algorithm_per_event
    with pytest.raises(ValueError, match="per must be"):
        enumerate_designs(grab_strut, LIGHTS_ON, per="task")  # type: ignore[arg-type]


def test_rho_overrides_the_machine_weight(grab_strut: Machine) -> None:
    # Without a cost weight, the most reliable design wins: stereo M1 with MSD4 and PI.
    best = optimal_design(grab_strut, LIGHTS_ON, rho=0.0)
    assert best.label == "e3(M1) e4 e1(PI) e2(MSD4) e4 e1(PI)"
    assert best.objective == pytest.approx(1 - 0.95**4)


# ---------------------------------------------------------------------------------------------
# Ties, sources, errors


def _two_equal_alternatives() -> Machine:
    return machine_from_dict(
        {
            "machine": {"name": "tie", "rho": 1.0},
            "events": {
                "a": {"algorithms": {"X": {"cost": 0.1, "reliability": 0.9}}},
                "b": {"algorithms": {"Y": {"cost": 0.1, "reliability": 0.9}}},
                "c": {
                    "algorithms": {
                        "first": {"cost": 0.2, "reliability": 0.5},
                        "second": {"cost": 0.2, "reliability": 0.5},
                    }
                },
            },
            "grammar": {
                "start": "S",
                "productions": [
                    {"lhs": "S", "rhs": ["a", "T"], "p": 0.5},
                    {"lhs": "S", "rhs": ["b", "T"], "p": 0.5},
                    {"lhs": "T", "rhs": ["c"], "p": 1.0},
                ],
            },
        }
    )


def test_ties_go_to_the_first_design_in_file_order() -> None:
    machine = _two_equal_alternatives()
    designs = enumerate_designs(machine, 0)
    assert [d.label for d in designs] == ["a c(first)", "a c(second)", "b c(first)", "b c(second)"]
    assert len({d.objective for d in designs}) == 1


def test_sources_dict_and_callable(grab_strut: Machine) -> None:
    table = table_reliability(grab_strut)
    assert table[("e2", "MSD1", LIGHTS_OFF)] == 0.95
    flipped = {(e, a, s): table[(e, a, 1 - s)] for e, a, s in table}
    # Swapping the states swaps the optima.
    assert (
        optimal_design(grab_strut, LIGHTS_ON, flipped).choice
        == optimal_design(grab_strut, LIGHTS_OFF).choice
    )

    def always_sure(event_id: str, algorithm: str, state: int) -> float:
        return 1.0

    cheapest = optimal_design(grab_strut, LIGHTS_ON, always_sure)
    assert cheapest.reliability == 1.0
    assert cheapest.cost == pytest.approx(0.3)


def test_source_errors_name_what_is_missing(grab_strut: Machine) -> None:
    table = table_reliability(grab_strut)
    del table[("e2", "MSD4", LIGHTS_OFF)]
    with pytest.raises(ValueError, match=r"event 'e2', algorithm 'MSD4' in state 1 \(lights-off\)"):
        enumerate_designs(grab_strut, LIGHTS_OFF, table)
    enumerate_designs(grab_strut, LIGHTS_ON, table)  # the other state does not need it
    with pytest.raises(ValueError, match="outside"):
        reliabilities_in_state(grab_strut, 0, lambda e, a, s: 1.5)
    with pytest.raises(MachineError, match="unknown environment state"):
        enumerate_designs(grab_strut, "dusk")
    bare = machine_from_dict(
        {
            "machine": {"name": "bare", "rho": 1.0},
            "events": {"a": {"algorithms": {"X": {"cost": 0.1}}}},
            "grammar": {"start": "S", "productions": [{"lhs": "S", "rhs": ["a"], "p": 1.0}]},
        }
    )
    with pytest.raises(MachineError, match="events.a.algorithms.X"):
        optimal_design(bare, 0)
    assert optimal_design(bare, 0, {("a", "X", 0): 0.5}).objective == pytest.approx(0.6)


def test_a_source_is_used_for_every_state(grab_strut: Machine) -> None:
    """optimal_designs looks each state up in the source given (the flipped table swaps them)."""
    table = table_reliability(grab_strut)
    flipped = {(e, a, s): table[(e, a, 1 - s)] for e, a, s in table}
    optima = optimal_designs(grab_strut, flipped)
    assert [d.label for d in optima.values()] == [
        optimal_design(grab_strut, state).label for state in (LIGHTS_OFF, LIGHTS_ON)
    ]


def test_the_table_keys_an_event_with_a_context_by_its_value() -> None:
    machine = load_machine("grab-strut-drake-table")
    table = table_reliability(machine)
    assert table[("e2", "MSD4", LIGHTS_ON, "prior")] == 0.36
    assert table[("e2", "MSD4", LIGHTS_ON, "M0")] == 0.94
    assert table[("e1", "PD", LIGHTS_OFF)] == 0.88
    assert ("e2", "MSD4", LIGHTS_ON) not in table and ("e1", "PD", LIGHTS_OFF, "") not in table
    for state in (LIGHTS_ON, LIGHTS_OFF):
        assert conditional_reliabilities(machine, state, table) == conditional_reliabilities(
            machine, state
        )


def test_a_callable_source_gets_the_state_and_the_context_value_of_contextual_events() -> None:
    machine = load_machine("grab-strut-drake-table")
    table = table_reliability(machine)
    calls: set[tuple[str, int, tuple[str, ...]]] = set()

    def source(event_id: str, algorithm: str, state: int, *context: str) -> float:
        calls.add((event_id, state, context))
        return table[(event_id, algorithm, state, *context)]

    for state in (LIGHTS_ON, LIGHTS_OFF):
        assert conditional_reliabilities(machine, state, source) == conditional_reliabilities(
            machine, state
        )
    assert ("e1", LIGHTS_OFF, ()) in calls and ("e2", LIGHTS_ON, ("M1",)) in calls
    assert {e for e, _, context in calls if context} == {"e2", "e5"}


def test_reliabilities_in_state_drop_the_context_only_where_none_matters(
    grab_strut: Machine,
) -> None:
    expected = {(e, a): r for (e, a, _), r in conditional_reliabilities(grab_strut, 1).items()}
    assert reliabilities_in_state(grab_strut, LIGHTS_OFF) == expected
    assert expected[("e2", "MSD1")] == 0.95 and len(expected) == 11
    with pytest.raises(
        ValueError,
        match=r"event 'e2', algorithm 'MSD1' depends on its context \(value 'M0'\): use "
        "conditional_reliabilities",
    ):
        reliabilities_in_state(load_machine("grab-strut-drake-table"), LIGHTS_ON)


def test_a_task_string_with_two_derivations_is_refused() -> None:
    def event(reliability: float) -> dict:
        return {"algorithms": {"X": {"cost": 0.1, "reliability": reliability}}}

    def production(lhs: str, *rhs: str) -> dict:
        return {"lhs": lhs, "rhs": list(rhs), "p": 0.5 if lhs == "S" else 1.0}

    machine = machine_from_dict(
        {
            "machine": {"name": "twice", "rho": 1.0},
            "events": {"a": event(0.9), "b": event(0.8)},
            "grammar": {
                "start": "S",
                "productions": [
                    production("S", "a", "T"),
                    production("S", "a", "U"),
                    production("T", "b"),
                    production("U", "b"),
                ],
            },
        }
    )
    with pytest.raises(ValueError, match=r"'a b' has several derivations \(productions \(0, 2\); "):
        resolve_task(machine, "a b")
    second = machine.grammar.tasks()[1]
    assert resolve_task(machine, second) is second
    assert evaluate_design(machine, 0, second, ["X", "X"]).task.productions == (1, 3)


def test_evaluate_design_by_mapping_or_sequence(grab_strut: Machine) -> None:
    by_event = evaluate_design(
        grab_strut, LIGHTS_ON, "e3 e4 e1 e2 e4 e1", {"e3": "M0", "e1": "PI", "e2": "MSD4"}
    )
    assert by_event.choice == optimal_design(grab_strut, LIGHTS_ON).choice
    by_occurrence = evaluate_design(
        grab_strut, LIGHTS_ON, by_event.task, ["M0", "Paul", "PD", "MSD4", "Paul", "PI"]
    )
    assert by_occurrence.reliability == pytest.approx(0.85 * 0.85 * 0.95 * 0.95)
    with pytest.raises(ValueError, match="no algorithm given for event 'e2'"):
        evaluate_design(grab_strut, LIGHTS_ON, "e0 e4 e1 e2 e4 e1", {"e1": "PI"})
    with pytest.raises(ValueError, match="not a task of the grammar"):
        evaluate_design(grab_strut, LIGHTS_ON, "e1 e2", {})
    with pytest.raises(ValueError, match="6 event occurrences but 2"):
        evaluate_design(grab_strut, LIGHTS_ON, by_event.task, ["M0", "Paul"])
    with pytest.raises(MachineError, match="no algorithm 'PID'"):
        evaluate_design(
            grab_strut, LIGHTS_ON, by_event.task, {"e3": "M0", "e1": "PID", "e2": "MSD4"}
        )


# ---------------------------------------------------------------------------------------------
# Properties on random machines


def _brute_force_optimum(machine: Machine, state: int) -> float:
    """Least J over tasks and per-event algorithm choices, computed apart from im_drake.design."""
    table = table_reliability(machine)
    best = math.inf
    for task in machine.grammar.tasks():
        counts = {e: task.events.count(e) for e in task.events}
        partial: list[tuple[float, float]] = [(1.0, 0.0)]
        for event_id, n in counts.items():
            options = [
                (table[(event_id, a.name, state)] ** n, a.cost * n)
                for a in machine.event(event_id).algorithms
            ]
            partial = [(r * r2, c + c2) for r, c in partial for r2, c2 in options]
        best = min(best, min(1 - r + machine.rho * c for r, c in partial))
    return best


def _file_order(machine: Machine, design: Design) -> tuple[int, tuple[int, ...]]:
    choices = dict(zip(design.task.events, design.algorithms, strict=True))
    return machine.grammar.tasks().index(design.task), tuple(
        machine.event(e).algorithm_index(a) for e, a in choices.items()
    )


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(machine=machines(), data=st.data())
def test_enumeration_properties(machine: Machine, data: st.DataObject) -> None:
    state = data.draw(st.integers(0, len(machine.states) - 1))
    per_event = enumerate_designs(machine, state)
    per_occurrence = enumerate_designs(machine, state, per="occurrence")
    for designs in (per_event, per_occurrence):
        objectives = [d.objective for d in designs]
        assert all(b >= a - 1e-12 for a, b in zip(objectives, objectives[1:], strict=False))
        for d in designs:
            assert d.objective == pytest.approx(1 - d.reliability + machine.rho * d.cost, abs=1e-12)
    assert per_event[0].objective == pytest.approx(_brute_force_optimum(machine, state), abs=1e-12)
    assert per_occurrence[0].objective <= per_event[0].objective + 1e-12
    expected_count = sum(
        math.prod(len(machine.event(e).algorithms) for e in set(task.events))
        for task in machine.grammar.tasks()
    )
    assert len(per_event) == expected_count
    assert len({d.choice for d in per_event}) == expected_count
    # The optimum is the first design in file order among those tied with the least J.
    tied = [d for d in per_event if d.objective <= per_event[0].objective + 1e-12]
    assert min(tied, key=lambda d: _file_order(machine, d)).choice == per_event[0].choice


def _task_table_agrees(machine: Machine) -> None:
    table = machine.task_table
    index = {e.id: k for k, e in enumerate(machine.events)}
    for d, task in enumerate(machine.grammar.tasks()):
        n, steps = len(task.events), len(task.productions)
        assert table.lengths[d] == n
        assert table.events[d, :n].tolist() == [index[e] for e in task.events]
        assert (table.events[d, n:] == -1).all() and (table.productions[d, steps:] == -1).all()
        assert table.productions[d, :steps].tolist() == list(task.productions)
        assert table.first_position[d, :n].tolist() == [task.events.index(e) for e in task.events]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(machine=machines(max_nonterminals=4), data=st.data())
def test_the_array_search_equals_the_enumeration(machine: Machine, data: st.DataObject) -> None:
    import im_drake.design as design

    _task_table_agrees(machine)
    state = data.draw(st.integers(0, len(machine.states) - 1))
    for per in ("event", "occurrence"):
        designs = enumerate_designs(machine, state, per=per)
        assert design.design_count(machine, per) == len(designs)
    # per event, the decision rule (tests/im_drake/test_decisions.py): never below the least J
    least = enumerate_designs(machine, state)[0].objective
    assert optimal_design(machine, state).objective >= least - 1e-12
    per_occurrence = enumerate_designs(machine, state, per="occurrence")
    assert optimal_design(machine, state, per="occurrence") == per_occurrence[0]  # same numbers
    with patch.object(design, "ENUMERATION_LIMIT", 0):
        searched = optimal_design(machine, state, per="occurrence")
    assert searched.objective == pytest.approx(per_occurrence[0].objective, abs=1e-12)
    assert searched.task == per_occurrence[0].task  # the first task in file order among ties


def test_a_learned_design_is_compared_with_the_rho_given(grab_strut: Machine) -> None:
    """compare_with_optimum re-scores a given design with ``rho`` (not the machine's), as it
    ranks every design with it."""
    learned = optimal_design(grab_strut, LIGHTS_ON)
    comparison = compare_with_optimum(grab_strut, LIGHTS_ON, learned, rho=0.25)
    rescored = evaluate_design(grab_strut, LIGHTS_ON, learned.task, learned.algorithms, rho=0.25)
    assert comparison.learned.objective == pytest.approx(rescored.objective, abs=1e-15)
    assert comparison.learned.objective == pytest.approx(
        1.0 - learned.reliability + 0.25 * learned.cost, abs=1e-12
    )
    assert comparison.optimum == optimal_design(grab_strut, LIGHTS_ON, rho=0.25)


def _twins(first: str, second: str) -> Machine:
    """One event whose two algorithms are the same (R 0.9, C 0.1), named ``first`` and ``second``
    in file order."""
    algorithms = {
        first: {"cost": 0.1, "reliability": 0.9},
        second: {"cost": 0.1, "reliability": 0.9},
    }
    return machine_from_dict(
        {
            "machine": {"name": "twins", "rho": 1.0},
            "events": {"e": {"algorithms": algorithms}},
            "grammar": {"start": "S", "productions": [{"lhs": "S", "rhs": ["e"], "p": 1.0}]},
        }
    )


def test_the_optimum_of_two_equal_algorithms_is_the_first_in_file_order(monkeypatch) -> None:
    """Two algorithms both most reliable and cheapest: every search takes the first in file
    order, whatever their names' alphabetical order (also the search beyond the enumeration
    limit, which takes each event's dominant algorithm)."""
    for first, second in (("zeta", "alpha"), ("alpha", "zeta")):
        machine = _twins(first, second)
        assert optimal_design(machine, 0).label == f"e({first})"
        assert enumerate_designs(machine, 0)[0].label == f"e({first})"
        assert optimal_design(machine, 0, per="occurrence").label == f"e({first})"
        with monkeypatch.context() as beyond:
            beyond.setattr("im_drake.design.ENUMERATION_LIMIT", 0)
            assert optimal_design(machine, 0, per="occurrence").label == f"e({first})"


SENSOR_FILTER = {
    "machine": {"name": "sensor-filter", "rho": 1.0},
    "events": {
        "sense": {
            "algorithms": {
                "A": {"cost": 0.0, "reliability": 0.95},
                "B": {"cost": 0.0, "reliability": 0.94},
            }
        },
        "filter": {
            "context": {"values": {"afterA": ["sense:A"], "afterB": ["sense:B"]}},
            "algorithms": {
                "free": {"cost": 0.0, "reliability": {"afterA": 0.5, "afterB": 0.99}},
                "paid": {"cost": 0.3, "reliability": {"afterA": 0.99, "afterB": 0.99}},
            },
        },
    },
    "grammar": {"start": "S", "productions": [{"lhs": "S", "rhs": ["sense", "filter"], "p": 1.0}]},
}
"""Sensor A is better alone, but only after B does the free filter work: the optimum is B free."""


@pytest.mark.parametrize(
    ("name", "state"),
    [("grab-strut-drake-table", 0), ("grab-strut-drake-table", 1), ("sensor-filter", 0)],
)
def test_the_occurrence_optimum_of_a_machine_with_contexts_is_the_enumerations(
    name: str, state: int, monkeypatch
) -> None:
    """Each occurrence scored in the context its source chose: the numpy scoring of every design,
    and the search beyond the enumeration limit, find the enumeration's least J."""
    machine = machine_from_dict(SENSOR_FILTER) if name == "sensor-filter" else load_machine(name)
    listed = enumerate_designs(machine, state, per="occurrence")
    best = optimal_design(machine, state, per="occurrence")
    assert best.label == listed[0].label
    assert best.objective == pytest.approx(listed[0].objective, abs=1e-12)
    monkeypatch.setattr("im_drake.design.ENUMERATION_LIMIT", 0)
    searched = optimal_design(machine, state, per="occurrence")
    assert searched.objective == pytest.approx(listed[0].objective, abs=1e-9)
    assert searched.task == listed[0].task
    if name == "sensor-filter":
        assert best.label == "sense(B) filter(free)"


def test_enumerated_designs_are_scored_with_the_rho_given(grab_strut: Machine) -> None:
    for design in enumerate_designs(grab_strut, LIGHTS_ON, rho=0.25)[:5]:
        assert design.objective == pytest.approx(
            1.0 - design.reliability + 0.25 * design.cost, abs=1e-12
        )


def test_a_count_of_designs_beyond_int64_is_exact() -> None:
    """A task of 20 events of 9 algorithms has 9**20 (> 2**63) designs: counted exactly."""
    events = {
        f"e{i}": {"algorithms": {f"a{j}": {"cost": 0.0} for j in range(9)}} for i in range(20)
    }
    machine = machine_from_dict(
        {
            "machine": {"name": "wide", "rho": 1.0},
            "events": events,
            "grammar": {
                "start": "S",
                "productions": [{"lhs": "S", "rhs": list(events), "p": 1.0}],
            },
        }
    )
    assert design_count(machine) == 9**20 and design_count(machine, "occurrence") == 9**20


def test_the_occurrence_optimum_with_large_costs_is_the_enumerations() -> None:
    """Costs of a thousand units (the rounding slack of the numpy scoring grows with them)."""
    dear = machine_from_dict(
        {
            "machine": {"name": "dear", "rho": 2.0},
            "events": {
                "a": {
                    "algorithms": {
                        "cheap": {"cost": 0.0, "reliability": 0.5},
                        "dear": {"cost": 1000.0, "reliability": 0.99},
                    }
                },
                "b": {"algorithms": {"b1": {"cost": 3.0, "reliability": 0.9}}},
            },
            "grammar": {"start": "S", "productions": [{"lhs": "S", "rhs": ["a", "b"], "p": 1.0}]},
        }
    )
    best = optimal_design(dear, 0, per="occurrence")
    assert best.label == enumerate_designs(dear, 0, per="occurrence")[0].label == "a(cheap) b"
    assert best.objective == pytest.approx(1.0 - 0.5 * 0.9 + 2.0 * 3.0, abs=1e-12)


def test_twenty_events_of_four_algorithms_find_their_optimum_without_listing(
    tmp_path: Path, capsys
) -> None:
    machine = parse_machine(wide_task(20, 4))
    assert design_count(machine) == 4**20 > ENUMERATION_LIMIT
    with pytest.raises(ValueError, match=r"has 1099511627776 designs, more than the 50000"):
        enumerate_designs(machine, 0)
    best = optimal_design(machine, 0)
    # the events are alike, and here the best design gives all of them one algorithm
    assert best.objective == pytest.approx(
        min(1 - (0.99 - 0.9 * j / 4) ** 20 + 20 * 0.01 * j for j in range(4))
    )
    path = tmp_path / "wide.toml"
    path.write_text(wide_task(20, 4))
    code, stdout, _ = run(learn(path, tmp_path / "out"), capsys)
    assert code == 0 and f"J={best.objective:.3f}" in stdout


def test_the_front_search_equals_the_enumeration_with_and_without_contexts(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import im_drake.design as design

    machines = [
        load_machine(),
        load_machine("grab-strut-drake-table"),
        parse_machine(wide_task(3, 3)),
    ]
    expected = {
        (m.name, s, per): design.enumerate_designs(m, s, per=per)[0]
        for m in machines
        for s in range(len(m.states))
        for per in ("event", "occurrence")
    }
    monkeypatch.setattr(design, "ENUMERATION_LIMIT", 0)
    for (name, state, per), optimum in expected.items():
        machine = next(m for m in machines if m.name == name)
        found = design.optimal_design(machine, state, per=per)
        assert found.objective == pytest.approx(optimum.objective, abs=1e-12)
        assert found.label == optimum.label


def test_ten_thousand_algorithms_on_one_event(tmp_path: Path, capsys) -> None:
    path = tmp_path / "many.toml"
    path.write_text(wide_task(1, 10_000))
    machine = parse_machine(path.read_text())
    assert optimal_design(machine, 0).label == "e0(A0)"
    argv = ["learn", str(path), "--runs", "5", "--iterations", "20", "--no-progress"]
    code, stdout, _ = run(argv + ["--out", str(tmp_path / "out")], capsys)
    assert code == 0 and "e0(A0)" in stdout


def test_the_search_over_many_tasks_visits_only_those_whose_bound_can_win(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import im_drake.design as design

    # a0 gets a second algorithm, cheaper and less reliable: the 256 tasks through a0 have no
    # algorithm both most reliable and cheapest there, so they need the programme, but only
    # those whose lower bound of J is below the best J found are searched
    text = chain_of_choices(9).replace(
        "[events.a0.algorithms.X]", "[events.a0.algorithms.W]\ncost = 0.0\nreliability = [0.5]\n"
        "[events.a0.algorithms.X]"
    )  # fmt: skip
    machine = parse_machine(text)
    expected = design.enumerate_designs(machine, 0, per="occurrence")[0]
    searched = []
    search = design._best_in_task
    monkeypatch.setattr(design, "ENUMERATION_LIMIT", 0)
    monkeypatch.setattr(
        design,
        "_best_in_task",
        lambda m, task, *rest: searched.append(task) or search(m, task, *rest),
    )
    found = design.optimal_design(machine, 0, per="occurrence")
    assert found.objective == pytest.approx(expected.objective, abs=1e-12)
    assert found.task == expected.task
    assert 0 < len(searched) < len(machine.grammar.tasks()) // 2

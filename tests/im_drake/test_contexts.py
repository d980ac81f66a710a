"""Contexts in the machine file: parsing, every validation error, the occurrence's context value,
and the off-line optimum that scores each occurrence in its own context."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from im_drake.design import conditional_reliabilities, enumerate_designs, optimal_design
from im_drake.hierarchy import Hierarchy
from im_drake.machine import MachineError
from im_drake.machine_file import load_machine, parse_machine, shipped_machine_path
from im_drake.synthetic import long_task
from tests.im_drake.commands import deadline, learn, run

TOY = (Path(__file__).parent / "data" / "toy-context.toml").read_text()
"""A machine where pooling a grasp's statistics over its contexts misleads (see the file)."""


def with_context(context: str, reliability: str = "[0.9]") -> str:
    """The toy machine with g's context (and reliabilities) replaced."""
    head, _, rest = TOY.partition("[events.g.context]")
    _, _, tail = rest.partition("[events.g.algorithms.G1]")
    tail = (
        "[events.g.algorithms.G1]\ncost = 0.0\nreliability = "
        + reliability
        + "\n[events.g.algorithms.G2]\ncost = 0.0\nreliability = "
        + reliability
        + "\n"
        + tail.split("reliability = { after-a = [0.20], after-b = [0.60] }\n", 1)[1]
    )
    return head + context + "\n" + tail


def test_the_shipped_drake_machines_key_the_grasps_by_pose_source() -> None:
    for name in ("grab-strut-drake", "grab-strut-drake-table"):
        machine = load_machine(name)
        for event_id in ("e2", "e5"):
            context = machine.event(event_id).context
            assert context is not None
            assert tuple(context.values) == ("prior", "M0", "M1")
            assert context.learned == {"prior": "prior", "M0": "stereo", "M1": "stereo"}
            assert context.sources == ("e0", "e3")
        assert machine.event("e1").context is None
    table = load_machine("grab-strut-drake-table")
    msd4 = table.event("e2").algorithms[3]
    assert msd4.reliability_in("prior", 0) == 0.36
    assert msd4.reliability_in("M1", 1) == 0.97
    assert table.event("e1").algorithms[0].reliability_in("", 1) == 0.88


def test_an_occurrence_takes_the_value_of_the_last_source_before_it() -> None:
    both = '{ lhs = "S", rhs = ["a", "b", "X"], p = 0.25 }'
    text = TOY.replace(
        '{ lhs = "S", rhs = ["a", "X"], p = 0.5 },',
        '{ lhs = "S", rhs = ["a", "X"], p = 0.25 },\n  ' + both + ",",
    )
    machine = parse_machine(text)
    task = next(t for t in machine.grammar.tasks() if t.events == ("a", "b", "g"))
    assert machine.occurrence_contexts(task, ("A", "B", "G1")) == ("", "", "after-b")
    table = load_machine("grab-strut-drake-table")
    stereo = table.grammar.tasks()[0]
    algorithms = ("M1", "Paul", "PI", "MSD4", "Paul", "PI")
    assert table.occurrence_contexts(stereo, algorithms)[3] == "M1"
    prior = table.grammar.tasks()[2]
    assert table.occurrence_contexts(prior, ("rough-prior",) + algorithms[1:])[3] == "prior"


def test_a_value_with_an_empty_list_applies_when_no_source_ran() -> None:
    text = TOY.replace(
        '{ lhs = "S", rhs = ["b", "X"], p = 0.5 },',
        '{ lhs = "S", rhs = ["b", "X"], p = 0.25 },\n  { lhs = "S", rhs = ["X"], p = 0.25 },',
    ).replace('["a", "X"], p = 0.5', '["a", "X"], p = 0.5')
    with pytest.raises(MachineError, match=r"in task 'g', g runs before any of its context"):
        parse_machine(text)
    fixed = text.replace(
        'values = { after-a = ["a"], after-b = ["b"] }',
        'values = { after-a = ["a"], after-b = ["b"], none = [] }',
    ).replace("after-b = [0.30] }", "after-b = [0.30], none = [0.5] }")
    fixed = fixed.replace("after-b = [0.60] }", "after-b = [0.60], none = [0.5] }")
    machine = parse_machine(fixed)
    bare = next(t for t in machine.grammar.tasks() if t.events == ("g",))
    assert machine.occurrence_contexts(bare, ("G1",)) == ("none",)


@pytest.mark.parametrize(
    ("context", "message"),
    [
        ('[events.g.context]\nvalues = { x = ["z"] }', r"unknown event 'z'"),
        ('[events.g.context]\nvalues = { x = ["a:Q"], y = ["b"] }', r"has no algorithm 'Q'"),
        (
            '[events.g.context]\nvalues = { x = ["a"], y = ["a:A"], z = ["b"] }',
            r"a:A gives two context values",
        ),
        ('[events.g.context]\nvalues = { x = ["a"] , y = ["b", "g"] }', r"never runs before 'g'"),
        ('[events.g.context]\nvalues = { x = ["a:"] }', r"neither 'event' nor 'event:algorithm'"),
        ('[events.g.context]\nvalues = { x = "a" }', r"must be a list"),
        ("[events.g.context]\nvalues = { x = [], y = [] }", r"only one value may apply"),
        ('[events.g.context]\nvalues = { x = ["a"], y = ["b"] }\nwhen = 1', r"unknown key"),
        (
            '[events.g.context]\nvalues = { x = ["a"], y = ["b"] }\nlearn = { x = ["y"] }',
            r"the pool's name is the name of another context value",
        ),
        (
            '[events.g.context]\nvalues = { x = ["a"], y = ["b"] }\nlearn = { p = ["x", "q"] }',
            r"'q' is not a context value",
        ),
        (
            '[events.g.context]\nvalues = { x = ["a"], y = ["b"] }\n'
            'learn = { p = ["x"], r = ["x"] }',
            r"value 'x' is in two pools",
        ),
        (
            '[events.g.context]\nvalues = { x = ["a"], y = ["b"] }\n'
            'learn = { x = ["x", "y"], r = ["x"] }',
            r"value 'x' is in two pools \('x', 'r'\)",
        ),
        (
            '[events.g.context]\nvalues = { x = ["a"], y = ["b"] }\nlearn = { p = ["x", "x"] }',
            r"learn\.p: value 'x' is listed twice",
        ),
        (
            '[events.g.context]\nvalues = { x = ["a"], y = ["b"] }\nlearn = { p = [] }',
            r"learn\.p is empty",
        ),
    ],
)
def test_a_bad_context_is_one_clear_error(context: str, message: str) -> None:
    with pytest.raises(MachineError, match=message):
        parse_machine(with_context(context))


def test_a_source_event_must_cover_all_its_algorithms() -> None:
    full = '{ prior = ["e0"], M0 = ["e3:M0"], M1 = ["e3:M1"] }\nlearn = { stereo = ["M0", "M1"] }'
    text = shipped_machine_path("grab-strut-drake").read_text()
    assert full in text
    with pytest.raises(MachineError, match=r"its algorithm\(s\) M1 give no value"):
        parse_machine(text.replace(full, '{ prior = ["e0"], M0 = ["e3:M0"] }'))


def test_contexts_must_not_form_a_cycle() -> None:
    text = """
[machine]
name = "cycle"
rho = 1.0
[events.a.algorithms.A]
cost = 0.0
[events.a.context]
values = { x = ["b"], none = [] }
[events.b.algorithms.B]
cost = 0.0
[events.b.context]
values = { y = ["a"], none = [] }
[grammar]
start = "S"
productions = [
  { lhs = "S", rhs = ["a", "b", "a", "b"], p = 1.0 },
]
"""
    with pytest.raises(MachineError, match=r"contexts form a cycle \(a -> b -> a\)"):
        parse_machine(text)


def test_reliabilities_per_context_must_match_the_values() -> None:
    with pytest.raises(MachineError, match=r"needs one entry per context value.*missing after-b"):
        parse_machine(TOY.replace("after-a = [0.95], after-b = [0.30]", "after-a = [0.95]"))
    with pytest.raises(MachineError, match=r"unknown after-c"):
        parse_machine(TOY.replace("after-b = [0.30] }", "after-b = [0.30], after-c = [0.1] }"))
    with pytest.raises(MachineError, match=r"\[events.g.algorithms.G1.reliability.after-a\]"):
        parse_machine(TOY.replace("after-a = [0.95]", "after-a = [1.5]"))
    no_context = TOY.replace(
        '[events.g.context]\nvalues = { after-a = ["a"], after-b = ["b"] }\n', ""
    )
    with pytest.raises(MachineError, match=r"needs a \[context\] on the event"):
        parse_machine(no_context)


def test_the_optimum_scores_each_occurrence_in_its_own_context() -> None:
    machine = parse_machine(TOY)
    designs = enumerate_designs(machine, 0)
    by_label = {d.label: d.objective for d in designs}
    # after a: G1 0.95 -> J = 0.05 + 0.2; after b: G2 0.60 -> J = 0.40.
    assert by_label == pytest.approx(
        {"a g(G1)": 0.25, "a g(G2)": 1.0, "b g(G1)": 0.7, "b g(G2)": 0.4}
    )
    assert optimal_design(machine, 0).label == "a g(G1)"


def test_the_drake_table_optimum_equals_a_brute_force_enumeration() -> None:
    machine = load_machine("grab-strut-drake-table")
    for state in (0, 1):
        reliability = conditional_reliabilities(machine, state)
        best = math.inf
        for task in machine.grammar.tasks():
            distinct = list(dict.fromkeys(task.events))
            options = [[a.name for a in machine.event(e).algorithms] for e in distinct]
            for combination in itertools.product(*options):
                chosen = dict(zip(distinct, combination, strict=True))
                algorithms = [chosen[e] for e in task.events]
                source = chosen.get("e3", "prior")
                r = 1.0
                c = 0.0
                for e, a in zip(task.events, algorithms, strict=True):
                    context = source if e in ("e2", "e5") else ""
                    r *= reliability[(e, a, context)]
                    c += machine.event(e).algorithms[machine.event(e).algorithm_index(a)].cost
                best = min(best, 1.0 - r + machine.rho * c)
        assert optimal_design(machine, state).objective == pytest.approx(best, abs=1e-12)


def test_the_hierarchy_keys_automata_by_event_task_or_context() -> None:
    machine = load_machine("grab-strut-drake-table")
    labels = {
        keying: [a.label for a in Hierarchy(machine, keying).automata]
        for keying in ("event", "task", "context")
    }
    assert labels["event"] == ["e0", "e1", "e2", "e3", "e4", "e5"]
    assert labels["context"] == [
        "e0", "e1", "e2 [prior]", "e2 [stereo]", "e3", "e4", "e5 [prior]", "e5 [stereo]"
    ]  # fmt: skip
    assert len(labels["task"]) == 16
    h = Hierarchy(machine, "context")
    stereo_task = 0
    assert h.source_position[stereo_task, 3] == 0  # e2's context comes from e3 at position 0
    grasp = h.automaton_of[stereo_task, 3]
    assert {h.automata[k].label for k in grasp[:2]} == {"e2 [stereo]"}
    assert list(h.context_of[stereo_task, 3, :2]) == [1, 2]  # M0, M1
    truth = h.truth(conditional_reliabilities(machine, 0))
    tasks = np.array([stereo_task])
    slots = np.array([[1], [0], [1], [3], [0], [1]])  # e3(M1) e4 e1(PI) e2(MSD4) e4 e1(PI)
    reliability, cost = h.true_cost(truth, tasks, slots)
    assert reliability[0] == pytest.approx(0.93 * 0.94)
    assert cost[0] == pytest.approx(1.0 - 0.93 * 0.94 + 0.5 * 0.9)


def test_the_context_arrays_give_each_occurrence_the_value_of_its_last_source() -> None:
    both = '{ lhs = "S", rhs = ["a", "b", "X"], p = 0.25 }'
    toy = TOY.replace(
        '{ lhs = "S", rhs = ["a", "X"], p = 0.5 },',
        '{ lhs = "S", rhs = ["a", "X"], p = 0.25 },\n  ' + both + ",",
    )
    for machine in (parse_machine(toy), load_machine("grab-strut-drake-table")):
        sources = machine.occurrence_sources
        row, values = machine.context_lookup
        events = machine.task_table.events
        for d, task in enumerate(machine.grammar.tasks()):
            options = [[a.name for a in machine.event(e).algorithms] for e in task.events]
            for algorithms in itertools.islice(itertools.product(*options), 50):
                expected = machine.occurrence_contexts(task, algorithms)
                for position, event_id in enumerate(task.events):
                    event = machine.event(event_id)
                    source = sources[d, position]
                    source_event = events[d, source] if source >= 0 else -1
                    slot = (
                        machine.events[source_event].algorithm_index(algorithms[source])
                        if source >= 0
                        else 0
                    )
                    found = values[row[events[d, position]], source_event, slot]
                    assert event.context_values[found] == expected[position]


def test_a_long_task_with_a_context_loads_and_learns_without_hanging(
    tmp_path: Path, capsys
) -> None:
    path = tmp_path / "long.toml"
    path.write_text(long_task(20_000))
    with deadline(60):  # quadratic: minutes; cubic: hours
        code, stdout, stderr = run(learn(path, tmp_path / "out"), capsys)
    assert code == 0, stderr
    assert "learned  J=" in stdout

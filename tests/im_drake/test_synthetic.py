"""The generated machine files of hostile size (im_drake.synthetic): each loads, and has the shape
its docstring states, which the size limits' tests and ``benchmarks/bench_size.py`` rely on (a
generator that drifted would leave them testing another size)."""

from __future__ import annotations

import pytest

from im_drake.hierarchy import Hierarchy
from im_drake.machine_file import parse_machine
from im_drake.synthetic import chain_of_choices, deep_chain, long_task, sensed_chain, wide_task


@pytest.mark.parametrize(
    "text",
    [chain_of_choices(3), wide_task(3, 2), deep_chain(3), long_task(3), sensed_chain(2)],
    ids=["chain_of_choices", "wide_task", "deep_chain", "long_task", "sensed_chain"],
)
def test_every_generated_machine_has_one_environment_state_and_every_reliability(
    text: str,
) -> None:
    machine = parse_machine(text)
    assert len(machine.states) == 1
    assert machine.has_reliabilities


def test_a_chain_of_choices_has_two_to_the_levels_tasks_of_levels_events() -> None:
    machine = parse_machine(chain_of_choices(4))
    tasks = machine.grammar.tasks()
    assert len(tasks) == 2**4
    assert {task.events for task in tasks} == {
        tuple(f"{choice}{i}" for i, choice in enumerate(word))
        for word in ("".join("ab"[(n >> k) & 1] for k in range(4)) for n in range(16))
    }
    a0, b0 = machine.event("a0").algorithms[0], machine.event("b0").algorithms[0]
    assert a0.reliability[0] > b0.reliability[0] and a0.cost > b0.cost


def test_a_wide_task_is_one_task_of_events_times_algorithms() -> None:
    machine = parse_machine(wide_task(7, 5))
    (task,) = machine.grammar.tasks()
    assert task.events == tuple(f"e{i}" for i in range(7))
    assert all(len(machine.event(f"e{i}").algorithms) == 5 for i in range(7))
    reliabilities = [a.reliability[0] for a in machine.event("e0").algorithms]
    assert len(set(reliabilities)) == 5  # every algorithm is another trade-off


def test_a_deep_chain_is_one_task_of_levels_plus_one_occurrences() -> None:
    machine = parse_machine(deep_chain(30))
    (task,) = machine.grammar.tasks()
    assert task.events == ("e1",) * 31
    assert len(machine.grammar.productions) == 31
    assert [a.name for a in machine.event("e1").algorithms] == ["A", "B"]


@pytest.mark.parametrize("context", [True, False])
def test_a_long_task_opens_with_s_and_its_e1_look_back_to_s_with_a_context(context: bool) -> None:
    machine = parse_machine(long_task(9, context=context))
    (task,) = machine.grammar.tasks()
    assert task.events == ("s",) + ("e1",) * 8
    assert machine.has_contexts is context
    if context:
        e1 = machine.event("e1")
        assert e1.context.sources == ("s",)
        assert machine.occurrence_contexts(task, ["B"] + ["A"] * 8) == ("",) + ("after-B",) * 8


def test_a_long_task_needs_two_events() -> None:
    with pytest.raises(ValueError, match="at least 2 events"):
        long_task(1)


@pytest.mark.parametrize("context", [True, False])
def test_a_sensed_chain_s_decides_in_every_task_exactly_with_a_context(context: bool) -> None:
    machine = parse_machine(sensed_chain(3, context=context))
    tasks = machine.grammar.tasks()
    assert len(tasks) == 2**3
    assert all(task.events[0] == "s" and task.events[-1] == "f" for task in tasks)
    assert all(len(task.events) == 3 + 2 for task in tasks)
    decides = Hierarchy(machine, "value").decides
    assert bool(decides.any()) is context

"""The machine model (im_drake.machine): the one state parser (names first, then ASCII indices), a
state index bounded and whole, the occurrences' context values found in one walk of a task (the
source that ran last deciding), unknown events and algorithms refused naming the known ones, and
the task table padded with -1."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from im_drake.machine import (
    Algorithm,
    ContextWalk,
    Event,
    Grammar,
    Machine,
    MachineError,
    parse_state,
)
from im_drake.machine_file import parse_machine
from im_drake.synthetic import long_task
from tests.im_drake.commands import learn, machine_text, run

TOY = (Path(__file__).parent / "data" / "toy-context.toml").read_text()
"""g's context: after-a when source a (algorithm A) ran last, after-b when b (algorithm B) did."""


@pytest.mark.parametrize("state", [2, -1, 5, True, 1.0, "2"])
def test_the_state_index_is_bounded_and_whole(state: object) -> None:
    machine = parse_machine(machine_text())
    assert [machine.state_index(s) for s in (0, 1, "on", "off")] == [0, 1, 0, 1]
    with pytest.raises(MachineError, match=r"unknown environment state .* \(known: 0 \(on\)"):
        machine.state_index(state)  # type: ignore[arg-type]


def test_a_state_named_like_an_index_is_picked_by_name(tmp_path: Path, capsys) -> None:
    path = tmp_path / "m.toml"
    path.write_text(machine_text(states='["1", "0"]'))
    for state, expected in (("1", "1"), ("0", "0")):
        out = tmp_path / f"out{state}"
        code, _, stderr = run(learn(path, out, "--state", state, "--observed"), capsys)
        assert code == 0, stderr
        summary = json.loads((out / "summary.json").read_text())
        assert [phase["state"] for phase in summary["phases"]] == [expected]
    out = tmp_path / "index"
    path.write_text(machine_text(states='["x", "y"]'))
    assert run(learn(path, out, "--state", "1", "--observed"), capsys)[0] == 0
    assert json.loads((out / "summary.json").read_text())["phases"][0]["state"] == "y"


class CountingList(list):
    """A list that counts the items read from it (by index, slice or iteration)."""

    reads = 0

    def __getitem__(self, index):
        item = super().__getitem__(index)
        CountingList.reads += len(item) if isinstance(index, slice) else 1
        return item

    def __iter__(self):
        for item in super().__iter__():
            CountingList.reads += 1
            yield item


def test_context_values_of_a_long_task_are_found_in_one_walk() -> None:
    """occurrence_contexts reads each algorithm of the task a bounded number of times: it never
    looks back along the task for each occurrence (linear, not quadratic, in its length)."""
    machine = parse_machine(long_task(3000))
    (task,) = machine.grammar.tasks()
    algorithms = CountingList(["B", *["A"] * 2999])
    CountingList.reads = 0
    contexts = machine.occurrence_contexts(task, algorithms)
    assert contexts == ("", *["after-B"] * 2999)
    assert CountingList.reads <= 2 * 3000
    # the last source to run decides: a value per occurrence, in a task with two sources
    two = parse_machine(long_task(5).replace('["s", ', '["s", "e1", "s", '))
    (task,) = two.grammar.tasks()
    assert two.occurrence_contexts(task, ["A", "B", "B", "A", "A", "A", "A"]) == (
        "", "after-A", "", *["after-B"] * 4)  # fmt: skip


def test_one_state_parser_reads_names_then_ascii_indices() -> None:
    states = ("on", "off", "7")
    assert [parse_state(states, text) for text in ("on", "1", "7", "0", "2")] == [0, 1, 2, 0, 2]
    for text in ("²", "١", "-1", "3", "", " 1", "1.0", "٣"):  # '²'.isdigit(), '١' a digit
        with pytest.raises(MachineError, match=r"unknown environment state .* \(known: 0 \(on\)"):
            parse_state(states, text)
    assert parse_state(("lights-on", "lights-off"), "off", {"off": 1}) == 1


def test_an_unknown_algorithm_is_refused_naming_the_known_ones() -> None:
    event = parse_machine(machine_text()).event("e1")
    assert [event.algorithm_index(name) for name in ("A", "B")] == [0, 1]
    with pytest.raises(MachineError) as refused:
        event.algorithm_index("C")
    assert str(refused.value) == "event 'e1' has no algorithm 'C' (known: A, B)"


def test_an_algorithm_without_reliabilities_has_none_in_every_state() -> None:
    given = parse_machine(machine_text()).event("e1").algorithms[0]
    assert [given.reliability_in("", s) for s in (0, 1)] == [0.9, 0.8]
    bare = parse_machine(machine_text().replace("reliability = [0.9, 0.8]\n", ""))
    algorithm = bare.event("e1").algorithms[0]
    assert algorithm.reliability is None and algorithm.conditional is None
    assert [algorithm.reliability_in("", s) for s in (0, 1)] == [None, None]


def test_the_task_table_pads_each_task_with_minus_one_to_the_longest() -> None:
    """Tasks of 1, 2 and 3 events (1, 2 and 3 productions): the rows past a task's end hold -1."""
    text = machine_text().replace(
        'productions = [{ lhs = "S", rhs = ["e1"], p = 1.0 }]',
        'productions = [{ lhs = "S", rhs = ["e1"], p = 0.5 }, { lhs = "S", rhs = ["e1", "T"], '
        'p = 0.5 }, { lhs = "T", rhs = ["e1"], p = 0.5 }, { lhs = "T", rhs = ["e1", "U"], '
        'p = 0.5 }, { lhs = "U", rhs = ["e1"], p = 1.0 }]',
    )
    table = parse_machine(text).task_table
    assert table.lengths.tolist() == [1, 2, 3]
    assert table.events.tolist() == [[0, -1, -1], [0, 0, -1], [0, 0, 0]]
    assert table.productions.tolist() == [[0, -1, -1], [1, 2, -1], [1, 3, 4]]
    # a grammar without a task (built in Python; a machine file always has one): no column at all
    event = Event("e1", "move", (Algorithm("A", 0.1),))
    empty = Machine("none", 1.0, ("on",), (event,), Grammar("S", ())).task_table
    assert empty.events.shape == empty.productions.shape == (0, 0)


def test_an_unknown_event_is_refused_naming_the_known_ones() -> None:
    machine = parse_machine(machine_text())
    assert machine.event("e1").id == "e1"
    with pytest.raises(MachineError) as refused:
        machine.event("e9")
    assert str(refused.value) == "unknown event 'e9' (known: e1)"


def test_the_source_that_ran_last_decides_whatever_its_algorithm_is_named() -> None:
    """In ``a b a g`` a ran last: its value, though b's algorithm name sorts after a's."""
    machine = parse_machine(
        TOY.replace('rhs = ["a", "X"], p = 0.5', 'rhs = ["a", "b", "a", "X"], p = 0.5')
    )
    task = next(t for t in machine.grammar.tasks() if t.events == ("a", "b", "a", "g"))
    assert machine.occurrence_contexts(task, ("A", "B", "A", "G1")) == ("", "", "", "after-a")


def test_a_walk_refuses_an_occurrence_before_any_source_without_a_default() -> None:
    """A machine file cannot give such an occurrence (it is refused at load); a walk driven by
    hand can, and is told so."""
    walk = ContextWalk(parse_machine(TOY))
    assert walk.value("a") == ""
    with pytest.raises(MachineError) as refused:
        walk.value("g")
    assert str(refused.value) == "an occurrence without context value"
    walk.ran("b", "B")
    assert walk.value("g") == "after-b"

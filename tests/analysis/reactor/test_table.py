"""The reactor's table twin (analysis.reactor.table): the shipped machine carrying the measured
reliabilities (three decimals, per context value and state; 1 for the sensing events), read back by
the machine loader, and written only when every case was measured."""

from __future__ import annotations

import pytest

from analysis.monte_carlo import Proportion
from analysis.reactor.measure import reliability_table
from analysis.reactor.table import table_machine_text, write_table_machine
from im_drake.machine_file import load_machine
from systems.reactor.primitive_specs import SPEC_OF, STATE_NAMES
from systems.reactor.primitives import all_cases

pytestmark = pytest.mark.drake


def test_the_table_twin_carries_the_measured_reliabilities(tmp_path) -> None:
    measured = {}
    for index, case in enumerate(all_cases()):
        key = (case.event, case.algorithm, STATE_NAMES[case.state], case.condition)
        measured[key] = Proportion(index % 5, 4)
    machine = load_machine("reactor-drake")
    text = table_machine_text(measured, 4, 7)
    assert "4 episodes per case" in text and "seed 7" in text
    path = tmp_path / "twin.toml"
    path.write_text(text)
    twin = load_machine(path)
    regulate = twin.event("regulate").algorithms[0]
    index = [
        c
        for c in all_cases()
        if (c.event, c.algorithm, c.state, c.condition) == ("regulate", regulate.name, 1, "KF")
    ]
    assert index
    table = reliability_table({k: p.estimate for k, p in measured.items()}, machine)
    assert table[("sense", "TC", 0, "")] == 1.0
    assert len(table) == len(measured) + 6


def _sevenths() -> dict:
    """A measured proportion per case, k/7 for k = 0..7 in turn: three decimals round them, and
    the two states of a case differ."""
    return {
        (case.event, case.algorithm, STATE_NAMES[case.state], case.condition): Proportion(
            index % 8, 7
        )
        for index, case in enumerate(all_cases())
    }


def test_the_twin_is_the_machine_with_each_measured_reliability_to_three_decimals(
    tmp_path,
) -> None:
    measured = _sevenths()
    path = tmp_path / "twin.toml"
    path.write_text(table_machine_text(measured, 7, 3))
    twin, source = load_machine(path), load_machine("reactor-drake")
    assert twin.name == "reactor-drake-table"
    assert [e.id for e in twin.events] == [e.id for e in source.events]
    checked = 0
    for event, original in zip(twin.events, source.events, strict=True):
        assert [(a.name, a.cost) for a in event.algorithms] == [
            (a.name, a.cost) for a in original.algorithms
        ]
        condition = SPEC_OF[event.id].condition
        for algorithm in event.algorithms:
            if condition is None:  # a sensing event: no spec of its own
                assert algorithm.reliability == (1.0, 1.0)
                continue
            for value in condition.names:
                for state, name in enumerate(STATE_NAMES):
                    expected = round(measured[(event.id, algorithm.name, name, value)].estimate, 3)
                    assert algorithm.reliability_in(value, state) == expected
                    checked += 1
    assert checked == len(measured)
    comments = [line for line in path.read_text().splitlines() if line.startswith("#")]
    assert len(comments) == 5 and "7 episodes per case" in comments[2] and "seed 3" in comments[3]


def test_the_twin_is_written_only_when_every_case_was_measured(tmp_path) -> None:
    measured = _sevenths()
    path = tmp_path / "twin.toml"
    write_table_machine(path, measured, 7, 3)
    assert load_machine(path).name == "reactor-drake-table"
    del measured[next(iter(measured))]
    other = tmp_path / "other.toml"
    with pytest.raises(KeyError):
        write_table_machine(other, measured, 7, 3)
    assert not other.exists()

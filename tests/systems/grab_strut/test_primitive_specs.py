"""Grab-Strut's primitive specs (systems.grab_strut.primitive_specs): each primitive declared once,
the specs against the shipped machine files, the tables derived from them (and nowhere declared
again), where the lights enter, the lights encoding."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from im_drake.machine_file import load_machine
from systems.grab_strut import environment, primitive_specs, primitives, replay
from systems.grab_strut.primitive_specs import (
    ERROR_UNITS,
    GRASP_EVENTS,
    LIGHTS_NAMES,
    LIGHTS_OFF,
    LIGHTS_ON,
    LIGHTS_STATES,
    POSE_SOURCE,
    POSE_SOURCES,
    PRIMITIVES,
    SPEC_OF,
    SPECS,
    STATE_NAMES,
)
from systems.grab_strut.primitives import PrimitiveCase, all_cases

pytestmark = pytest.mark.drake

ROOT = Path(__file__).resolve().parents[3]
SPECS_FILE = ROOT / "systems" / "grab_strut" / "primitive_specs.py"
DRAKE_MACHINE = load_machine("grab-strut-drake")
DERIVED = {
    "PRIMITIVES": PRIMITIVES,
    "ERROR_UNITS": ERROR_UNITS,
    "POSE_SOURCES": POSE_SOURCES,
    "GRASP_EVENTS": GRASP_EVENTS,
    "STATE_NAMES": STATE_NAMES,
    "LIGHTS_STATES": LIGHTS_STATES,
    "LIGHTS_NAMES": LIGHTS_NAMES,
    "LIGHTS_ON": LIGHTS_ON,
    "LIGHTS_OFF": LIGHTS_OFF,
}
"""The tables derived from the specs, by the name they had wherever they were declared."""


def _machine_algorithms(machine) -> dict[str, tuple[str, ...]]:
    return {event.id: tuple(a.name for a in event.algorithms) for event in machine.events}


def test_every_event_and_algorithm_of_the_drake_machine_has_exactly_one_spec() -> None:
    assert len(SPEC_OF) == len(SPECS)  # one spec per event
    assert _machine_algorithms(DRAKE_MACHINE) == dict(PRIMITIVES)
    assert list(DRAKE_MACHINE.states) == list(STATE_NAMES)


@pytest.mark.parametrize("name", ["grab-strut-drake-table", None])
def test_the_other_shipped_machines_run_on_the_specs(name) -> None:
    """The Monte Carlo table and the paper's machine: every (event, algorithm) has a spec."""
    machine = load_machine(name)
    for event, algorithms in _machine_algorithms(machine).items():
        assert set(algorithms) <= set(PRIMITIVES[event]), event
    assert list(machine.states) == list(STATE_NAMES)


def _declared_conditions(machine) -> dict[str, dict[str, list[tuple[str, str]]]]:
    """Each event's context values and the executions giving them (an event named alone: its
    only algorithm)."""
    return {
        event.id: {
            value: [
                (source, algorithm or machine.event(source).algorithms[0].name)
                for source, algorithm in executions
            ]
            for value, executions in event.context.values.items()
        }
        for event in machine.events
        if event.context is not None
    }


def test_the_drake_machines_contexts_are_the_specs_conditions() -> None:
    """The machine file keys a grasp by the execution that gave its pose: the spec's condition."""
    assert _declared_conditions(DRAKE_MACHINE) == {
        spec.event: {value: [execution] for value, execution in spec.condition.values}
        for spec in SPECS
        if spec.condition is not None
    }
    drake = _declared_conditions(DRAKE_MACHINE)
    for event, values in _declared_conditions(load_machine("grab-strut-drake-table")).items():
        assert values.items() <= drake[event].items(), event


def test_the_derived_tables_equal_the_specs() -> None:
    assert dict(PRIMITIVES) == {spec.event: spec.algorithms for spec in SPECS}
    assert dict(ERROR_UNITS) == {spec.event: spec.error_unit for spec in SPECS}
    assert ERROR_UNITS["e2"] == ERROR_UNITS["e5"] == "N" and ERROR_UNITS["e1"] == "m"
    assert POSE_SOURCES == POSE_SOURCE.names == ("prior", *PRIMITIVES["e3"])
    conditions = _declared_conditions(DRAKE_MACHINE)
    assert GRASP_EVENTS == tuple(conditions)
    assert all(tuple(values) == POSE_SOURCES for values in conditions.values())
    assert [spec.event for spec in SPECS] == sorted(PRIMITIVES)
    cases = all_cases()
    per_state = sum(
        len(event.algorithms) * len(event.context_values) for event in DRAKE_MACHINE.events
    )
    assert len(cases) == len(set(cases)) == len(STATE_NAMES) * per_state
    assert {(c.event, c.algorithm, c.pose_source) for c in cases} == {
        (event.id, algorithm.name, value)
        for event in DRAKE_MACHINE.events
        for algorithm in event.algorithms
        for value in event.context_values
    }


def test_the_modules_use_the_specs_tables_themselves() -> None:
    assert environment.PRIMITIVES is PRIMITIVES
    assert primitives.PRIMITIVES is PRIMITIVES
    assert environment.EpisodeContext is primitive_specs.EpisodeContext
    assert not hasattr(replay, "ERROR_UNITS")


def _module_level_names(path: Path) -> set[str]:
    names = set()
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        targets = node.targets if isinstance(node, ast.Assign) else []
        if isinstance(node, ast.AnnAssign):
            targets = [node.target]
        for target in targets:
            for part in ast.walk(target):
                if isinstance(part, ast.Name):
                    names.add(part.id)
    return names


def test_no_table_is_declared_twice() -> None:
    """Outside a case study's ``primitive_specs.py`` (Grab-Strut's
    ``systems/grab_strut/primitive_specs.py``, the reactor's ``systems/reactor/primitive_specs.py``:
    each declares its own tables once) no module (of systems, analysis, benchmarks, notebooks and
    their tests) assigns a derived table's name: they import it."""
    folders = ("systems", "analysis", "benchmarks", "notebooks", "tests/systems", "tests/analysis")
    paths = [path for folder in folders for path in sorted((ROOT / folder).rglob("*.py"))]
    assert SPECS_FILE in paths
    redeclared = {
        path.relative_to(ROOT).as_posix(): sorted(_module_level_names(path) & DERIVED.keys())
        for path in paths
        if path.name != "primitive_specs.py"
    }
    assert {path: names for path, names in redeclared.items() if names} == {}
    assert _module_level_names(SPECS_FILE) >= DERIVED.keys()


def test_the_lights_enter_stereo_and_what_follows_it() -> None:
    assert PrimitiveCase("e3", "M0", LIGHTS_ON).lights_matter
    assert PrimitiveCase("e2", "MSD1", LIGHTS_ON, "M0").lights_matter
    assert PrimitiveCase("e5", "PI", LIGHTS_OFF, "M1").lights_matter
    assert not PrimitiveCase("e2", "MSD1", LIGHTS_ON, "prior").lights_matter
    for event in ("e0", "e1", "e4"):
        case = PrimitiveCase(event, PRIMITIVES[event][0], LIGHTS_ON)
        assert not case.lights_matter


def test_the_lights_encoding() -> None:
    assert STATE_NAMES == ("lights-on", "lights-off")
    assert (LIGHTS_ON, LIGHTS_OFF) == LIGHTS_STATES == (0, 1)
    assert LIGHTS_NAMES == {"0": 0, "1": 1, "lights-on": 0, "lights-off": 1, "on": 0, "off": 1}

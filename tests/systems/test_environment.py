"""The shared Drake plugin (systems.environment): the registry of case studies is found on disk (a
third case study touches nothing shared), and the entry point is a typed EnvironmentPlugin."""

from __future__ import annotations

import pickle
import sys
import textwrap

import pytest

import systems
from im_drake.environment import EnvironmentPlugin
from im_drake.machine import MachineError
from im_drake.machine_file import load_machine, parse_machine
from systems import environment
from systems.environment import (
    case_studies,
    case_study_of,
    load_any_scenario,
    make_drake_environment,
)
from systems.reactor.environment import ReactorEnvironment
from systems.reactor.scenario import ReactorScenario

pytestmark = pytest.mark.drake

THIRD = """
from systems.case_study import CaseStudy


class ThirdEnvironment:
    def __init__(self, machine, scenario=None):
        self.machine, self.scenario = machine, scenario


class ThirdScenario:
    pass


CASE_STUDY = CaseStudy(
    name="third",
    package="third_study",
    primitives={"t1": ("A", "B")},
    environment=ThirdEnvironment,
    scenario=ThirdScenario,
    load_scenario=lambda path: ThirdScenario(),
    default_machine="third",
)
"""

MACHINE = """
[machine]
name = "third"
rho = 0.1
states = ["s"]
[events.t1.algorithms.A]
cost = 0.1
[events.t1.algorithms.B]
cost = 0.2
[grammar]
start = "S"
productions = [{ lhs = "S", rhs = ["t1"], p = 1.0 }]
"""


def test_the_shipped_case_studies_are_found_with_their_folders() -> None:
    studies = {study.name: study for study in case_studies()}
    assert {name: study.package for name, study in studies.items()} == {
        "Grab-Strut": "grab_strut",
        "reactor": "reactor",
    }
    for study in studies.values():
        assert case_study_of(load_machine(study.default_machine)) is study


def test_a_third_case_study_is_found_without_an_edit_to_shared_code(tmp_path, monkeypatch):
    """A folder of the case-study shape beside the others (here on systems' search path) is a
    case study: the plugin picks its environment by the machine's events."""
    package = tmp_path / "third_study"
    package.mkdir()
    (package / "__init__.py").write_text('"""A third case study."""\n')
    (package / "case_study.py").write_text(textwrap.dedent(THIRD))
    monkeypatch.setattr(systems, "__path__", [*systems.__path__, str(tmp_path)])
    environment.case_studies.cache_clear()
    try:
        assert [study.name for study in case_studies()] == ["Grab-Strut", "reactor", "third"]
        machine = parse_machine(MACHINE)
        assert case_study_of(machine).name == "third"
        assert type(make_drake_environment(machine)).__name__ == "ThirdEnvironment"
    finally:
        environment.case_studies.cache_clear()
        for name in [n for n in sys.modules if n.startswith("systems.third_study")]:
            del sys.modules[name]


def test_the_entry_point_is_a_typed_plugin_that_workers_can_receive(tmp_path) -> None:
    plugin = make_drake_environment
    assert isinstance(plugin, EnvironmentPlugin) and plugin.name == "drake"
    file = tmp_path / "reactor.toml"
    file.write_text("[regulate]\ntolerance = 1.5\n")
    bound = plugin.with_scenario(file)
    assert bound.scenario.regulate.tolerance == 1.5 and plugin.scenario is None
    # Worker processes receive the factory pickled, its scenario with it.
    again = pickle.loads(pickle.dumps(bound))
    assert again.scenario == bound.scenario and again.make is plugin.make
    reactor = again(load_machine("reactor-drake"))
    assert reactor.scenario.regulate.tolerance == 1.5


def test_a_plugin_without_a_scenario_reader_refuses_a_scenario(tmp_path) -> None:
    plugin = EnvironmentPlugin("plain", lambda machine, scenario: None)
    with pytest.raises(ValueError, match="the plain environment takes no scenario"):
        plugin.with_scenario(tmp_path / "any.toml")


def test_the_environment_plugin_picks_the_station_by_the_machine(tmp_path) -> None:
    reactor, grab = load_machine("reactor-drake"), load_machine("grab-strut-drake")
    assert case_study_of(reactor).name == "reactor"
    assert case_study_of(grab).name == "Grab-Strut"
    assert isinstance(make_drake_environment(reactor), ReactorEnvironment)
    scenario = tmp_path / "reactor.toml"
    scenario.write_text("[regulate]\ntolerance = 1.0\n")
    loaded = load_any_scenario(scenario)
    assert isinstance(loaded, ReactorScenario) and loaded.regulate.tolerance == 1.0
    with pytest.raises(MachineError, match="is a Grab-Strut machine"):
        make_drake_environment(grab, loaded)

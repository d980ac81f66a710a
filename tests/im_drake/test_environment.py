"""Environments (im_drake.environment): the table environment's Bernoulli draws at the machine
file's reliabilities, a fault inside a primitive as that primitive's failure, the name a factory
goes by in results, and the plugin's scenario."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from im_drake.environment import (
    EnvironmentPlugin,
    Outcome,
    TableEnvironment,
    environment_name,
    execute_safely,
)
from im_drake.machine_file import load_machine

MACHINE = load_machine()
DRAWS = 4000


@pytest.mark.parametrize("state", [0, 1])
@pytest.mark.parametrize(("event", "algorithm"), [("e3", "M0"), ("e3", "M1"), ("e2", "MSD4")])
def test_the_table_environment_succeeds_at_the_machine_files_reliability(
    state: int, event: str, algorithm: str
) -> None:
    """The fraction of successes in 4000 draws is within 4.5 binomial standard errors of the
    reliability the machine file gives the algorithm in that state."""
    environment = TableEnvironment(MACHINE)
    (task, *_) = MACHINE.grammar.tasks()
    context = environment.start_episode(state, task, np.random.default_rng(state))
    successes = sum(
        environment.execute(state, event, algorithm, context).success for _ in range(DRAWS)
    )
    spec = MACHINE.event(event).algorithms[MACHINE.event(event).algorithm_index(algorithm)]
    reliability = spec.reliability[state]
    tolerance = 4.5 * np.sqrt(reliability * (1 - reliability) / DRAWS)
    assert abs(successes / DRAWS - reliability) <= tolerance


def test_the_table_environments_draws_come_from_the_episodes_generator() -> None:
    environment = TableEnvironment(MACHINE)
    (task, *_) = MACHINE.grammar.tasks()

    def draws(seed: int) -> list[bool]:
        context = environment.start_episode(0, task, np.random.default_rng(seed))
        return [environment.execute(0, "e3", "M1", context).success for _ in range(200)]

    assert draws(1) == draws(1) and draws(1) != draws(2)


class Raising:
    """An environment whose every primitive raises, as a solver failure does."""

    def start_episode(self, state, task, rng):
        return None

    def execute(self, state, event, algorithm, context):
        raise RuntimeError(f"{algorithm}: solver failed")


def test_an_exception_inside_a_primitive_is_its_failure_with_the_fault_named() -> None:
    outcome = execute_safely(Raising(), 0, "e1", "PD", None)
    assert outcome == Outcome(success=False, fault="RuntimeError: PD: solver failed")


def test_an_outcome_without_an_exception_is_passed_on_as_it_is() -> None:
    reported = Outcome(success=False, error=0.02, fault="NaN in the grasp force")

    class Reporting(Raising):
        def execute(self, state, event, algorithm, context):
            return reported

    assert execute_safely(Reporting(), 0, "e2", "MSD1", None) is reported


def make_table(machine, scenario):
    return TableEnvironment(machine)


def test_a_factory_goes_by_its_plugin_name_or_its_function_name() -> None:
    assert environment_name(None) == "table"
    assert environment_name(EnvironmentPlugin("drake", make_table)) == "drake"
    assert environment_name(make_table) == "make_table"
    assert environment_name(TableEnvironment) == "TableEnvironment"
    assert environment_name(object()) == "environment"


def test_the_plugin_makes_its_environment_with_its_scenario_unless_given_one(
    tmp_path: Path,
) -> None:
    made = []
    plugin = EnvironmentPlugin(
        "recorded",
        lambda machine, scenario: made.append((machine, scenario)) or TableEnvironment(machine),
        load_scenario=lambda path: {"file": path.name},
        scenario="default",
    )
    assert isinstance(plugin(MACHINE), TableEnvironment)
    bound = plugin.with_scenario(tmp_path / "stiff.toml")
    bound(MACHINE)
    bound(MACHINE, scenario="given")
    assert [scenario for _, scenario in made] == ["default", {"file": "stiff.toml"}, "given"]
    assert plugin.scenario == "default" and dataclasses.replace(bound, scenario=None) != bound


def test_a_plugin_without_a_scenario_reader_refuses_a_scenario_naming_itself(
    tmp_path: Path,
) -> None:
    plugin = EnvironmentPlugin("table-like", make_table)
    with pytest.raises(ValueError, match="--scenario: the table-like environment takes no"):
        plugin.with_scenario(tmp_path / "any.toml")

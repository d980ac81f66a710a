"""What every case study shares (systems.case_study): the check of a machine against the case
study's primitives and states, and the Monte Carlo trial of one primitive after its set-up."""

from __future__ import annotations

import numpy as np
import pytest

from im_drake.environment import Outcome
from im_drake.machine import Machine, MachineError
from im_drake.machine_file import parse_machine
from systems.case_study import NO_TASK, check_machine, run_trial

SIMULATED = {"t1": ("A", "B"), "t2": ("C",)}
"""The primitives of a small case study: two events, three algorithms."""
TOY_STATES = ("calm", "windy")


def machine(events: dict[str, tuple[str, ...]], states: tuple[str, ...] = TOY_STATES) -> Machine:
    """A machine with ``events`` (event -> its algorithms) run in sequence, in ``states``."""
    lines = ["[machine]", 'name = "small"', "rho = 0.1", f"states = {list(states)!r}"]
    for event, algorithms in events.items():
        for algorithm in algorithms:
            lines += [f"[events.{event}.algorithms.{algorithm}]", "cost = 0.1"]
    rhs = ", ".join(f'"{event}"' for event in events)
    lines += [
        "[grammar]",
        'start = "S"',
        f'productions = [{{ lhs = "S", rhs = [{rhs}], p = 1.0 }}]',
    ]
    return parse_machine("\n".join(lines).replace("'", '"'))


def test_a_machine_of_the_case_study_s_primitives_and_states_passes() -> None:
    check_machine(machine(SIMULATED), SIMULATED, TOY_STATES, "toy")
    check_machine(machine({"t1": ("B",)}), SIMULATED, TOY_STATES, "toy")  # a subset is fine


def test_an_event_without_a_primitive_is_refused_naming_the_simulated_events() -> None:
    with pytest.raises(MachineError) as raised:
        check_machine(machine({"t1": ("A",), "t9": ("A",)}), SIMULATED, TOY_STATES, "toy")
    assert str(raised.value) == (
        "event 't9' has no toy primitive; the toy environment simulates t1, t2"
    )


def test_an_algorithm_without_a_primitive_is_refused_naming_the_event_s_algorithms() -> None:
    with pytest.raises(MachineError) as raised:
        check_machine(machine({"t1": ("A", "Z")}), SIMULATED, TOY_STATES, "toy")
    assert str(raised.value) == "[events.t1.algorithms.Z] has no toy primitive; t1 has A, B"
    with pytest.raises(MachineError, match=r"\[events.t2.algorithms.A\] has no toy primitive"):
        check_machine(machine({"t2": ("A",)}), SIMULATED, TOY_STATES, "toy")  # another event's


@pytest.mark.parametrize("states", [("calm",), ("calm", "windy", "stormy")])
def test_a_machine_with_another_number_of_states_is_refused(states: tuple[str, ...]) -> None:
    with pytest.raises(MachineError) as raised:
        check_machine(machine(SIMULATED, states), SIMULATED, TOY_STATES, "toy")
    assert str(raised.value) == (
        f"the toy environment has 2 states (calm, windy); the machine 'small' has {len(states)}"
    )


class Scripted:
    """An environment whose outcomes are given per (event, algorithm); it records its calls."""

    def __init__(self, outcomes: dict[tuple[str, str], Outcome]) -> None:
        self.outcomes = outcomes
        self.calls: list[tuple] = []

    def start_episode(self, state: int, task, rng: np.random.Generator) -> dict:
        self.calls.append(("start", state, task))
        return {"episode": len(self.calls)}

    def execute(self, state: int, event: str, algorithm: str, context: object) -> Outcome:
        self.calls.append((event, algorithm, state, context))
        return self.outcomes[(event, algorithm)]


def test_a_trial_runs_its_set_up_then_the_primitive_in_one_episode() -> None:
    measured = Outcome(success=True, error=0.25)
    environment = Scripted(
        {("t1", "A"): Outcome(True), ("t1", "B"): Outcome(False), ("t2", "C"): measured}
    )
    outcome = run_trial(
        environment, 1, [("t1", "A"), ("t1", "B")], ("t2", "C"), np.random.default_rng(0)
    )
    assert outcome is measured
    context = {"episode": 1}
    assert environment.calls == [
        ("start", 1, NO_TASK),
        ("t1", "A", 1, context),
        ("t1", "B", 1, context),  # a set-up step that fails without a fault: the trial goes on
        ("t2", "C", 1, context),
    ]


def test_a_set_up_step_that_faults_is_the_primitive_s_failure() -> None:
    environment = Scripted(
        {("t1", "A"): Outcome(False, fault="IK failed"), ("t2", "C"): Outcome(True)}
    )
    outcome = run_trial(environment, 0, [("t1", "A")], ("t2", "C"), np.random.default_rng(0))
    assert outcome == Outcome(success=False, fault="set-up: IK failed")
    assert [call[0] for call in environment.calls] == ["start", "t1"]  # t2 never ran

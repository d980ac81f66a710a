"""The Drake package's commands (systems.cli): the lights state read from ``--state`` with its
short names and a one-line refusal, and the replay's printed lines."""

from __future__ import annotations

import pytest

from im_drake.environment import Outcome
from im_drake.machine import MachineError
from systems.cli import lights_state, print_replay
from systems.grab_strut.replay import ReplayEvent

pytestmark = pytest.mark.drake


@pytest.mark.parametrize(
    ("text", "state"),
    [("0", 0), ("1", 1), ("lights-on", 0), ("lights-off", 1), ("on", 0), ("off", 1)],
)
def test_a_lights_state_is_an_index_a_name_or_a_short_name(text: str, state: int) -> None:
    assert lights_state(text) == state


@pytest.mark.parametrize("text", ["2", "dusk", "", "Lights-On"])
def test_an_unknown_lights_state_is_refused_naming_the_known_ones(text: str) -> None:
    with pytest.raises(MachineError) as raised:
        lights_state(text)
    assert str(raised.value) == (
        f"--state: unknown lights state {text!r} (0, 1, lights-on, lights-off)"
    )


def test_each_replayed_event_is_one_line_with_its_error_s_unit_and_verdict(capsys) -> None:
    print_replay(
        [
            ReplayEvent("e3", "M0", Outcome(True, error=0.123456), 0.0, 0.0),
            ReplayEvent("e2", "MSD4", Outcome(False, error=0.75), 2.5, 2.3),
            ReplayEvent("e4", "Paul", Outcome(False, fault="IK: unreachable"), 4.8, 0.0),
        ]
    )
    assert capsys.readouterr().out.splitlines() == [
        "  e3 M0          t =  0.000 s + 0.000 s  error 0.123 (normalised) success",
        "  e2 MSD4        t =  2.500 s + 2.300 s  error 0.75 N             failure",
        "  e4 Paul        t =  4.800 s + 0.000 s  error -                  failure IK: unreachable",
    ]

"""Reading a learned machine (im_drake.learned.read_learned, on the Drake machine): the keyings
off summary.json's labels, what is wrong with a summary, the most probable design through each
occurrence's automaton."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, settings

from analysis.model_checking import Learned, most_probable_design, read_learned, verify_learned
from im_drake.machine import Machine
from systems.grab_strut.primitive_specs import LIGHTS_OFF, LIGHTS_ON
from tests.analysis.learned_machines import context_learned, mixed_learned, task_learned
from tests.summaries import summary_of

pytestmark = pytest.mark.drake

RANDOM = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ---------------------------------------------------------------------------------------------
# Reading a learn output's summary.json


def test_read_learned_takes_each_keying_off_the_labels(
    drake_table: Machine, tmp_path: Path
) -> None:
    on = context_learned([0.7, 0.1, 0.1, 0.1], [0.05, 0.05, 0.2, 0.7])
    off = context_learned([0.25, 0.25, 0.25, 0.25], [0.1, 0.2, 0.3, 0.4])
    with_singletons = {
        **on.algorithms,
        ("e0", "", "rough-prior"): 1.0,
        ("e4", "", "Paul"): 1.0,
        ("e5", "prior", "PI"): 1.0,
        ("e5", "stereo", "PI"): 1.0,
    }
    on = Learned(on.productions, with_singletons, "context")
    path = tmp_path / "summary.json"
    path.write_text(json.dumps(summary_of(drake_table, {"lights-on": on, "lights-off": off})))
    summary = json.loads(path.read_text())
    assert {row["decision"] for row in summary["final"]["lights-on"]} >= {"e2 [stereo]", "e1"}
    learned = read_learned(path, drake_table)
    assert learned[LIGHTS_ON].keying == "context" and learned[LIGHTS_OFF].keying == "context"
    assert dict(learned[LIGHTS_ON].algorithms) == with_singletons
    assert learned[LIGHTS_OFF].algorithms[("e2", "stereo", "MSD3")] == 0.3
    task = task_learned(drake_table)
    path.write_text(json.dumps(summary_of(drake_table, {"shared": task})))
    shared = read_learned(path, drake_table)
    assert shared[LIGHTS_ON] == shared[LIGHTS_OFF]
    assert shared[LIGHTS_ON].keying == "task"
    assert dict(shared[LIGHTS_ON].algorithms) == dict(task.algorithms)
    event = mixed_learned()
    path.write_text(json.dumps(summary_of(drake_table, {"shared": event})))
    assert read_learned(path, drake_table)[LIGHTS_ON].keying == "event"


def test_read_learned_reports_what_is_wrong(drake_table: Machine, tmp_path: Path) -> None:
    path = tmp_path / "summary.json"
    good = summary_of(drake_table, {"shared": mixed_learned()})

    def fails(document: Any, message: str) -> None:
        path.write_text(document if isinstance(document, str) else json.dumps(document))
        with pytest.raises(ValueError, match=message):
            read_learned(path, drake_table)

    fails("{not json", "not valid JSON")
    fails({"final": {}}, "not a learn output")
    fails({**good, "machine": {"name": "grab-strut"}}, "learned on machine 'grab-strut', not")
    fails({**good, "final": {"lights-on": good["final"]["shared"]}}, "no probabilities for state")
    rows = [dict(r) for r in good["final"]["shared"]]
    rows[-1]["decision"] = "e9"
    fails({**good, "final": {"shared": rows}}, r"decision\(s\) \['e9'\]")
    rows = [dict(r) for r in good["final"]["shared"]]
    rows[-1]["probability"] = "high"
    fails({**good, "final": {"shared": rows}}, "numeric 'probability'")
    rows = [r for r in good["final"]["shared"] if r["alternative"] != "MSD2"]
    fails({**good, "final": {"shared": rows}}, r"final.shared: automaton 'e2': no probability")
    with pytest.raises(ValueError, match="cannot read it"):
        read_learned(tmp_path / "absent.json", drake_table)


def test_most_probable_design_follows_the_automaton_of_each_context(drake_table: Machine) -> None:
    learned = context_learned([0.7, 0.1, 0.1, 0.1], [0.05, 0.05, 0.2, 0.7])
    prior_first = Learned(
        {**learned.productions, "S -> e0 A": 0.6, "S -> e3 A": 0.4}, learned.algorithms, "context"
    )
    assert most_probable_design(drake_table, LIGHTS_ON, learned).label == (
        "e3(M1) e4 e1(PI) e2(MSD4) e4 e1(PI)"
    )
    assert most_probable_design(drake_table, LIGHTS_ON, prior_first).label == (
        "e0 e4 e1(PI) e2(MSD1) e4 e1(PI)"
    )


def test_most_probable_design_reads_later_occurrences_with_their_own_algorithms() -> None:
    """A context whose source has other algorithms than the event read before it (found by
    hypothesis): the design walk pads later occurrences with their own events' algorithms."""
    from analysis.model_checking import Learned
    from im_drake.machine_file import parse_machine

    machine = parse_machine(
        """
[machine]
name = "padding"
rho = 0.0
states = ["s0"]
[events.e1.context]
values = { a = ["e2:M0"], none = [] }
[events.e1.algorithms.PI]
cost = 0.0
reliability = { a = [0.9], none = [0.5] }
[events.e2.algorithms.M0]
cost = 0.0
reliability = [0.8]
[grammar]
start = "N0"
productions = [
  { lhs = "N0", rhs = ["e1", "N1"], p = 1.0 },
  { lhs = "N1", rhs = ["e2", "e1"], p = 1.0 },
]
"""
    )
    learned = Learned(
        productions={"N0 -> e1 N1": 1.0, "N1 -> e2 e1": 1.0},
        algorithms={("e1", "a", "PI"): 1.0, ("e1", "none", "PI"): 1.0, ("e2", "", "M0"): 1.0},
        keying="context",
    )
    check = verify_learned(machine, 0, learned)
    assert check.most_probable.label == "e1 e2 e1"
    assert check.most_probable.reliability == pytest.approx(0.5 * 0.8 * 0.9)

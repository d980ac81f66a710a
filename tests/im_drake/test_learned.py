"""The learned machine (im_drake.learned): its most probable design against the optimum, the
probabilities of a converged machine, their validation, and reading them from a learn output's
summary.json."""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from im_drake.design import compare_with_optimum, enumerate_designs
from im_drake.hierarchy import Hierarchy
from im_drake.learned import Learned, automaton_labels, most_probable_design, read_learned
from im_drake.machine import Machine
from im_drake.machine_file import machine_from_dict
from tests.summaries import summary_of

LIGHTS_ON, LIGHTS_OFF = 0, 1


def _learned(stereo: float, msd4: float) -> Learned:
    rest = (1.0 - msd4) / 3
    return Learned.per_event(
        productions={
            "S -> e3 A": stereo,
            "S -> e0 A": 1 - stereo,
            "B -> e2 C": 0.8,
            "B -> e5 C": 0.2,
        },
        algorithms={
            ("e1", "PD"): 0.1,
            ("e1", "PI"): 0.9,
            ("e2", "MSD1"): rest,
            ("e2", "MSD2"): rest,
            ("e2", "MSD3"): rest,
            ("e2", "MSD4"): msd4,
            ("e3", "M0"): 0.7,
            ("e3", "M1"): 0.3,
        },
    )


def test_most_probable_design_and_comparison(grab_strut: Machine) -> None:
    converged = _learned(stereo=0.9, msd4=0.85)
    design = most_probable_design(grab_strut, LIGHTS_ON, converged)
    assert design.label == "e3(M0) e4 e1(PI) e2(MSD4) e4 e1(PI)"
    comparison = compare_with_optimum(grab_strut, LIGHTS_ON, design)
    assert comparison.is_optimal and comparison.is_the_optimum
    assert comparison.rank == 1 and comparison.regret == 0.0 and comparison.designs == 30

    # The same learned machine after the lights went off: the prior task is now better.
    stale = compare_with_optimum(grab_strut, LIGHTS_OFF, design)
    assert not stale.is_optimal
    assert stale.optimum.label == "e0 e4 e1(PI) e2(MSD1) e4 e1(PI)"
    assert stale.regret == pytest.approx(stale.learned.objective - stale.optimum.objective)
    assert stale.rank == 1 + sum(
        d.objective < stale.learned.objective - 1e-12
        for d in enumerate_designs(grab_strut, LIGHTS_OFF)
    )


def test_converged_probabilities_round_trip(grab_strut: Machine) -> None:
    for state in (LIGHTS_ON, LIGHTS_OFF):
        for design in enumerate_designs(grab_strut, state):
            learned = Learned.converged_on(grab_strut, design)
            assert most_probable_design(grab_strut, state, learned).choice == design.choice


def test_learned_probabilities_are_validated(grab_strut: Machine) -> None:
    good = _learned(0.5, 0.25)
    assert good.production_probabilities(grab_strut)[2] == 1.0  # A -> e4 e1 B, left out
    assert good.algorithm_probabilities(grab_strut)[("e4", "")] == (1.0,)
    typo = Learned({**good.productions, "S -> e3 B": 0.1}, good.algorithms)
    with pytest.raises(ValueError, match="unknown production"):
        typo.production_probabilities(grab_strut)
    short = Learned({"S -> e3 A": 0.5, "S -> e0 A": 0.4}, good.algorithms)
    with pytest.raises(ValueError, match="conflict set 'S'.*sum to"):
        short.production_probabilities(grab_strut)
    missing = Learned.per_event(good.productions, {("e1", "PD"): 1.0})
    with pytest.raises(
        ValueError, match=r"automaton 'e1': no probability for algorithm\(s\) \['PI'\]"
    ):
        missing.algorithm_probabilities(grab_strut)


def test_a_missing_first_alternative_or_a_wrong_lone_one_is_named(grab_strut: Machine) -> None:
    """The first production of a conflict set, or the first algorithm of an automaton, left out
    is named; the one production of a set (or algorithm of an event) given is checked."""
    good = _learned(0.5, 0.25)
    no_stereo = Learned({k: v for k, v in good.productions.items() if k != "S -> e3 A"}, {})
    with pytest.raises(
        ValueError, match=re.escape("conflict set 'S': no probability for ['S -> e3 A']")
    ):
        no_stereo.production_probabilities(grab_strut)
    lone = Learned({**good.productions, "A -> e4 e1 B": 0.5}, {})
    with pytest.raises(ValueError, match=r"conflict set 'A': probabilities \[0.5\] sum to 0.5"):
        lone.production_probabilities(grab_strut)
    no_pd = Learned(good.productions, {k: v for k, v in good.algorithms.items() if k[2] != "PD"})
    with pytest.raises(
        ValueError, match=re.escape("automaton 'e1': no probability for algorithm(s) ['PD']")
    ):
        no_pd.algorithm_probabilities(grab_strut)
    lone_paul = Learned(good.productions, {**good.algorithms, ("e4", "", "Paul"): 0.5})
    with pytest.raises(ValueError, match=r"automaton 'e4': probabilities \[0.5\] sum to 0.5"):
        lone_paul.algorithm_probabilities(grab_strut)
    above_one = Learned({**good.productions, "B -> e2 C": 1.0 + 5e-7, "B -> e5 C": 0.0}, {})
    with pytest.raises(
        ValueError, match=r"conflict set 'B': probabilities .* must lie in \[0, 1\]"
    ):
        above_one.production_probabilities(grab_strut)


def test_learned_probabilities_off_by_a_rounding_are_renormalised(grab_strut: Machine) -> None:
    """Probabilities summing to 1 within the tolerance are rescaled to sum to 1 exactly (each in
    proportion); beyond it, or outside [0, 1], they are refused."""
    off = 4e-7  # within PROBABILITY_SUM_TOLERANCE
    learned = Learned(
        {**_learned(0.5, 0.25).productions, "S -> e3 A": 0.75 + off, "S -> e0 A": 0.25},
        {**_learned(0.5, 0.25).algorithms, ("e1", "", "PD"): 0.5, ("e1", "", "PI"): 0.5 - off},
    )
    production = learned.production_probabilities(grab_strut)
    assert production[0] == pytest.approx((0.75 + off) / (1 + off), abs=1e-15)
    assert production[0] + production[1] == 1.0
    assert production[1] == pytest.approx(0.25 / (1 + off), abs=1e-15)
    e1 = learned.algorithm_probabilities(grab_strut)[("e1", "")]
    assert e1 == pytest.approx((0.5 / (1 - off), (0.5 - off) / (1 - off)), abs=1e-15)
    assert math.fsum(e1) == pytest.approx(1.0, abs=1e-15) and e1[0] > 0.5
    negative = Learned(
        _learned(0.5, 0.25).productions,
        {**_learned(0.5, 0.25).algorithms, ("e1", "", "PD"): -0.1, ("e1", "", "PI"): 1.1},
    )
    with pytest.raises(ValueError, match=r"automaton 'e1': probabilities .* must lie in \[0, 1\]"):
        negative.algorithm_probabilities(grab_strut)
    far = Learned(
        _learned(0.5, 0.25).productions,
        {**_learned(0.5, 0.25).algorithms, ("e1", "", "PD"): 0.5, ("e1", "", "PI"): 0.5 + 3e-6},
    )
    with pytest.raises(ValueError, match="automaton 'e1'.*sum to"):
        far.algorithm_probabilities(grab_strut)


def test_equally_probable_alternatives_go_to_the_first_in_file_order(grab_strut: Machine) -> None:
    """The most probable design of a learned machine with ties: the first production of the
    conflict set and the first algorithm of the event, in file order."""
    tied = _learned(stereo=0.5, msd4=0.25)  # S: e3 A and e0 A at 0.5; e2: four at 0.25
    even = Learned(
        {**tied.productions, "B -> e2 C": 0.5, "B -> e5 C": 0.5},
        {**tied.algorithms, ("e1", "", "PD"): 0.5, ("e1", "", "PI"): 0.5},
    )
    design = most_probable_design(grab_strut, LIGHTS_ON, even)
    assert design.label == "e3(M0) e4 e1(PD) e2(MSD1) e4 e1(PD)"
    later = Learned(
        {**even.productions, "S -> e3 A": 0.4, "S -> e0 A": 0.6},
        {**even.algorithms, ("e1", "", "PD"): 0.4, ("e1", "", "PI"): 0.6},
    )
    assert most_probable_design(grab_strut, LIGHTS_ON, later).label == (
        "e0 e4 e1(PI) e2(MSD1) e4 e1(PI)"
    )


def test_an_unknown_automaton_is_refused_naming_the_known_ones(grab_strut: Machine) -> None:
    typo = Learned.per_event(_learned(0.5, 0.25).productions, {("e9", "X"): 1.0})
    with pytest.raises(
        ValueError,
        match=re.escape(
            "unknown (event, key, algorithm) triple(s) [('e9', '', 'X')] for event-keyed automata "
            "(known automata: e0, e1, e2, e3, e4, e5)"
        ),
    ):
        typo.algorithm_probabilities(grab_strut)


def test_automaton_labels_follow_the_keying(drake_table: Machine) -> None:
    event = automaton_labels(drake_table, "event")
    assert list(event.values()) == ["e0", "e1", "e2", "e3", "e4", "e5"]
    assert event[("e2", "")] == "e2"
    context = automaton_labels(drake_table, "context")
    assert context[("e2", "stereo")] == "e2 [stereo]" and len(context) == 8
    task = automaton_labels(drake_table, "task")
    stereo = "e3 e4 e1 e2 e4 e1"
    assert task[("e2", stereo)] == f"e2 @ {stereo}" and len(task) == 16
    with pytest.raises(ValueError, match="keying must be one of event, task, context, got 'value'"):
        automaton_labels(drake_table, "value")  # type: ignore[arg-type]


def _branching() -> Machine:
    """S -> a T | b U, T -> c | d, U -> c | d: a task passes through T or U, never both."""

    def event(reliability: float) -> dict:
        return {"algorithms": {"X": {"cost": 0.1, "reliability": reliability}}}

    return machine_from_dict(
        {
            "machine": {"name": "branching", "rho": 1.0},
            "events": {"a": event(0.9), "b": event(0.8), "c": event(0.7), "d": event(0.6)},
            "grammar": {
                "start": "S",
                "productions": [
                    {"lhs": lhs, "rhs": rhs, "p": 0.5}
                    for lhs, rhs in (
                        ("S", ["a", "T"]),
                        ("S", ["b", "U"]),
                        ("T", ["c"]),
                        ("T", ["d"]),
                        ("U", ["c"]),
                        ("U", ["d"]),
                    )
                ],
            },
        }
    )


def test_a_conflict_set_the_design_skips_converges_on_its_first_production() -> None:
    machine = _branching()
    design = next(d for d in enumerate_designs(machine, 0) if d.task_string == "b d")
    learned = Learned.converged_on(machine, design)
    assert dict(learned.productions) == {
        "S -> a T": 0.0,
        "S -> b U": 1.0,
        "T -> c": 1.0,
        "T -> d": 0.0,
        "U -> c": 0.0,
        "U -> d": 1.0,
    }
    assert most_probable_design(machine, 0, learned).task_string == "b d"


def _keyed(
    machine: Machine, keying: str, productions: dict[str, float], prefer: Callable[[str, str], str]
) -> Learned:
    """Probability 0.7 on the algorithm ``prefer(event, key)`` of every automaton of ``keying``
    with more than one algorithm, the rest shared evenly."""
    algorithms = {}
    for automaton in Hierarchy(machine, keying).automata:  # type: ignore[arg-type]
        event = machine.events[automaton.event]
        names = [a.name for a in event.algorithms]
        if len(names) > 1:
            best = prefer(event.id, automaton.key)
            for name in names:
                p = 0.7 if name == best else 0.3 / (len(names) - 1)
                algorithms[(event.id, automaton.key, name)] = p
    return Learned(productions, algorithms, keying)  # type: ignore[arg-type]


STEREO = {"S -> e3 A": 0.6, "S -> e0 A": 0.4, "B -> e2 C": 0.8, "B -> e5 C": 0.2}
PRIOR = {**STEREO, "S -> e3 A": 0.4, "S -> e0 A": 0.6}


def _by_context(event_id: str, key: str) -> str:
    """MSD1 after the prior, MSD4 after stereo; M1, PI."""
    return {"e1": "PI", "e3": "M1", "e2": "MSD1" if key == "prior" else "MSD4"}[event_id]


def _by_task(event_id: str, key: str) -> str:
    """In the stereo task with e2: PD and MSD2; elsewhere PI and MSD3; M0."""
    stereo = key == "e3 e4 e1 e2 e4 e1"
    return {"e1": "PD" if stereo else "PI", "e3": "M0", "e2": "MSD2" if stereo else "MSD3"}[
        event_id
    ]


def test_the_most_probable_design_asks_each_occurrence_s_own_automaton(
    drake_table: Machine,
) -> None:
    context = _keyed(drake_table, "context", STEREO, _by_context)
    assert most_probable_design(drake_table, LIGHTS_ON, context).label == (
        "e3(M1) e4 e1(PI) e2(MSD4) e4 e1(PI)"
    )
    event = _keyed(drake_table, "event", STEREO, _by_context)  # one e2 automaton, key ""
    assert most_probable_design(drake_table, LIGHTS_ON, event).label == (
        "e3(M1) e4 e1(PI) e2(MSD4) e4 e1(PI)"
    )
    prior = Learned(PRIOR, context.algorithms, "context")
    assert most_probable_design(drake_table, LIGHTS_ON, prior).label == (
        "e0 e4 e1(PI) e2(MSD1) e4 e1(PI)"
    )
    task = _keyed(drake_table, "task", STEREO, _by_task)
    assert most_probable_design(drake_table, LIGHTS_ON, task).label == (
        "e3(M0) e4 e1(PD) e2(MSD2) e4 e1(PD)"
    )
    prior_task = Learned(PRIOR, task.algorithms, "task")
    assert most_probable_design(drake_table, LIGHTS_ON, prior_task).label == (
        "e0 e4 e1(PI) e2(MSD3) e4 e1(PI)"
    )


# ---------------------------------------------------------------------------------------------
# Reading a learn output's summary.json


def _same(machine: Machine, read: Learned, written: Learned) -> None:
    assert read.keying == written.keying
    assert dict(read.algorithms) == dict(written.algorithms)
    assert read.production_probabilities(machine) == written.production_probabilities(machine)


def test_read_learned_takes_the_keying_off_the_labels_and_each_state_s_set(
    drake_table: Machine, tmp_path: Path
) -> None:
    path = tmp_path / "summary.json"
    on = _keyed(drake_table, "context", STEREO, _by_context)
    off = _keyed(
        drake_table, "context", PRIOR, lambda e, k: {"e1": "PD", "e3": "M0", "e2": "MSD3"}[e]
    )
    path.write_text(json.dumps(summary_of(drake_table, {"lights-on": on, "lights-off": off})))
    learned = read_learned(path, drake_table)
    assert list(learned) == [LIGHTS_ON, LIGHTS_OFF]
    _same(drake_table, learned[LIGHTS_ON], on)
    _same(drake_table, learned[LIGHTS_OFF], off)
    assert learned[LIGHTS_OFF].algorithms[("e2", "stereo", "MSD3")] == 0.7
    assert list(read_learned(str(path), drake_table, [LIGHTS_OFF])) == [LIGHTS_OFF]

    task = _keyed(drake_table, "task", STEREO, _by_task)
    path.write_text(json.dumps(summary_of(drake_table, {"lights-off": off, "shared": task})))
    learned = read_learned(path, drake_table)  # lights-on was never observed: the shared set
    _same(drake_table, learned[LIGHTS_ON], task)
    _same(drake_table, learned[LIGHTS_OFF], off)

    event = Learned.converged_on(drake_table, enumerate_designs(drake_table, LIGHTS_ON)[0])
    path.write_text(json.dumps(summary_of(drake_table, {"shared": event})))
    learned = read_learned(path, drake_table)
    _same(drake_table, learned[LIGHTS_ON], event)
    assert learned[LIGHTS_OFF] == learned[LIGHTS_ON]


def test_read_learned_names_the_file_and_what_is_wrong(
    drake_table: Machine, tmp_path: Path
) -> None:
    path = tmp_path / "summary.json"
    good = summary_of(drake_table, {"shared": _keyed(drake_table, "event", STEREO, _by_context)})
    rows = good["final"]["shared"]

    def fails(document: Any, message: str) -> None:
        if isinstance(document, bytes):
            path.write_bytes(document)
        else:
            path.write_text(document if isinstance(document, str) else json.dumps(document))
        with pytest.raises(ValueError, match=re.escape(f"{path}: {message}")):
            read_learned(path, drake_table)

    def with_row(n: int, **change: Any) -> dict:
        changed = [dict(r) for r in rows]
        changed[n].update(change)
        return {**good, "final": {"shared": changed}}

    fails("{not json", "not valid JSON (Expecting property name enclosed in double quotes, line 1)")
    fails(b"\xff{}", "not UTF-8 text (byte 0); give an `im-drake learn` summary.json")
    fails({"final": {}}, "no 'machine' name and 'final' probabilities: not a learn output's")
    fails({**good, "final": []}, "no 'machine' name and 'final' probabilities")
    fails(
        {**good, "machine": {"name": "grab-strut"}},
        "learned on machine 'grab-strut', not 'grab-strut-drake-table': verify it with the machine",
    )
    fails(
        {**good, "final": {"lights-on": rows, "other": rows}},
        "'final' has no probabilities for state 'lights-off' (sets: lights-on, other)",
    )
    shape = (
        "final.shared must list rows with 'level' (organization or coordination), 'decision', "
        "'alternative' and a numeric 'probability'"
    )
    fails(with_row(-1, probability="high"), shape)
    fails(with_row(-1, probability=True), shape)
    fails(with_row(0, level="execution"), shape)
    for key in ("level", "decision", "alternative", "probability"):
        fails(
            {**good, "final": {"shared": [{k: v for k, v in rows[0].items() if k != key}]}}, shape
        )
    fails(
        with_row(-1, decision="e9"),
        "Coordination decision(s) ['e9'] are no automata of machine 'grab-strut-drake-table' "
        "(keyed by event, task or context)",
    )
    fails(
        {**good, "final": {"shared": [r for r in rows if r["alternative"] != "MSD2"]}},
        "final.shared: automaton 'e2': no probability for algorithm(s) ['MSD2']",
    )
    fails(with_row(0, probability=0.9), "final.shared: conflict set 'S': probabilities")
    with pytest.raises(
        ValueError, match=re.escape(f"{tmp_path / 'absent.json'}: cannot read it (No such file")
    ):
        read_learned(tmp_path / "absent.json", drake_table)
    with pytest.raises(
        ValueError,
        match=re.escape(f"{tmp_path}: is a folder, not a regular file: give the summary as a file"),
    ):
        read_learned(tmp_path, drake_table)

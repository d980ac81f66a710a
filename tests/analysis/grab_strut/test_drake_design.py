"""Optimal design (im_drake.design) of the Drake machine, whose grasps' reliability depends on the
pose source (the grasps' context): im_drake.design scores each design with its grasp in its own
context."""

from __future__ import annotations

import math

import pytest

from im_drake.design import Design, enumerate_designs, optimal_designs
from im_drake.machine_file import load_machine

MACHINE = load_machine("grab-strut-drake")

# Conditional reliabilities of the shape the Drake Monte Carlo measures (lights on, off).
GRASP = {  # (algorithm, source) -> (R on, R off)
    ("MSD1", "prior"): (0.60, 0.60),
    ("MSD2", "prior"): (0.52, 0.52),
    ("MSD3", "prior"): (0.45, 0.45),
    ("MSD4", "prior"): (0.35, 0.35),
    ("MSD1", "M0"): (0.62, 0.60),
    ("MSD2", "M0"): (0.75, 0.72),
    ("MSD3", "M0"): (0.83, 0.80),
    ("MSD4", "M0"): (0.90, 0.88),
    ("MSD1", "M1"): (0.63, 0.61),
    ("MSD2", "M1"): (0.76, 0.74),
    ("MSD3", "M1"): (0.84, 0.82),
    ("MSD4", "M1"): (0.91, 0.90),
    ("PI", "prior"): (0.20, 0.20),
    ("PI", "M0"): (0.55, 0.55),
    ("PI", "M1"): (0.56, 0.56),
}
OTHER = {
    ("e0", "rough-prior"): (1.0, 1.0),
    ("e1", "PD"): (0.88, 0.88),
    ("e1", "PI"): (1.0, 1.0),
    ("e3", "M0"): (0.86, 0.70),
    ("e3", "M1"): (0.94, 0.82),
    ("e4", "Paul"): (1.0, 1.0),
}


def table() -> dict:
    reliability = {}
    for (event, algorithm), values in OTHER.items():
        for state, r in enumerate(values):
            reliability[(event, algorithm, state, "")] = r
    for (algorithm, source), values in GRASP.items():
        event = "e5" if algorithm == "PI" else "e2"
        for state, r in enumerate(values):
            reliability[(event, algorithm, state, source)] = r
    return reliability


def pose_source(design: Design) -> str:
    """The context value of the design's grasp (e2 or e5)."""
    contexts = MACHINE.occurrence_contexts(design.task, design.algorithms)
    return next(c for e, c in zip(design.task.events, contexts, strict=True) if e in ("e2", "e5"))


def test_each_design_is_scored_given_its_own_pose_source() -> None:
    designs = enumerate_designs(MACHINE, 0, table())
    stereo = next(d for d in designs if d.label == "e3(M0) e4 e1(PI) e2(MSD4) e4 e1(PI)")
    assert pose_source(stereo) == "M0"
    assert stereo.reliability == pytest.approx(0.86 * 0.90)
    assert stereo.objective == pytest.approx(1 - 0.86 * 0.90 + 0.5 * 0.7)
    prior = next(d for d in designs if d.label == "e0 e4 e1(PI) e2(MSD1) e4 e1(PI)")
    assert prior.reliability == pytest.approx(0.60) and pose_source(prior) == "prior"
    assert [d.objective for d in designs] == sorted(d.objective for d in designs)
    assert len(designs) == 2 * 2 * (4 + 1) + 1 * 2 * (4 + 1)


def test_stereo_with_the_lights_on_the_prior_with_the_lights_off() -> None:
    optimum = optimal_designs(MACHINE, table())
    assert optimum["lights-on"].label == "e3(M0) e4 e1(PI) e2(MSD4) e4 e1(PI)"
    assert optimum["lights-off"].label == "e0 e4 e1(PI) e2(MSD1) e4 e1(PI)"
    assert math.isclose(optimum["lights-off"].objective, 1 - 0.60 + 0.5 * 0.4)


def test_a_missing_conditional_value_is_named() -> None:
    reliability = table()
    del reliability[("e2", "MSD3", 1, "M1")]
    with pytest.raises(
        ValueError, match=r"event 'e2', algorithm 'MSD3', context 'M1' in state 1 \(lights-off\)"
    ):
        optimal_designs(MACHINE, reliability)

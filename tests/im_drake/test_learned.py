"""The learned machine (im_drake.learned): its most probable design against the optimum, the
probabilities of a converged machine, and their validation."""

from __future__ import annotations

import math

import pytest

from im_drake.design import compare_with_optimum, enumerate_designs
from im_drake.learned import Learned, most_probable_design
from im_drake.machine import Machine
from im_drake.machine_file import load_machine

LIGHTS_ON, LIGHTS_OFF = 0, 1


@pytest.fixture(scope="module")
def grab_strut() -> Machine:
    return load_machine()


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

"""Model checking with Storm against the enumeration (analysis.model_checking)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import stormpy
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from matplotlib.figure import Figure
from test_design import machines

from analysis.model_checking import (
    pareto_front,
    plot_pareto_front,
    prism_dtmc,
    prism_mdp,
    storm_optimum,
    verify_learned,
    write_prism,
)
from im_drake.design import (
    LearnedProbabilities,
    enumerate_designs,
    optimal_design,
    reliabilities_in_state,
)
from im_drake.machine import Machine, load_machine

LIGHTS_ON, LIGHTS_OFF = 0, 1
RANDOM = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def grab_strut() -> Machine:
    return load_machine()


def _mixed_learned() -> LearnedProbabilities:
    return LearnedProbabilities(
        productions={"S -> e3 A": 0.7, "S -> e0 A": 0.3, "B -> e2 C": 0.9, "B -> e5 C": 0.1},
        algorithms={
            ("e1", "PD"): 0.2,
            ("e1", "PI"): 0.8,
            ("e2", "MSD1"): 0.1,
            ("e2", "MSD2"): 0.1,
            ("e2", "MSD3"): 0.1,
            ("e2", "MSD4"): 0.7,
            ("e3", "M0"): 0.6,
            ("e3", "M1"): 0.4,
        },
    )


def _expected_by_hand(
    machine: Machine, state: int, learned: LearnedProbabilities
) -> tuple[float, float]:
    """E[success], E[cost] of the learned machine: tasks drawn by production probabilities, each
    occurrence drawing its algorithm independently."""
    production_p = learned.production_probabilities(machine)
    algorithm_p = learned.algorithm_probabilities(machine)
    reliability = reliabilities_in_state(machine, state)
    success = cost = 0.0
    for task in machine.grammar.tasks():
        weight = math.prod(production_p[k] for k in task.productions)
        r_task, c_task = 1.0, 0.0
        for event_id in task.events:
            event = machine.event(event_id)
            q = algorithm_p[event_id]
            r_task *= sum(
                p * reliability[(event_id, a.name)]
                for p, a in zip(q, event.algorithms, strict=True)
            )
            c_task += sum(p * a.cost for p, a in zip(q, event.algorithms, strict=True))
        success += weight * r_task
        cost += weight * c_task
    return success, cost


# ---------------------------------------------------------------------------------------------
# PRISM export


def test_prism_exports_parse_and_carry_labels_and_rewards(
    grab_strut: Machine, tmp_path: Path
) -> None:
    mdp_path = write_prism(tmp_path / "grab_strut_on.prism", grab_strut, LIGHTS_ON)
    dtmc_path = write_prism(
        tmp_path / "learned.prism", grab_strut, LIGHTS_ON, learned=_mixed_learned()
    )
    for path, kind in ((mdp_path, "MDP"), (dtmc_path, "DTMC")):
        text = path.read_text()
        assert text.startswith(f"// {kind} of machine 'grab-strut' in environment state 0")
        program = stormpy.parse_prism_program(str(path))
        model = stormpy.build_model(program)
        assert model.labeling.contains_label("done") and model.labeling.contains_label("success")
        assert set(model.reward_models) == {"J", "cost"}
    assert "const double R_e2_MSD4 = 0.95;" in mdp_path.read_text()
    assert "const double R_e0_rough_prior = 0.4;" in mdp_path.read_text()
    assert prism_mdp(grab_strut, LIGHTS_OFF).count("mdp\n") == 1
    assert "\ndtmc\n" in prism_dtmc(grab_strut, LIGHTS_OFF, _mixed_learned())


def test_invalid_arguments_are_reported(grab_strut: Machine) -> None:
    with pytest.raises(ValueError, match="per must be"):
        prism_mdp(grab_strut, LIGHTS_ON, per="task")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rho must be"):
        prism_mdp(grab_strut, LIGHTS_ON, rho=-1.0)


# ---------------------------------------------------------------------------------------------
# Storm's optimum against the enumeration


@pytest.mark.parametrize("per", ["event", "occurrence"])
@pytest.mark.parametrize("state", [LIGHTS_ON, LIGHTS_OFF])
def test_storm_optimum_is_the_enumerated_optimum(grab_strut: Machine, state: int, per: str) -> None:
    storm = storm_optimum(grab_strut, state, per=per)  # type: ignore[arg-type]
    enumerated = optimal_design(grab_strut, state, per=per)  # type: ignore[arg-type]
    assert storm.value == pytest.approx(enumerated.objective, abs=1e-9)
    assert storm.design.choice == enumerated.choice
    assert storm.states > 0 and storm.transitions >= storm.states


def test_storm_optimum_follows_rho(grab_strut: Machine) -> None:
    storm = storm_optimum(grab_strut, LIGHTS_ON, rho=0.0)
    assert storm.design.label == "e3(M1) e4 e1(PI) e2(MSD4) e4 e1(PI)"
    assert storm.value == pytest.approx(1 - 0.95**4, abs=1e-12)


@RANDOM
@given(machine=machines(), per=st.sampled_from(["event", "occurrence"]), data=st.data())
def test_storm_optimum_on_random_machines(machine: Machine, per: str, data: st.DataObject) -> None:
    state = data.draw(st.integers(0, len(machine.states) - 1))
    designs = enumerate_designs(machine, state, per=per)  # type: ignore[arg-type]
    storm = storm_optimum(machine, state, per=per)  # type: ignore[arg-type]
    assert storm.value == pytest.approx(designs[0].objective, abs=1e-9)
    # Ties may pick another design of the same J; it must be one of the enumerated designs.
    assert storm.design.objective == pytest.approx(designs[0].objective, abs=1e-9)
    assert storm.design.choice in {d.choice for d in designs}


# ---------------------------------------------------------------------------------------------
# Learned machines (DTMC)


def test_converged_learned_machine_has_its_designs_j(grab_strut: Machine) -> None:
    for design in enumerate_designs(grab_strut, LIGHTS_ON)[:8]:
        learned = LearnedProbabilities.converged_on(grab_strut, design)
        check = verify_learned(grab_strut, LIGHTS_ON, learned)
        assert check.success_probability == pytest.approx(design.reliability, abs=1e-12)
        assert check.expected_cost == pytest.approx(design.cost, abs=1e-12)
        assert check.expected_objective == pytest.approx(design.objective, abs=1e-12)
        assert check.optimum.label == "e3(M0) e4 e1(PI) e2(MSD4) e4 e1(PI)"
        assert check.most_probable.choice == design.choice
        assert check.converged_to_optimum == (design.choice == check.optimum.choice)
        assert check.objective_gap == pytest.approx(design.objective - 0.97123125, abs=1e-12)


def test_mixed_learned_machine_and_pctl(grab_strut: Machine) -> None:
    learned = _mixed_learned()
    for state in (LIGHTS_ON, LIGHTS_OFF):
        success, cost = _expected_by_hand(grab_strut, state, learned)
        check = verify_learned(
            grab_strut,
            state,
            learned,
            properties=[
                f'P>={success - 1e-6} [F "success"]',
                f'P>={success + 1e-6} [F "success"]',
                'R{"cost"}=? [F "done"]',
            ],
        )
        assert check.success_probability == pytest.approx(success, abs=1e-12)
        assert check.expected_cost == pytest.approx(cost, abs=1e-12)
        assert check.expected_objective == pytest.approx(1 - success + cost, abs=1e-12)
        assert list(check.properties.values()) == [True, False, pytest.approx(cost, abs=1e-12)]
        assert check.objective_gap > 0
        assert check.most_probable.label == "e3(M0) e4 e1(PI) e2(MSD4) e4 e1(PI)"
        assert check.converged_to_optimum == (state == LIGHTS_ON)


@RANDOM
@given(machine=machines(), data=st.data())
def test_converged_learned_machine_on_random_machines(
    machine: Machine, data: st.DataObject
) -> None:
    state = data.draw(st.integers(0, len(machine.states) - 1))
    designs = enumerate_designs(machine, state)
    design = data.draw(st.sampled_from(designs))
    check = verify_learned(machine, state, LearnedProbabilities.converged_on(machine, design))
    assert check.expected_objective == pytest.approx(design.objective, abs=1e-9)
    assert check.success_probability == pytest.approx(design.reliability, abs=1e-9)
    assert check.objective_gap >= -1e-9


# ---------------------------------------------------------------------------------------------
# Pareto front


def _assert_front_consistent(machine: Machine, state: int) -> None:
    designs = enumerate_designs(machine, state)
    front = pareto_front(machine, state)
    assert list(front.cost) == sorted(front.cost)
    assert all(b > a for a, b in zip(front.reliability[:-1], front.reliability[1:], strict=True))
    for cost, reliability in zip(front.cost, front.reliability, strict=True):
        assert any(
            abs(d.cost - cost) <= 1e-9 and abs(d.reliability - reliability) <= 1e-9 for d in designs
        ), f"front vertex (C={cost}, R={reliability}) is no enumerated design"
    for d in designs:
        assert front.covers(d.reliability, d.cost), f"{d} lies above the front"
    # The J-optimal design minimises a linear function, so a vertex attains it.
    vertex_best = min(
        1 - r + machine.rho * c for c, r in zip(front.cost, front.reliability, strict=True)
    )
    assert vertex_best == pytest.approx(designs[0].objective, abs=1e-9)


@pytest.mark.parametrize("state", [LIGHTS_ON, LIGHTS_OFF])
def test_pareto_front_matches_enumeration(grab_strut: Machine, state: int) -> None:
    _assert_front_consistent(grab_strut, state)


def test_pareto_front_of_lights_on(grab_strut: Machine) -> None:
    front = pareto_front(grab_strut, LIGHTS_ON)
    assert front.cost.tolist() == pytest.approx([0.3, 0.7, 0.9])
    assert front.reliability.tolist() == pytest.approx(
        [0.4 * 0.95**2 * 0.65, 0.85 * 0.95**3, 0.95**4]
    )
    assert front.max_reliability(0.1) == -math.inf


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(machine=machines(), data=st.data())
def test_pareto_front_on_random_machines(machine: Machine, data: st.DataObject) -> None:
    _assert_front_consistent(machine, data.draw(st.integers(0, len(machine.states) - 1)))


def test_plot_marks_the_optimal_design(grab_strut: Machine) -> None:
    designs = enumerate_designs(grab_strut, LIGHTS_ON)
    ax = Figure().add_subplot()
    returned = plot_pareto_front(pareto_front(grab_strut, LIGHTS_ON), designs, grab_strut.rho, ax)
    assert returned is ax
    assert [t.get_text() for t in ax.texts] == ["e3(M0) e4 e1(PI) e2(MSD4) e4 e1(PI)"]
    assert any("J = 0.971" in t.get_text() for t in ax.get_legend().get_texts())

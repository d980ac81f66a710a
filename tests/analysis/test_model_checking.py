"""Model checking with Storm against the enumeration (analysis.model_checking)."""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path

import pytest
import stormpy
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from matplotlib.figure import Figure

from analysis.drake_design import (
    GRASP_EVENTS,
    POSE_SOURCES,
    ConditionalReliability,
    conditional_designs,
    conditional_optimum,
    pose_source,
    source_table,
)
from analysis.grab_strut import conditional_table, model_predictions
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
    Design,
    LearnedProbabilities,
    enumerate_designs,
    optimal_design,
    rank_designs,
    reliabilities_in_state,
)
from im_drake.machine import Machine, load_machine
from systems.primitives import all_cases
from systems.scenario import GrabStrutScenario
from tests.im_drake.test_design import machines, unit

pytestmark = pytest.mark.drake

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


def _assert_front_consistent(
    machine: Machine,
    state: int,
    designs: Sequence[Design] | None = None,
    conditional: ConditionalReliability | None = None,
) -> None:
    """Storm's front against the designs (default: enumerated with the machine's table)."""
    designs = enumerate_designs(machine, state) if designs is None else designs
    front = pareto_front(machine, state, conditional=conditional)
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


# ---------------------------------------------------------------------------------------------
# The Drake machine: grasp reliabilities conditional on the pose source


@pytest.fixture(scope="module")
def drake_machine() -> Machine:
    return load_machine("grab-strut-drake")


@pytest.fixture(scope="module")
def model_table(drake_machine: Machine) -> ConditionalReliability:
    """The model-based prediction of every Drake primitive (about 10 s)."""
    predictions = model_predictions(all_cases(), GrabStrutScenario())
    return conditional_table({k: m.point for k, m in predictions.items()}, drake_machine)


@st.composite
def conditional_tables(draw: st.DrawFn, machine: Machine) -> dict[tuple[str, str, int, str], float]:
    """Random conditional reliabilities covering every key the Drake machine needs."""
    return {
        (event.id, algorithm.name, state, condition): draw(unit)
        for event in machine.events
        for algorithm in event.algorithms
        for state in range(len(machine.states))
        for condition in (POSE_SOURCES if event.id in GRASP_EVENTS else ("",))
    }


def _designs_by_hand(
    machine: Machine, state: int, table: ConditionalReliability, per: str
) -> tuple[Design, ...]:
    """Every design (``per`` event or occurrence) scored with the table of its own pose source:
    its e3 algorithm, or the prior."""
    designs = []
    for source in POSE_SOURCES:
        single = source_table(machine, table, source)
        for design in enumerate_designs(machine, state, single, per=per):  # type: ignore[arg-type]
            located = [
                a for e, a in zip(design.task.events, design.algorithms, strict=True) if e == "e3"
            ]
            if (located[0] if located else "prior") == source:
                designs.append(design)
    return rank_designs(designs)


def _assert_is_the_optimum(
    storm_value: float, storm_design: Design, designs: Sequence[Design]
) -> None:
    """Storm's value is the least J; its design is an optimal one, the same when not tied."""
    best = designs[0]
    assert storm_value == pytest.approx(best.objective, abs=1e-9)
    same = next(d for d in designs if d.choice == storm_design.choice)
    assert storm_design.objective == pytest.approx(same.objective, abs=1e-12)
    assert storm_design.objective == pytest.approx(best.objective, abs=1e-9)
    tied = [d for d in designs if d.objective <= best.objective + 1e-9]
    if len(tied) == 1:
        assert storm_design.label == best.label


@pytest.mark.parametrize("state", [LIGHTS_ON, LIGHTS_OFF])
def test_storm_conditional_optimum_on_the_model_table(
    drake_machine: Machine, model_table: ConditionalReliability, state: int
) -> None:
    storm = storm_optimum(drake_machine, state, conditional=model_table)
    enumerated = conditional_optimum(drake_machine, model_table)[drake_machine.states[state]]
    assert storm.design.label == enumerated.label
    assert storm.value == pytest.approx(enumerated.objective, abs=1e-9)
    assert storm.design.objective == pytest.approx(enumerated.objective, abs=1e-12)
    assert storm.design.reliability == pytest.approx(enumerated.reliability, abs=1e-12)
    # The same with an algorithm per occurrence (a superset of designs, never worse).
    occurrence = storm_optimum(drake_machine, state, conditional=model_table, per="occurrence")
    designs = _designs_by_hand(drake_machine, state, model_table, "occurrence")
    _assert_is_the_optimum(occurrence.value, occurrence.design, designs)
    assert occurrence.value <= storm.value + 1e-12


@settings(
    max_examples=8, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(data=st.data(), per=st.sampled_from(["event", "occurrence"]))
def test_storm_conditional_optimum_on_random_tables(data: st.DataObject, per: str) -> None:
    machine = load_machine("grab-strut-drake")
    table = data.draw(conditional_tables(machine))
    for state in (LIGHTS_ON, LIGHTS_OFF):
        storm = storm_optimum(machine, state, conditional=table, per=per)  # type: ignore[arg-type]
        designs = _designs_by_hand(machine, state, table, per)
        if per == "event":
            assert [d.choice for d in designs] == [
                d.choice for d in conditional_designs(machine, state, table)
            ]
        _assert_is_the_optimum(storm.value, storm.design, designs)


def test_conditional_export_differs_from_a_single_source_only_at_the_grasps(
    drake_machine: Machine, model_table: ConditionalReliability, tmp_path: Path
) -> None:
    path = write_prism(tmp_path / "drake.prism", drake_machine, LIGHTS_ON, conditional=model_table)
    dtmc = write_prism(
        tmp_path / "drake_learned.prism",
        drake_machine,
        LIGHTS_ON,
        conditional=model_table,
        learned=_mixed_learned(),
    )
    for written in (path, dtmc):
        model = stormpy.build_model(stormpy.parse_prism_program(str(written)))
        assert model.labeling.contains_label("success")
        assert set(model.reward_models) == {"J", "cost"}
    conditional = path.read_text().splitlines()
    # Every grasp after stereo M0: the table a single-source encoding has to use.
    after_m0 = source_table(drake_machine, model_table, "M0")
    single = prism_mdp(drake_machine, LIGHTS_ON, after_m0).splitlines()
    grasp_constants = ("const double R_e2_", "const double R_e5_")
    added = [line for line in conditional if line not in single]
    removed = [line for line in single if line not in conditional]
    assert removed and all(line.startswith(grasp_constants) for line in removed)
    grasp_line = re.compile(r"//|formula R_e[25]_\w+ = |const double R_e[25]_\w+_(prior|M0|M1) = ")
    assert added and all(grasp_line.match(line) for line in added), added
    assert (
        "formula R_e2_MSD4 = (alg_e3=1 ? R_e2_MSD4_M0 : (alg_e3=2 ? R_e2_MSD4_M1 : "
        "R_e2_MSD4_prior));"
    ) in added
    commands = [line for line in conditional if line.startswith("  [")]
    assert commands == [line for line in single if line.startswith("  [")]
    # Crediting the prior with stereo's grasp makes e0 look best; conditioning puts stereo back.
    single_optimum = storm_optimum(drake_machine, LIGHTS_ON, after_m0)
    assert single_optimum.design.choice == optimal_design(drake_machine, LIGHTS_ON, after_m0).choice
    assert pose_source(single_optimum.design) == "prior"
    conditional_optimum_design = storm_optimum(drake_machine, LIGHTS_ON, conditional=model_table)
    assert pose_source(conditional_optimum_design.design) in ("M0", "M1")


def _learned_by_enumeration(
    machine: Machine, state: int, learned: LearnedProbabilities, table: ConditionalReliability
) -> tuple[float, float]:
    """E[success], E[cost] of the learned machine: every per-occurrence design weighted by its
    probability (productions, then an independent draw per occurrence), scored given its own
    pose source."""
    production_p = learned.production_probabilities(machine)
    algorithm_p = learned.algorithm_probabilities(machine)
    success = cost = 0.0
    for design in _designs_by_hand(machine, state, table, "occurrence"):
        weight = math.prod(production_p[k] for k in design.task.productions) * math.prod(
            algorithm_p[e][machine.event(e).algorithm_index(a)]
            for e, a in zip(design.task.events, design.algorithms, strict=True)
        )
        success += weight * design.reliability
        cost += weight * design.cost
    return success, cost


@pytest.mark.parametrize("state", [LIGHTS_ON, LIGHTS_OFF])
def test_verify_learned_conditional_against_enumeration(
    drake_machine: Machine, model_table: ConditionalReliability, state: int
) -> None:
    learned = _mixed_learned()
    success, cost = _learned_by_enumeration(drake_machine, state, learned, model_table)
    check = verify_learned(drake_machine, state, learned, conditional=model_table)
    assert check.success_probability == pytest.approx(success, abs=1e-12)
    assert check.expected_cost == pytest.approx(cost, abs=1e-12)
    assert check.expected_objective == pytest.approx(
        1 - success + drake_machine.rho * cost, abs=1e-12
    )
    optimum = conditional_optimum(drake_machine, model_table)[drake_machine.states[state]]
    assert check.optimum.choice == optimum.choice
    assert check.optimum.objective == pytest.approx(optimum.objective, abs=1e-15)
    stereo = next(
        d
        for d in conditional_designs(drake_machine, state, model_table)
        if d.label == "e3(M0) e4 e1(PI) e2(MSD4) e4 e1(PI)"
    )
    assert check.most_probable.label == stereo.label
    assert check.most_probable.reliability == pytest.approx(stereo.reliability, abs=1e-15)
    # With every grasp after the prior scored as after M0, the learned machine looks different.
    single = verify_learned(
        drake_machine, state, learned, source_table(drake_machine, model_table, "M0")
    )
    assert abs(single.success_probability - check.success_probability) > 0.01


@pytest.mark.parametrize("state", [LIGHTS_ON, LIGHTS_OFF])
def test_converged_learned_drake_machine_has_its_conditional_j(
    drake_machine: Machine, model_table: ConditionalReliability, state: int
) -> None:
    designs = conditional_designs(drake_machine, state, model_table)
    sources = {pose_source(d) for d in designs[:8]}
    assert "prior" in sources and sources & {"M0", "M1"}
    for design in designs[:8]:
        learned = LearnedProbabilities.converged_on(drake_machine, design)
        check = verify_learned(drake_machine, state, learned, conditional=model_table)
        assert check.success_probability == pytest.approx(design.reliability, abs=1e-12)
        assert check.expected_objective == pytest.approx(design.objective, abs=1e-12)
        assert check.most_probable.choice == design.choice
        assert check.objective_gap == pytest.approx(design.objective - designs[0].objective)
        assert check.converged_to_optimum == (design.choice == designs[0].choice)


@pytest.mark.parametrize("state", [LIGHTS_ON, LIGHTS_OFF])
def test_pareto_front_with_conditional_reliabilities(
    drake_machine: Machine, model_table: ConditionalReliability, state: int
) -> None:
    designs = conditional_designs(drake_machine, state, model_table)
    _assert_front_consistent(drake_machine, state, designs, model_table)
    optimum = conditional_optimum(drake_machine, model_table)[drake_machine.states[state]]
    front = pareto_front(drake_machine, state, conditional=model_table)
    assert front.max_reliability(optimum.cost) == pytest.approx(optimum.reliability, abs=1e-9)


def test_conditional_reliabilities_are_validated(
    drake_machine: Machine, model_table: ConditionalReliability
) -> None:
    for missing in [("e2", "MSD3", LIGHTS_OFF, "M1"), ("e3", "M0", LIGHTS_ON, "")]:
        table = {k: v for k, v in model_table.items() if k != missing}
        named = re.escape(repr(missing))
        with pytest.raises(ValueError, match=named):
            prism_mdp(drake_machine, LIGHTS_ON, conditional=table)
        with pytest.raises(ValueError, match=named):
            storm_optimum(drake_machine, LIGHTS_ON, conditional=table)
        with pytest.raises(ValueError, match=named):
            verify_learned(drake_machine, LIGHTS_ON, _mixed_learned(), conditional=table)
        with pytest.raises(ValueError, match=named):
            pareto_front(drake_machine, LIGHTS_ON, conditional=table)
    with pytest.raises(ValueError, match="not both"):
        prism_mdp(
            drake_machine,
            LIGHTS_ON,
            source_table(drake_machine, model_table, "M0"),
            conditional=model_table,
        )
    outside = dict(model_table)
    outside[("e5", "PI", LIGHTS_ON, "prior")] = 1.5
    with pytest.raises(ValueError, match="outside"):
        storm_optimum(drake_machine, LIGHTS_ON, conditional=outside)

"""Storm (analysis.storm): its optimum against the enumeration, with contexts, and the check of a
learned machine's DTMC against an independent exact enumeration."""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from analysis.grab_strut.reliability import conditional_table, model_predictions
from analysis.model_checking import (
    Learned,
    prism_dtmc,
    prism_mdp,
    storm_optimum,
    verify_learned,
)
from im_drake.design import enumerate_designs, optimal_design, reliabilities_in_state
from im_drake.machine import Machine
from im_drake.machine_file import load_machine, machine_from_dict
from systems.grab_strut.primitive_specs import LIGHTS_OFF, LIGHTS_ON
from systems.grab_strut.primitives import all_cases
from systems.grab_strut.scenario import GrabStrutScenario
from tests.analysis.learned_machines import (
    assert_front_consistent,
    assert_is_the_optimum,
    context_learned,
    learned_by_enumeration,
    learned_machines,
    mixed_learned,
    task_learned,
)
from tests.strategies import context_machines, machines

pytestmark = pytest.mark.drake

RANDOM = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ---------------------------------------------------------------------------------------------
# Storm's optimum against the enumeration


@pytest.mark.parametrize("per", ["event", "occurrence"])
@pytest.mark.parametrize("state", [LIGHTS_ON, LIGHTS_OFF])
@pytest.mark.parametrize("name", ["grab-strut", "grab-strut-drake-table"])
def test_storm_optimum_is_the_enumerated_optimum_on_the_shipped_machines(
    name: str, state: int, per: str
) -> None:
    machine = load_machine(name)
    storm = storm_optimum(machine, state, per=per)  # type: ignore[arg-type]
    enumerated = optimal_design(machine, state, per=per)  # type: ignore[arg-type]
    assert storm.value == pytest.approx(enumerated.objective, abs=1e-9)
    assert storm.design.choice == enumerated.choice
    assert storm.design.objective == pytest.approx(enumerated.objective, abs=1e-12)
    assert storm.states > 0 and storm.transitions >= storm.states


def test_the_drake_optimum_depends_on_the_context(drake_table: Machine) -> None:
    """Stereo with the lights on, the prior with the lights off; scoring every grasp as after
    stereo (a context-blind table) makes the prior look best with the lights on too."""
    assert storm_optimum(drake_table, LIGHTS_ON).design.label == (
        "e3(M0) e4 e1(PI) e2(MSD4) e4 e1(PI)"
    )
    assert storm_optimum(drake_table, LIGHTS_OFF).design.label == "e0 e4 e1(PI) e2(MSD1) e4 e1(PI)"
    after_m0 = {
        (e.id, a.name, s): a.reliability_in("M0" if e.context else "", s)
        for e in drake_table.events
        for a in e.algorithms
        for s in range(2)
    }
    blind = storm_optimum(drake_table, LIGHTS_ON, after_m0)
    assert blind.design.task.events[0] == "e0"
    assert blind.design.choice == optimal_design(drake_table, LIGHTS_ON, after_m0).choice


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
    assert_is_the_optimum(storm.value, storm.design, designs)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(machine=context_machines(), per=st.sampled_from(["event", "occurrence"]))
def test_storm_optimum_on_random_machines_with_contexts(machine: Machine, per: str) -> None:
    for state in range(len(machine.states)):
        designs = enumerate_designs(machine, state, per=per)  # type: ignore[arg-type]
        storm = storm_optimum(machine, state, per=per)  # type: ignore[arg-type]
        assert_is_the_optimum(storm.value, storm.design, designs)


def test_random_context_machines_have_contexts() -> None:
    """The strategy does produce contexts (so the test above exercises them)."""
    seen = []

    @settings(max_examples=40, deadline=None, database=None, derandomize=True)
    @given(machine=context_machines())
    def collect(machine: Machine) -> None:
        seen.append(machine.has_contexts)

    collect()
    assert sum(seen) >= 10


# ---------------------------------------------------------------------------------------------
# Learned machines (DTMC)


def test_converged_learned_machine_has_its_designs_j(grab_strut: Machine) -> None:
    for design in enumerate_designs(grab_strut, LIGHTS_ON)[:8]:
        learned = Learned.converged_on(grab_strut, design)
        check = verify_learned(grab_strut, LIGHTS_ON, learned)
        assert check.success_probability == pytest.approx(design.reliability, abs=1e-12)
        assert check.expected_cost == pytest.approx(design.cost, abs=1e-12)
        assert check.expected_objective == pytest.approx(design.objective, abs=1e-12)
        assert check.optimum.label == "e3(M0) e4 e1(PI) e2(MSD4) e4 e1(PI)"
        assert check.most_probable.choice == design.choice
        assert check.converged_to_optimum == (design.choice == check.optimum.choice)
        assert check.objective_gap == pytest.approx(design.objective - 0.97123125, abs=1e-12)


def test_mixed_learned_machine_and_pctl(grab_strut: Machine) -> None:
    learned = mixed_learned()
    for state in (LIGHTS_ON, LIGHTS_OFF):
        success, cost = learned_by_enumeration(grab_strut, state, learned)
        # By hand as well: without contexts, each occurrence's success is its mean reliability.
        reliability = reliabilities_in_state(grab_strut, state)
        production_p = learned.production_probabilities(grab_strut)
        algorithm_p = learned.algorithm_probabilities(grab_strut)
        by_hand = sum(
            math.prod(production_p[k] for k in task.productions)
            * math.prod(
                sum(
                    p * reliability[(e, a.name)]
                    for p, a in zip(
                        algorithm_p[(e, "")], grab_strut.event(e).algorithms, strict=True
                    )
                )
                for e in task.events
            )
            for task in grab_strut.grammar.tasks()
        )
        assert by_hand == pytest.approx(success, abs=1e-12)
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


@pytest.mark.parametrize("state", [LIGHTS_ON, LIGHTS_OFF])
def test_context_keyed_learned_drake_machine_against_enumeration(
    drake_table: Machine, state: int
) -> None:
    learned = context_learned([0.7, 0.1, 0.1, 0.1], [0.05, 0.05, 0.2, 0.7])
    success, cost = learned_by_enumeration(drake_table, state, learned)
    check = verify_learned(drake_table, state, learned)
    assert check.success_probability == pytest.approx(success, abs=1e-12)
    assert check.expected_cost == pytest.approx(cost, abs=1e-12)
    assert check.expected_objective == pytest.approx(
        1 - success + drake_table.rho * cost, abs=1e-12
    )
    assert check.optimum.choice == optimal_design(drake_table, state).choice
    assert check.most_probable.label == "e3(M1) e4 e1(PI) e2(MSD4) e4 e1(PI)"
    # The draws follow the context: swapping the two automata changes the machine's success.
    swapped = context_learned([0.05, 0.05, 0.2, 0.7], [0.7, 0.1, 0.1, 0.1])
    other = verify_learned(drake_table, state, swapped)
    assert other.success_probability == pytest.approx(
        learned_by_enumeration(drake_table, state, swapped)[0], abs=1e-12
    )
    assert abs(other.success_probability - check.success_probability) > 0.01
    assert other.most_probable.label == "e3(M1) e4 e1(PI) e2(MSD1) e4 e1(PI)"


def test_task_keyed_learned_drake_machine_against_enumeration(drake_table: Machine) -> None:
    learned = task_learned(drake_table)
    text = prism_dtmc(drake_table, LIGHTS_ON, learned)
    assert "formula task_1 = (used_0 & used_2 & used_3 & used_5);  // e3 e4 e1 e2 e4 e1" in text
    for state in (LIGHTS_ON, LIGHTS_OFF):
        success, cost = learned_by_enumeration(drake_table, state, learned)
        check = verify_learned(drake_table, state, learned)
        assert check.success_probability == pytest.approx(success, abs=1e-12)
        assert check.expected_cost == pytest.approx(cost, abs=1e-12)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), machine=context_machines())
def test_learned_dtmc_on_random_machines_with_contexts(
    data: st.DataObject, machine: Machine
) -> None:
    learned = data.draw(learned_machines(machine))
    state = data.draw(st.integers(0, len(machine.states) - 1))
    success, cost = learned_by_enumeration(machine, state, learned)
    check = verify_learned(machine, state, learned)
    assert check.success_probability == pytest.approx(success, abs=1e-9)
    assert check.expected_cost == pytest.approx(cost, abs=1e-9)
    assert check.expected_objective == pytest.approx(1 - success + machine.rho * cost, abs=1e-9)
    assert check.optimum.choice == optimal_design(machine, state).choice
    # A learned machine is a mixture of designs per occurrence, so never better than their best;
    # it is never better than the best design per event unless an event with a context occurs
    # twice in a task (see the next test). (The decision rule's optimum, which objective_gap is
    # taken to, may lie above that best: an event outside the sources that trades reliability
    # for cost is rated by its own J.)
    per_occurrence = optimal_design(machine, state, per="occurrence")
    assert check.expected_objective >= per_occurrence.objective - 1e-9
    if not _repeats_an_event_with_a_context(machine):
        best_per_event = enumerate_designs(machine, state)[0].objective
        assert check.expected_objective >= best_per_event - 1e-9


def _repeats_an_event_with_a_context(machine: Machine) -> bool:
    """Whether some task holds an event with a context twice: its occurrences may be scored in
    two contexts, where a learned machine may translate them by two algorithms and a design per
    event cannot."""
    with_context = [e.id for e in machine.events if e.context is not None]
    return any(t.events.count(e) > 1 for t in machine.grammar.tasks() for e in with_context)


REPEATED_IN_TWO_CONTEXTS = """
[machine]
name = "repeated"
rho = 0.0
[events.e1.context]
values = { after = ["m"], first = [] }
[events.e1.algorithms.A]
cost = 0.0
reliability = { first = [1.0], after = [0.0] }
[events.e1.algorithms.B]
cost = 0.0
reliability = { first = [0.0], after = [1.0] }
[events.m.algorithms.X]
cost = 0.0
reliability = [1.0]
[grammar]
start = "S"
productions = [{ lhs = "S", rhs = ["e1", "m", "e1"], p = 1.0 }]
"""
"""e1 before and after m: A succeeds only first, B only after, so every design per event fails."""


def test_the_optimum_takes_an_algorithm_per_context_value_of_a_repeated_event():
    """e1 first and after m are two automata (one per context value) to the decision rule: the
    optimum runs A first and B after, which no design with one algorithm per event can."""
    machine = machine_from_dict(tomllib.loads(REPEATED_IN_TWO_CONTEXTS))
    best = optimal_design(machine, 0)
    assert best.objective == pytest.approx(0.0)
    assert best.algorithms == ("A", "X", "B")
    assert min(d.objective for d in enumerate_designs(machine, 0)) == pytest.approx(1.0)
    assert optimal_design(machine, 0, per="occurrence").objective == pytest.approx(0.0)
    algorithms = {("e1", "", "A"): 0.5, ("e1", "", "B"): 0.5, ("m", "", "X"): 1.0}
    check = verify_learned(machine, 0, Learned({"S -> e1 m e1": 1.0}, algorithms, "event"))
    assert check.success_probability == pytest.approx(0.25)  # A first, then B
    assert check.objective_gap == pytest.approx(0.75)


SHARED_CONTEXT = """
[machine]
name = "random"
rho = 0.0
states = ["s0"]
[events.e1.algorithms.PI]
cost = 0.0
reliability = [0.8]
[events.move-arm.context]
values = { a = ["e1:PI"], none = [] }
learn = { pooled = ["a", "none"] }
[events.move-arm.algorithms.PI]
cost = 0.0
reliability = { a = [0.9], none = [0.4] }
[events."e.2".context]
values = { a = ["e1:PI"], none = [] }
[events."e.2".algorithms.PI]
cost = 0.0
reliability = { a = [0.9], none = [0.4] }
[events."e.2".algorithms.M-0]
cost = 0.0
reliability = { a = [0.9], none = [0.4] }
[grammar]
start = "N0"
productions = [
  { lhs = "N0", rhs = ["N1"], p = 0.5 },
  { lhs = "N0", rhs = ["e1", "N1"], p = 0.5 },
  { lhs = "N1", rhs = ["move-arm", "e.2"], p = 1.0 },
]
"""
"""Two events with the same context values (one PRISM variable) but their own learning pools: the
first pools both values, the second keeps them apart (found by the test above)."""


def test_learned_dtmc_of_events_sharing_a_context_variable_with_their_own_pools(
    tmp_path: Path,
) -> None:
    path = tmp_path / "shared.toml"
    path.write_text(SHARED_CONTEXT)
    machine = load_machine(path)
    learned = Learned(
        {"N0 -> N1": 0.3, "N0 -> e1 N1": 0.7, "N1 -> move-arm e.2": 1.0},
        {
            ("e1", "", "PI"): 1.0,
            ("move-arm", "pooled", "PI"): 1.0,
            ("e.2", "a", "PI"): 0.8,
            ("e.2", "a", "M-0"): 0.2,
            ("e.2", "none", "PI"): 0.1,
            ("e.2", "none", "M-0"): 0.9,
        },
        "context",
    )
    success, cost = learned_by_enumeration(machine, 0, learned)
    check = verify_learned(machine, 0, learned)
    assert check.success_probability == pytest.approx(success, abs=1e-9)
    assert check.expected_cost == pytest.approx(cost, abs=1e-9)


@RANDOM
@given(machine=context_machines(), data=st.data())
def test_converged_learned_machine_on_random_machines(
    machine: Machine, data: st.DataObject
) -> None:
    state = data.draw(st.integers(0, len(machine.states) - 1))
    designs = enumerate_designs(machine, state)
    design = data.draw(st.sampled_from(designs))
    check = verify_learned(machine, state, Learned.converged_on(machine, design))
    assert check.expected_objective == pytest.approx(design.objective, abs=1e-9)
    assert check.success_probability == pytest.approx(design.reliability, abs=1e-9)
    # the gap is to the decision rule's optimum, which may lie above the least J of the designs
    # per event, or below it (a repeated event in two contexts), never below the least per
    # occurrence
    assert check.objective_gap == pytest.approx(design.objective - check.optimum.objective)
    least = enumerate_designs(machine, state, per="occurrence")[0].objective
    assert check.optimum.objective >= least - 1e-9


def test_learned_probabilities_are_validated(drake_table: Machine) -> None:
    learned = context_learned([0.7, 0.1, 0.1, 0.1], [0.05, 0.05, 0.2, 0.7])
    unknown = Learned(
        learned.productions, {**learned.algorithms, ("e2", "M0", "MSD1"): 0.5}, "context"
    )
    with pytest.raises(ValueError, match=r"unknown \(event, key, algorithm\).*e2 \[stereo\]"):
        verify_learned(drake_table, LIGHTS_ON, unknown)
    missing = Learned(
        learned.productions,
        {k: v for k, v in learned.algorithms.items() if k != ("e2", "prior", "MSD2")},
        "context",
    )
    with pytest.raises(ValueError, match=r"automaton 'e2 \[prior\]': no probability.*MSD2"):
        prism_dtmc(drake_table, LIGHTS_ON, missing)
    bad_sum = Learned(learned.productions, {**learned.algorithms, ("e3", "", "M0"): 0.9}, "context")
    with pytest.raises(ValueError, match="automaton 'e3'.*sum to"):
        prism_dtmc(drake_table, LIGHTS_ON, bad_sum)


# ---------------------------------------------------------------------------------------------
# The Drake machine with the model-based reliabilities (a source keyed by pose source)


@pytest.fixture(scope="module")
def model_table() -> dict[tuple[str, str, int, str], float]:
    """The model-based prediction of every Drake primitive (about 10 s)."""
    predictions = model_predictions(all_cases(), GrabStrutScenario())
    machine = load_machine("grab-strut-drake")
    return conditional_table({k: m.point for k, m in predictions.items()}, machine)


def test_drake_machine_with_the_model_table(
    model_table: dict[tuple[str, str, int, str], float],
) -> None:
    machine = load_machine("grab-strut-drake")
    for state in (LIGHTS_ON, LIGHTS_OFF):
        for per in ("event", "occurrence"):
            storm = storm_optimum(machine, state, model_table, per=per)  # type: ignore[arg-type]
            designs = enumerate_designs(machine, state, model_table, per=per)  # type: ignore
            assert_is_the_optimum(storm.value, storm.design, designs)
        learned = context_learned([0.4, 0.3, 0.2, 0.1], [0.1, 0.1, 0.3, 0.5])
        success, cost = learned_by_enumeration(machine, state, learned, model_table)
        check = verify_learned(machine, state, learned, model_table)
        assert check.success_probability == pytest.approx(success, abs=1e-12)
        assert check.expected_cost == pytest.approx(cost, abs=1e-12)
        assert_front_consistent(machine, state, model_table)
    assert re.search(
        r"const double R_e2_MSD4_M0 = 0\.\d+;  // MSD4 in context M0",
        prism_mdp(machine, LIGHTS_ON, model_table),
    )

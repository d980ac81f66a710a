"""Model checking with Storm against the enumeration (analysis.model_checking), with contexts."""

from __future__ import annotations

import itertools
import json
import math
import re
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pytest
import stormpy
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from matplotlib.figure import Figure

from analysis.grab_strut.reliability import conditional_table, model_predictions
from analysis.model_checking import (
    Learned,
    most_probable_design,
    pareto_front,
    plot_pareto_front,
    prism_dtmc,
    prism_mdp,
    read_learned,
    storm_optimum,
    verify_learned,
    write_prism,
)
from im_drake.design import (
    Design,
    LearnedProbabilities,
    ReliabilitySource,
    enumerate_designs,
    evaluate_design,
    optimal_design,
    reliabilities_in_state,
)
from im_drake.hierarchy import Hierarchy
from im_drake.machine import Machine, load_machine, machine_from_dict
from systems.grab_strut.primitive_specs import LIGHTS_OFF, LIGHTS_ON
from systems.grab_strut.primitives import all_cases
from systems.grab_strut.scenario import GrabStrutScenario
from tests.strategies import context_machines, machines

pytestmark = pytest.mark.drake

RANDOM = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def grab_strut() -> Machine:
    return load_machine()


@pytest.fixture(scope="module")
def drake_table() -> Machine:
    """The shipped Drake machine with the Monte Carlo's reliabilities per pose source."""
    return load_machine("grab-strut-drake-table")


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


MSD = ("MSD1", "MSD2", "MSD3", "MSD4")


def _context_learned(prior_msd: Sequence[float], stereo_msd: Sequence[float]) -> Learned:
    """Context-keyed probabilities of the Drake machine: e2's automaton after the prior and after
    stereo (M0 and M1 pooled)."""
    algorithms = {
        ("e1", "", "PD"): 0.3,
        ("e1", "", "PI"): 0.7,
        ("e3", "", "M0"): 0.45,
        ("e3", "", "M1"): 0.55,
        **{("e2", "prior", a): p for a, p in zip(MSD, prior_msd, strict=True)},
        **{("e2", "stereo", a): p for a, p in zip(MSD, stereo_msd, strict=True)},
    }
    productions = {"S -> e3 A": 0.6, "S -> e0 A": 0.4, "B -> e2 C": 0.8, "B -> e5 C": 0.2}
    return Learned(productions, algorithms, "context")


def _task_learned(machine: Machine) -> Learned:
    """Task-keyed probabilities: each task's e2 automaton prefers another MSD."""
    algorithms: dict[tuple[str, str, str], float] = {}
    for n, task in enumerate(machine.grammar.tasks()):
        for event_id in dict.fromkeys(task.events):
            event = machine.event(event_id)
            weights = [
                1.0 + ((n + j) % len(event.algorithms)) for j in range(len(event.algorithms))
            ]
            for algorithm, w in zip(event.algorithms, weights, strict=True):
                algorithms[(event_id, str(task), algorithm.name)] = w / sum(weights)
    productions = {"S -> e3 A": 0.35, "S -> e0 A": 0.65, "B -> e2 C": 0.5, "B -> e5 C": 0.5}
    return Learned(productions, algorithms, "task")


# ---------------------------------------------------------------------------------------------
# An independent exact enumeration of a learned machine


def _occurrence_key(learned: Learned, machine: Machine, task: Any, algorithms: Sequence[str]):
    """The automaton key of each occurrence, straight from the definitions."""
    if learned.keying == "event":
        return [""] * len(task.events)
    if learned.keying == "task":
        return [str(task)] * len(task.events)
    contexts = machine.occurrence_contexts(task, algorithms)
    return [
        "" if machine.event(e).context is None else machine.event(e).context.learned[c]
        for e, c in zip(task.events, contexts, strict=True)
    ]


def _learned_by_enumeration(
    machine: Machine, state: int, learned: Learned, source: ReliabilitySource | None = None
) -> tuple[float, float]:
    """E[success], E[cost] of the learned machine: every task, and every algorithm per occurrence
    drawn from the automaton serving it, weighted by its probability and scored with each
    occurrence in its context."""
    success = cost = 0.0
    for task in machine.grammar.tasks():
        weight = math.prod(
            learned.productions.get(str(machine.grammar.productions[k]), 1.0)
            for k in task.productions
        )
        options = [[a.name for a in machine.event(e).algorithms] for e in task.events]
        for algorithms in itertools.product(*options):
            keys = _occurrence_key(learned, machine, task, algorithms)
            p = weight * math.prod(
                learned.algorithms.get((e, key, a), 1.0)
                for e, key, a in zip(task.events, keys, algorithms, strict=True)
            )
            design = evaluate_design(machine, state, task, algorithms, source)
            success += p * design.reliability
            cost += p * design.cost
    return success, cost


@st.composite
def learned_machines(draw: st.DrawFn, machine: Machine) -> Learned:
    """Random learned probabilities of ``machine``'s automata, keyed by event, task or context."""
    keying = draw(st.sampled_from(["event", "task", "context"]))
    weights = st.floats(0.01, 1.0, allow_nan=False)

    def distribution(size: int) -> list[float]:
        drawn = draw(st.lists(weights, min_size=size, max_size=size))
        return [w / sum(drawn) for w in drawn]

    productions = {}
    for x in machine.grammar.nonterminals:
        members = machine.grammar.conflict_set(x)
        for k, p in zip(members, distribution(len(members)), strict=True):
            productions[str(machine.grammar.productions[k])] = p
    algorithms = {}
    for automaton in Hierarchy(machine, keying).automata:
        event = machine.events[automaton.event]
        for a, p in zip(event.algorithms, distribution(len(event.algorithms)), strict=True):
            algorithms[(event.id, automaton.key, a.name)] = p
    return Learned(productions, algorithms, keying)  # type: ignore[arg-type]


def _assert_is_the_optimum(storm_value: float, storm_design: Design, designs: Sequence[Design]):
    """Storm's value is the least J; its design is an optimal one, the same when not tied."""
    best = designs[0]
    assert storm_value == pytest.approx(best.objective, abs=1e-9)
    assert storm_design.choice in {d.choice for d in designs}
    assert storm_design.objective == pytest.approx(best.objective, abs=1e-9)
    if sum(d.objective <= best.objective + 1e-9 for d in designs) == 1:
        assert storm_design.choice == best.choice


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
        assert "ctx_" not in text  # no context, no context variable
    assert "const double R_e2_MSD4 = 0.95;" in mdp_path.read_text()
    assert "const double R_e0_rough_prior = 0.4;" in mdp_path.read_text()
    assert prism_mdp(grab_strut, LIGHTS_OFF).count("mdp\n") == 1
    assert "\ndtmc\n" in prism_dtmc(grab_strut, LIGHTS_OFF, _mixed_learned())


def test_context_constants_and_their_selection(drake_table: Machine) -> None:
    text = prism_mdp(drake_table, LIGHTS_ON)
    lines = text.splitlines()
    # One constant per (event, algorithm, context value), with the machine file's value ...
    assert "const double R_e2_MSD4_prior = 0.36;  // MSD4 in context prior" in lines
    assert "const double R_e2_MSD4_M1 = 0.94;  // MSD4 in context M1" in lines
    assert "const double R_e5_PI_M0 = 0.56;  // PI in context M0" in lines
    assert not any(line.startswith("const double R_e2_MSD4 =") for line in lines)
    # ... selected by one variable shared by both grasps, which e0 and e3 set when they run.
    assert (
        "formula R_e2_MSD4 = (ctx_e2=1 ? R_e2_MSD4_M0 : (ctx_e2=2 ? R_e2_MSD4_M1 : "
        "R_e2_MSD4_prior));"
    ) in lines
    assert (
        "formula R_e5_PI = (ctx_e2=1 ? R_e5_PI_M0 : (ctx_e2=2 ? R_e5_PI_M1 : R_e5_PI_prior));"
        in (lines)
    )
    assert "  ctx_e2 : [0..2] init 0;  // context value of e2, e5: 0 = prior, 1 = M0, 2 = M1" in (
        lines
    )
    e3_m1 = next(line for line in lines if line.endswith("// S -> e3 A: e3(M1)"))
    assert e3_m1.count("(ctx_e2'=2)") == 2  # success and failure
    e0 = next(line for line in lines if line.endswith("// S -> e0 A: e0(rough-prior)"))
    assert e0.count("(ctx_e2'=0)") == 2
    assert sum("ctx_e2'" in line for line in lines) == 3  # only the sources set it
    # The other state's text differs in the constants only.
    other = prism_mdp(drake_table, LIGHTS_OFF).splitlines()
    changed = [a for a, b in zip(lines, other, strict=True) if a != b]
    assert all(line.startswith(("// MDP of", "const double R_")) for line in changed)


def test_invalid_arguments_are_reported(grab_strut: Machine, drake_table: Machine) -> None:
    with pytest.raises(ValueError, match="per must be"):
        prism_mdp(grab_strut, LIGHTS_ON, per="task")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rho must be"):
        prism_mdp(grab_strut, LIGHTS_ON, rho=-1.0)
    table = {
        (e.id, a.name, s, c): a.reliability_in(c, s)
        for e in drake_table.events
        for a in e.algorithms
        for c in e.context_values
        for s in range(2)
    }
    missing = {k: v for k, v in table.items() if k != ("e2", "MSD3", LIGHTS_ON, "M1")}
    named = "event 'e2', algorithm 'MSD3', context 'M1' in state 0"
    for check in (prism_mdp, storm_optimum, pareto_front):
        with pytest.raises(ValueError, match=named):
            check(drake_table, LIGHTS_ON, missing)
    with pytest.raises(ValueError, match=named):
        verify_learned(drake_table, LIGHTS_ON, _mixed_learned(), missing)
    outside = dict(table)
    outside[("e5", "PI", LIGHTS_ON, "prior")] = 1.5
    with pytest.raises(ValueError, match="outside"):
        storm_optimum(drake_table, LIGHTS_ON, outside)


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
    _assert_is_the_optimum(storm.value, storm.design, designs)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(machine=context_machines(), per=st.sampled_from(["event", "occurrence"]))
def test_storm_optimum_on_random_machines_with_contexts(machine: Machine, per: str) -> None:
    for state in range(len(machine.states)):
        designs = enumerate_designs(machine, state, per=per)  # type: ignore[arg-type]
        storm = storm_optimum(machine, state, per=per)  # type: ignore[arg-type]
        _assert_is_the_optimum(storm.value, storm.design, designs)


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
        success, cost = _learned_by_enumeration(grab_strut, state, Learned.per_event(learned))
        # By hand as well: without contexts, each occurrence's success is its mean reliability.
        reliability = reliabilities_in_state(grab_strut, state)
        production_p = learned.production_probabilities(grab_strut)
        algorithm_p = learned.algorithm_probabilities(grab_strut)
        by_hand = sum(
            math.prod(production_p[k] for k in task.productions)
            * math.prod(
                sum(
                    p * reliability[(e, a.name)]
                    for p, a in zip(algorithm_p[e], grab_strut.event(e).algorithms, strict=True)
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
    learned = _context_learned([0.7, 0.1, 0.1, 0.1], [0.05, 0.05, 0.2, 0.7])
    success, cost = _learned_by_enumeration(drake_table, state, learned)
    check = verify_learned(drake_table, state, learned)
    assert check.success_probability == pytest.approx(success, abs=1e-12)
    assert check.expected_cost == pytest.approx(cost, abs=1e-12)
    assert check.expected_objective == pytest.approx(
        1 - success + drake_table.rho * cost, abs=1e-12
    )
    assert check.optimum.choice == optimal_design(drake_table, state).choice
    assert check.most_probable.label == "e3(M1) e4 e1(PI) e2(MSD4) e4 e1(PI)"
    # The draws follow the context: swapping the two automata changes the machine's success.
    swapped = _context_learned([0.05, 0.05, 0.2, 0.7], [0.7, 0.1, 0.1, 0.1])
    other = verify_learned(drake_table, state, swapped)
    assert other.success_probability == pytest.approx(
        _learned_by_enumeration(drake_table, state, swapped)[0], abs=1e-12
    )
    assert abs(other.success_probability - check.success_probability) > 0.01
    assert other.most_probable.label == "e3(M1) e4 e1(PI) e2(MSD1) e4 e1(PI)"


def test_task_keyed_learned_drake_machine_against_enumeration(drake_table: Machine) -> None:
    learned = _task_learned(drake_table)
    text = prism_dtmc(drake_table, LIGHTS_ON, learned)
    assert "formula task_1 = (used_0 & used_2 & used_3 & used_5);  // e3 e4 e1 e2 e4 e1" in text
    for state in (LIGHTS_ON, LIGHTS_OFF):
        success, cost = _learned_by_enumeration(drake_table, state, learned)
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
    success, cost = _learned_by_enumeration(machine, state, learned)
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
    success, cost = _learned_by_enumeration(machine, 0, learned)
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
    check = verify_learned(machine, state, LearnedProbabilities.converged_on(machine, design))
    assert check.expected_objective == pytest.approx(design.objective, abs=1e-9)
    assert check.success_probability == pytest.approx(design.reliability, abs=1e-9)
    # the gap is to the decision rule's optimum, which may lie above the least J of the designs
    # per event, or below it (a repeated event in two contexts), never below the least per
    # occurrence
    assert check.objective_gap == pytest.approx(design.objective - check.optimum.objective)
    least = enumerate_designs(machine, state, per="occurrence")[0].objective
    assert check.optimum.objective >= least - 1e-9


def test_learned_probabilities_are_validated(drake_table: Machine) -> None:
    learned = _context_learned([0.7, 0.1, 0.1, 0.1], [0.05, 0.05, 0.2, 0.7])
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
# Reading a learn output's summary.json


def _summary(machine: Machine, sets: dict[str, Learned]) -> dict:
    """A summary.json as `learn` writes it: decisions labelled ``e2``, ``e2 [key]`` (context
    keying) or ``e2 @ <task>`` (task keying)."""
    final = {}
    for name, learned in sets.items():
        rows = [
            {
                "level": "organization",
                "decision": p.lhs,
                "alternative": str(p),
                "probability": learned.productions.get(str(p), 1.0),
            }
            for p in machine.grammar.productions
        ]
        for (event, key, algorithm), probability in learned.algorithms.items():
            label = (
                event
                if not key
                else f"{event} @ {key}"
                if learned.keying == "task"
                else (f"{event} [{key}]")
            )
            rows.append(
                {
                    "level": "coordination",
                    "decision": label,
                    "alternative": algorithm,
                    "probability": probability,
                }
            )
        final[name] = rows
    return {"machine": {"name": machine.name}, "final": final}


def test_read_learned_takes_each_keying_off_the_labels(
    drake_table: Machine, tmp_path: Path
) -> None:
    on = _context_learned([0.7, 0.1, 0.1, 0.1], [0.05, 0.05, 0.2, 0.7])
    off = _context_learned([0.25, 0.25, 0.25, 0.25], [0.1, 0.2, 0.3, 0.4])
    with_singletons = {
        **on.algorithms,
        ("e0", "", "rough-prior"): 1.0,
        ("e4", "", "Paul"): 1.0,
        ("e5", "prior", "PI"): 1.0,
        ("e5", "stereo", "PI"): 1.0,
    }
    on = Learned(on.productions, with_singletons, "context")
    path = tmp_path / "summary.json"
    path.write_text(json.dumps(_summary(drake_table, {"lights-on": on, "lights-off": off})))
    summary = json.loads(path.read_text())
    assert {row["decision"] for row in summary["final"]["lights-on"]} >= {"e2 [stereo]", "e1"}
    learned = read_learned(path, drake_table)
    assert learned[LIGHTS_ON].keying == "context" and learned[LIGHTS_OFF].keying == "context"
    assert dict(learned[LIGHTS_ON].algorithms) == with_singletons
    assert learned[LIGHTS_OFF].algorithms[("e2", "stereo", "MSD3")] == 0.3
    task = _task_learned(drake_table)
    path.write_text(json.dumps(_summary(drake_table, {"shared": task})))
    shared = read_learned(path, drake_table)
    assert shared[LIGHTS_ON] == shared[LIGHTS_OFF]
    assert shared[LIGHTS_ON].keying == "task"
    assert dict(shared[LIGHTS_ON].algorithms) == dict(task.algorithms)
    event = Learned.per_event(_mixed_learned())
    path.write_text(json.dumps(_summary(drake_table, {"shared": event})))
    assert read_learned(path, drake_table)[LIGHTS_ON].keying == "event"


def test_read_learned_reports_what_is_wrong(drake_table: Machine, tmp_path: Path) -> None:
    path = tmp_path / "summary.json"
    good = _summary(drake_table, {"shared": Learned.per_event(_mixed_learned())})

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
    learned = _context_learned([0.7, 0.1, 0.1, 0.1], [0.05, 0.05, 0.2, 0.7])
    prior_first = Learned(
        {**learned.productions, "S -> e0 A": 0.6, "S -> e3 A": 0.4}, learned.algorithms, "context"
    )
    assert most_probable_design(drake_table, LIGHTS_ON, learned).label == (
        "e3(M1) e4 e1(PI) e2(MSD4) e4 e1(PI)"
    )
    assert most_probable_design(drake_table, LIGHTS_ON, prior_first).label == (
        "e0 e4 e1(PI) e2(MSD1) e4 e1(PI)"
    )


# ---------------------------------------------------------------------------------------------
# Pareto front


def _assert_front_consistent(
    machine: Machine, state: int, source: ReliabilitySource | None = None
) -> None:
    """Storm's front against the enumerated designs, and the J-optimal design on it."""
    designs = enumerate_designs(machine, state, source)
    front = pareto_front(machine, state, source)
    assert list(front.cost) == sorted(front.cost)
    assert all(b > a for a, b in zip(front.reliability[:-1], front.reliability[1:], strict=True))
    for cost, reliability in zip(front.cost, front.reliability, strict=True):
        assert any(
            abs(d.cost - cost) <= 1e-9 and abs(d.reliability - reliability) <= 1e-9 for d in designs
        ), f"front vertex (C={cost}, R={reliability}) is no enumerated design"
    for d in designs:
        assert front.covers(d.reliability, d.cost), f"{d} lies above the front"
    # The J-optimal design minimises a linear function, so it lies on the front.
    optimum = designs[0]
    assert front.max_reliability(optimum.cost) == pytest.approx(optimum.reliability, abs=1e-9)
    vertex_best = min(
        1 - r + machine.rho * c for c, r in zip(front.cost, front.reliability, strict=True)
    )
    assert vertex_best == pytest.approx(optimum.objective, abs=1e-9)


@pytest.mark.parametrize("state", [LIGHTS_ON, LIGHTS_OFF])
@pytest.mark.parametrize("name", ["grab-strut", "grab-strut-drake-table"])
def test_pareto_front_matches_enumeration(name: str, state: int) -> None:
    _assert_front_consistent(load_machine(name), state)


def test_pareto_front_of_lights_on(grab_strut: Machine, drake_table: Machine) -> None:
    front = pareto_front(grab_strut, LIGHTS_ON)
    assert front.cost.tolist() == pytest.approx([0.3, 0.7, 0.9])
    assert front.reliability.tolist() == pytest.approx(
        [0.4 * 0.95**2 * 0.65, 0.85 * 0.95**3, 0.95**4]
    )
    assert front.max_reliability(0.1) == -math.inf
    # With contexts: the prior's best grasp, then stereo's (each in its own context).
    drake = pareto_front(drake_table, LIGHTS_ON)
    assert drake.cost.tolist() == pytest.approx([0.3, 0.4, 0.7, 0.9])
    assert drake.reliability.tolist() == pytest.approx([0.11, 0.57, 0.83 * 0.94, 0.93 * 0.94])


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(machine=context_machines(), data=st.data())
def test_pareto_front_on_random_machines_with_contexts(
    machine: Machine, data: st.DataObject
) -> None:
    _assert_front_consistent(machine, data.draw(st.integers(0, len(machine.states) - 1)))


def test_plot_marks_the_optimal_design(grab_strut: Machine) -> None:
    designs = enumerate_designs(grab_strut, LIGHTS_ON)
    ax = Figure().add_subplot()
    returned = plot_pareto_front(pareto_front(grab_strut, LIGHTS_ON), designs, grab_strut.rho, ax)
    assert returned is ax
    assert [t.get_text() for t in ax.texts] == ["e3(M0) e4 e1(PI) e2(MSD4) e4 e1(PI)"]
    assert any("J = 0.971" in t.get_text() for t in ax.get_legend().get_texts())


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
            _assert_is_the_optimum(storm.value, storm.design, designs)
        learned = _context_learned([0.4, 0.3, 0.2, 0.1], [0.1, 0.1, 0.3, 0.5])
        success, cost = _learned_by_enumeration(machine, state, learned, model_table)
        check = verify_learned(machine, state, learned, model_table)
        assert check.success_probability == pytest.approx(success, abs=1e-12)
        assert check.expected_cost == pytest.approx(cost, abs=1e-12)
        _assert_front_consistent(machine, state, model_table)
    assert re.search(
        r"const double R_e2_MSD4_M0 = 0\.\d+;  // MSD4 in context M0",
        prism_mdp(machine, LIGHTS_ON, model_table),
    )


def test_most_probable_design_reads_later_occurrences_with_their_own_algorithms() -> None:
    """A context whose source has other algorithms than the event read before it (found by
    hypothesis): the design walk pads later occurrences with their own events' algorithms."""
    from analysis.model_checking import Learned
    from im_drake.machine import parse_machine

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

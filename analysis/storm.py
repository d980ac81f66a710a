"""Storm's checks of the PRISM models of :mod:`analysis.prism` (stormpy).

:func:`storm_optimum` builds a machine's MDP and computes ``R{"J"}min=? [F "done"]`` with the
optimal scheduler, decoded into a design (the enumeration's optimum, up to ties);
:func:`verify_learned` builds a learned machine's DTMC and computes its success probability,
expected cost and J and any PCTL property. :func:`build_model` is the one place a PRISM text
becomes a Storm model (also for :mod:`analysis.pareto`).

All checks use Storm's exact (rational) engine: the models are small and acyclic, and the results
are then exact up to the decimal constants written in the PRISM text.
"""

from __future__ import annotations

import json
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import stormpy

from analysis.prism import RUN, Encoding, check_rho, dtmc_text, mdp_text, write_prism
from im_drake.design import (
    TIE_TOLERANCE,
    Design,
    Per,
    ReliabilitySource,
    conditional_reliabilities,
    evaluate_design,
    optimal_design,
)
from im_drake.learned import Learned, most_probable_design
from im_drake.machine import Machine

MINIMAL_J = 'R{"J"}min=? [F "done"]'
SUCCESS_PROBABILITY = 'P=? [F "success"]'
EXPECTED_COST = 'R{"cost"}=? [F "done"]'
EXPECTED_J = 'R{"J"}=? [F "done"]'


def build_model(text: str) -> tuple[Any, Any]:
    """Parse PRISM text and build Storm's exact sparse model with valuations, labels, rewards."""
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / "machine.prism"
        path.write_text(text, encoding="utf-8")
        program = stormpy.parse_prism_program(str(path))
    options = stormpy.BuilderOptions()
    options.set_build_state_valuations()
    options.set_build_choice_labels()
    options.set_build_all_reward_models()
    options.set_build_all_labels()
    return program, stormpy.build_model[stormpy.Rational](program, options=options)


def _check(program: Any, model: Any, formula: str, *, scheduler: bool = False) -> Any:
    prop = stormpy.parse_properties(formula, program)[0]
    return stormpy.model_checking(
        model, prop, only_initial_states=True, extract_scheduler=scheduler
    )


def _valuation(model: Any, state: int) -> dict[str, Any]:
    return json.loads(str(model.state_valuations.to_json(state)))


@dataclass(frozen=True)
class StormOptimum:
    """Storm's minimal expected J and the design its optimal scheduler chooses.

    Among designs tied at the optimum, Storm may choose another than the enumeration's tie rule
    (first in file order); ``design.objective`` is then the same. ``seconds`` covers writing,
    parsing, building and checking the model.
    """

    value: float
    design: Design
    states: int
    transitions: int
    seconds: float


def _decode_scheduler(
    machine: Machine,
    state_index: int,
    source: ReliabilitySource | None,
    rho: float,
    encoding: Encoding,
    model: Any,
    scheduler: Any,
) -> Design:
    """Follow the scheduler through the derive and choose phases, read the design off the state
    and score it (each occurrence in its own context)."""
    current = model.initial_states[0]
    matrix = model.transition_matrix
    while _valuation(model, current)["phase"] < RUN:
        choice = scheduler.get_choice(current).get_deterministic_choice()
        row = matrix.get_row_group_start(current) + choice
        successors = [entry.column for entry in matrix.get_row(row)]
        if len(successors) != 1:
            raise RuntimeError(f"the derive/choose phases must be deterministic, got {successors}")
        current = successors[0]
    valuation = _valuation(model, current)
    grammar = machine.grammar
    used = []
    symbol: str | None = grammar.start
    while symbol is not None:
        k = grammar.conflict_set(symbol)[valuation[encoding.choice_variable[symbol]] - 1]
        used.append(k)
        symbol = encoding.tail[k]
    task = next(t for t in grammar.tasks() if t.productions == tuple(used))
    algorithms = []
    for k in task.productions:
        for j, _ in enumerate(encoding.words[k]):
            slot = encoding.slot_of[(k, j)]
            algorithms.append(slot.event.algorithms[valuation[slot.variable] - 1].name)
    return evaluate_design(machine, state_index, task, algorithms, source, rho=rho)


def storm_optimum(
    machine: Machine,
    state: str | int,
    source: ReliabilitySource | None = None,
    *,
    per: Per = "event",
    rho: float | None = None,
) -> StormOptimum:
    """Storm's ``R{"J"}min=? [F "done"]`` on the MDP, with its scheduler decoded into a design:
    :func:`im_drake.design.optimal_design`'s design (up to ties), each occurrence scored in its
    context."""
    weight = check_rho(machine, rho)
    started = time.perf_counter()
    state_index = machine.state_index(state)
    reliabilities = conditional_reliabilities(machine, state_index, source)
    encoding = Encoding(machine, "MDP", per)
    program, model = build_model(mdp_text(encoding, state_index, reliabilities, per, weight))
    result = _check(program, model, MINIMAL_J, scheduler=True)
    value = float(result.get_value(model.initial_states[0]))
    seconds = time.perf_counter() - started
    design = _decode_scheduler(
        machine, state_index, source, weight, encoding, model, result.get_scheduler()
    )
    return StormOptimum(value, design, model.nr_states, model.nr_transitions, seconds)


def storm_optima_kept(
    machine: Machine, source: ReliabilitySource, folder: Path
) -> tuple[list[str], dict[str, dict[str, Any]]]:
    """Storm's optimum of every state on ``source``, each state's MDP kept in ``folder`` as
    ``<machine>-<state>.prism``: the files' names and, per state, the design, J and R (what
    ``analyze`` writes into ``optimum.json``)."""
    names, optima = [], {}
    for index, state in enumerate(machine.states):
        name = f"{machine.name}-{state}.prism"
        write_prism(folder / name, machine, index, source)
        names.append(name)
        storm = storm_optimum(machine, index, source)
        optima[state] = {
            "design": storm.design.label,
            "J": storm.value,
            "R": storm.design.reliability,
        }
    return names, optima


@dataclass(frozen=True)
class LearnedVerification:
    """What Storm computes for a learned machine's DTMC, against the enumerated optimum.

    ``properties`` holds each requested PCTL property's result: a bool for a bounded property
    (``P>=0.7 [F "success"]``), a float for a query (``P=? [...]``).
    """

    success_probability: float
    expected_cost: float
    expected_objective: float
    most_probable: Design
    optimum: Design
    properties: dict[str, bool | float]
    states: int
    transitions: int

    @property
    def converged_to_optimum(self) -> bool:
        """True when the learned machine's most probable design is as good as the optimum."""
        return self.most_probable.objective <= self.optimum.objective + TIE_TOLERANCE

    @property
    def objective_gap(self) -> float:
        """Expected J of the learned machine minus the optimal design's J (the decision rule's,
        :func:`im_drake.design.optimal_design`): >= 0 up to rounding, except where an event
        outside the context sources trades reliability for cost so that a design the rule does
        not take has a lower J (the rule rates such an event by its own J); it is never below
        the optimum per occurrence."""
        return self.expected_objective - self.optimum.objective


def verify_learned(
    machine: Machine,
    state: str | int,
    learned: Learned,
    source: ReliabilitySource | None = None,
    *,
    properties: Sequence[str] = (),
    rho: float | None = None,
) -> LearnedVerification:
    """Check the learned machine's DTMC with Storm: success probability, expected cost and J, and
    the given PCTL properties, next to the learned machine's most probable design
    (:func:`most_probable_design`) and the enumeration's optimum per event (what the HLSA
    converges to, but for an event with a context that occurs twice in a task: see
    :attr:`LearnedVerification.objective_gap`); every occurrence is scored in its own context."""
    weight = check_rho(machine, rho)
    state_index = machine.state_index(state)
    reliabilities = conditional_reliabilities(machine, state_index, source)
    program, model = build_model(dtmc_text(machine, state_index, reliabilities, learned, weight))
    initial = model.initial_states[0]

    def value(formula: str) -> bool | float:
        result = _check(program, model, formula)
        if result.is_qualitative():
            return bool(result[initial])
        return float(result.get_value(initial))

    return LearnedVerification(
        success_probability=float(value(SUCCESS_PROBABILITY)),
        expected_cost=float(value(EXPECTED_COST)),
        expected_objective=float(value(EXPECTED_J)),
        most_probable=most_probable_design(machine, state_index, learned, source, rho=weight),
        optimum=optimal_design(machine, state_index, source, rho=weight),
        properties={formula: value(formula) for formula in properties},
        states=model.nr_states,
        transitions=model.nr_transitions,
    )

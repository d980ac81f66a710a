"""``im-drake verify`` as a library call: :func:`verify` checks a machine with reliabilities in
each environment state and returns a :class:`VerifyReport` (Storm's optimum beside the
enumeration, the reliability-cost Pareto front, optionally a learned machine as a DTMC), which
the CLI writes (:meth:`VerifyReport.files`, :meth:`VerifyReport.record`,
:meth:`VerifyReport.figure`) and prints (:func:`print_verify`) and a notebook can read."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from matplotlib.figure import Figure

from analysis.pareto import ParetoFront, pareto_front, plot_pareto_front
from analysis.prism import prism_dtmc, prism_mdp
from analysis.storm import LearnedVerification, StormOptimum, storm_optimum, verify_learned
from im_drake.design import TIE_TOLERANCE, Design, enumerate_designs
from im_drake.learned import Learned
from im_drake.machine import Machine
from im_drake.publish import file_stems


@dataclass(frozen=True)
class StateVerification:
    """One environment state's checks: the enumerated designs (best first), Storm's optimum, the
    Pareto front, the PRISM texts and, with a learned machine, its DTMC check."""

    index: int
    name: str
    designs: list[Design]
    storm: StormOptimum
    front: ParetoFront
    prism: str
    learned: LearnedVerification | None = None
    learned_keying: str | None = None
    prism_learned: str | None = None

    @property
    def optimum(self) -> Design:
        """The enumeration's optimum."""
        return self.designs[0]

    @property
    def storm_same_design(self) -> bool:
        return self.storm.design.choice == self.optimum.choice

    @property
    def storm_agrees(self) -> bool:
        """Storm's value is the enumeration's and its design tied with the optimum."""
        tied = abs(self.storm.design.objective - self.optimum.objective) <= TIE_TOLERANCE
        return abs(self.storm.value - self.optimum.objective) <= 1e-9 and tied

    @property
    def optimum_on_front(self) -> bool:
        optimum = self.optimum
        return bool(abs(self.front.max_reliability(optimum.cost) - optimum.reliability) <= 1e-9)


@dataclass(frozen=True)
class VerifyReport:
    """What :func:`verify` found, per state (see :class:`StateVerification`)."""

    machine: Machine
    source: str
    """Where the machine came from (its file or shipped name)."""
    states: list[StateVerification]
    learned_summary: Path | None = None

    @property
    def contexts(self) -> dict[str, list[str]]:
        """The context values of every event that declares a context."""
        return {e.id: list(e.context_values) for e in self.machine.events if e.context is not None}

    def file_name(self, state: str, suffix: str) -> str:
        """A state's file name: capped and distinct (:func:`im_drake.publish.file_stems`)."""
        stems = file_stems(self.machine.name, self.machine.states)
        return dict(zip(self.machine.states, stems, strict=True))[state] + suffix

    def files(self) -> dict[str, str]:
        """The PRISM texts by file name: each state's MDP and, with a learned machine, its DTMC."""
        texts = {}
        for state in self.states:
            texts[self.file_name(state.name, ".prism")] = state.prism
            if state.prism_learned is not None:
                texts[self.file_name(state.name, "-learned.prism")] = state.prism_learned
        return texts

    def record(self) -> dict:
        """The report as ``verify.json`` holds it."""
        machine = self.machine
        return {
            "machine": {
                "name": machine.name,
                "file": self.source,
                "rho": machine.rho,
                "states": list(machine.states),
                "contexts": self.contexts,
            },
            "learned": None if self.learned_summary is None else str(self.learned_summary),
            "states": {state.name: self._state_record(state) for state in self.states},
        }

    def _state_record(self, state: StateVerification) -> dict:
        storm = state.storm
        record: dict = {
            "enumeration": design_record(state.optimum),
            "storm": {
                "J": storm.value,
                "design": design_record(storm.design),
                "same_design": state.storm_same_design,
                "agrees": state.storm_agrees,
                "states": storm.states,
                "transitions": storm.transitions,
                "seconds": storm.seconds,
            },
            "pareto": {
                "cost": state.front.cost.tolist(),
                "reliability": state.front.reliability.tolist(),
                "optimum_on_front": state.optimum_on_front,
            },
            "prism": self.file_name(state.name, ".prism"),
        }
        check = state.learned
        if check is not None:
            record["learned"] = {
                "keying": state.learned_keying,
                "success_probability": check.success_probability,
                "expected_cost": check.expected_cost,
                "expected_J": check.expected_objective,
                "J_gap": check.objective_gap,
                "most_probable": design_record(check.most_probable),
                "converged_to_optimum": check.converged_to_optimum,
                "states": check.states,
            }
            record["prism_learned"] = self.file_name(state.name, "-learned.prism")
        return record

    def figure(self) -> Figure:
        """The Pareto front of every state, side by side (``pareto.png``)."""
        figure = Figure(figsize=(5.5 * len(self.states), 4.2), layout="constrained")
        axes = figure.subplots(1, len(self.states), squeeze=False)[0]
        for ax, state in zip(axes, self.states, strict=True):
            plot_pareto_front(state.front, state.designs, self.machine.rho, ax)
            ax.set_title(f"{_shortened(self.machine.name)}, {_shortened(state.name)}")
        return figure


def design_record(design: Design) -> dict:
    """A design as ``verify.json`` holds it."""
    return {
        "design": design.label,
        "task": design.task_string,
        "algorithms": list(design.algorithms),
        "reliability": design.reliability,
        "cost": design.cost,
        "J": design.objective,
    }


def verify(
    machine: Machine,
    states: Sequence[int],
    learned: dict[int, Learned] | None = None,
    source: str = "",
    learned_summary: Path | None = None,
) -> VerifyReport:
    """Check ``machine`` (with reliabilities) in each of ``states`` (indices): the enumeration's
    optimum, Storm's (R{"J"}min=? [F "done"]), the Pareto front and, with ``learned`` (per state
    index, :func:`im_drake.learned.read_learned`), the learned machine as a DTMC."""
    checked = []
    for index in states:
        check = None if learned is None else verify_learned(machine, index, learned[index])
        checked.append(
            StateVerification(
                index=index,
                name=machine.states[index],
                designs=enumerate_designs(machine, index),
                storm=storm_optimum(machine, index),
                front=pareto_front(machine, index),
                prism=prism_mdp(machine, index),
                learned=check,
                learned_keying=None if learned is None else learned[index].keying,
                prism_learned=None
                if learned is None
                else prism_dtmc(machine, index, learned[index]),
            )
        )
    return VerifyReport(machine, source, checked, learned_summary)


def print_verify(report: VerifyReport) -> None:
    """The short table ``im-drake verify`` prints."""
    machine = report.machine
    width = max(len(state.name) for state in report.states) + 2
    contexts = report.contexts
    where = f", per context value for {', '.join(contexts)}" if contexts else ""
    print(f"{machine.name} (rho = {machine.rho:g}): reliabilities from the machine file{where}")
    print()
    print('optimum per state: the enumeration against Storm\'s R{"J"}min=? [F "done"]')
    print(f"  {'state':<{width}}{'J enum':>10}{'J Storm':>10}  {'Storm':<11}{'states':>7}  design")
    for state in report.states:
        verdict = "same" if state.storm_same_design else "tied" if state.storm_agrees else "DIFFERS"
        print(
            f"  {state.name:<{width}}{state.optimum.objective:>10.6f}{state.storm.value:>10.6f}  "
            f"{verdict:<11}{state.storm.states:>7}  {state.optimum.label}"
        )
    if report.learned_summary is not None:
        _print_learned(report, width)
    print()
    print("reliability-cost Pareto front (Storm): vertices C -> R; the J-optimal design on it?")
    for state in report.states:
        vertices = ", ".join(
            f"{c:.3g} -> {r:.3f}"
            for c, r in zip(
                state.front.cost.tolist(), state.front.reliability.tolist(), strict=True
            )
        )
        on_front = "yes" if state.optimum_on_front else "NO"
        print(f"  {state.name:<{width}}{vertices}; optimum on the front: {on_front}")


def _print_learned(report: VerifyReport, width: int) -> None:
    keying = {state.learned_keying for state in report.states}
    print()
    print(
        f"learned machine ({report.learned_summary}, automata keyed by "
        f"{', '.join(sorted(k for k in keying if k))}) as a DTMC"
    )
    print(
        f"  {'state':<{width}}{'P(success)':>11}{'E[cost]':>9}{'E[J]':>8}{'J*':>8}"
        f"{'E[J]-J*':>9}  most probable design"
    )
    for state in report.states:
        check = state.learned
        assert check is not None
        print(
            f"  {state.name:<{width}}{check.success_probability:>11.4f}"
            f"{check.expected_cost:>9.4f}{check.expected_objective:>8.4f}"
            f"{state.optimum.objective:>8.4f}{check.objective_gap:>9.4f}  "
            f"{check.most_probable.label}"
        )


def _shortened(name: str, width: int = 60) -> str:
    """``name`` cut to ``width`` characters (ending in "..."), for a figure's title."""
    return name if len(name) <= width else name[: width - 3] + "..."

"""What an experiment writes: ``curves.csv``, ``summary.json`` and (optionally) ``runs.npz``.

``curves.csv`` is tidy, one row per (iteration, automata set, alternative), columns
``iteration, state, level, decision, alternative, probability, probability_se, cost, cost_se``:
``iteration`` counts from 1 (values after that iteration's updates), ``state`` is the state whose
automata the row belongs to (``shared`` when the machine does not observe the state), ``decision``
the event id or the conflict set's left-hand side, ``alternative`` the algorithm or the production
(``S -> e3 A``), ``cost`` the estimated J; means over runs with standard errors.
"""

from __future__ import annotations

import csv
import io
import json
import platform
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from im_drake.design import Design, design_label
from im_drake.experiment import ExperimentResult
from im_drake.hierarchy import hierarchy_of
from im_drake.learned import Learned, most_probable_design

CSV_COLUMNS = (
    "iteration",
    "state",
    "level",
    "decision",
    "alternative",
    "probability",
    "probability_se",
    "cost",
    "cost_se",
)


def write_curves(result: ExperimentResult, path: Path) -> None:
    """Write the tidy curves CSV (see the module docstring)."""
    iterations, _, n_sets, width = result.mean.shape
    labels = [_csv_fields(a.level, a.decision, a.name) for a in result.alternatives]
    # one %-template per automata set (the iteration left as a placeholder), filled by one
    # formatting of all its numbers: '%.6g' writes what format(x, '.6g') writes
    templates = [
        "".join(
            f"\x00,{_escaped(_csv_fields(name))},{_escaped(label)},%.6g,%.6g,%.6g,%.6g\r\n"
            for label in labels
        )
        for name in result.set_names
    ]
    with path.open("w", newline="", encoding="utf-8") as handle:
        csv.writer(handle).writerow(CSV_COLUMNS)
        for t in range(iterations):
            for s, template in enumerate(templates):
                mean, se = result.mean[t, :, s], result.se[t, :, s]
                numbers = np.stack([mean[0], se[0], mean[1], se[1]], axis=1).ravel().tolist()
                handle.write(template.replace("\x00", str(t + 1)) % tuple(numbers))


def _escaped(text: str) -> str:
    """``text`` as it must stand in a %-template to be written as it is."""
    return text.replace("%", "%%")


def _csv_fields(*fields: str) -> str:
    """``fields`` as :func:`csv.writer` writes them in a row (quoted where needed), without the
    line end."""
    buffer = io.StringIO()
    csv.writer(buffer).writerow(fields)
    return buffer.getvalue().removesuffix("\r\n")


@dataclass(frozen=True)
class Phase:
    """Iterations ``first..last`` (from 1) spent in environment ``state``."""

    first: int
    last: int
    state: int


def phases(result: ExperimentResult) -> list[Phase]:
    """The schedule's phases within the experiment's iterations."""
    iterations = result.settings.iterations
    changes = [
        (first, state) for first, state in result.settings.schedule.changes if first <= iterations
    ]
    ends = [first - 1 for first, _ in changes[1:]] + [iterations]
    return [Phase(first, last, state) for (first, state), last in zip(changes, ends, strict=True)]


def learned_probabilities(result: ExperimentResult, iteration: int, state: int) -> Learned:
    """Mean probabilities over runs after ``iteration`` of the automata of ``state``'s set, keyed
    as the run keyed its Coordination automata (by event, task or context)."""
    state_set = state if result.settings.observed else 0
    probability = result.mean[iteration - 1, 0, state_set]
    pairs = list(zip(probability, result.alternatives, strict=True))
    productions = {a.name: float(p) for p, a in pairs if a.level == "organization"}
    algorithms = {(a.event, a.key, a.name): float(p) for p, a in pairs if a.level == "coordination"}
    return Learned(productions, algorithms, result.settings.coordination)


@dataclass(frozen=True)
class PhaseReport:
    """At the end of a phase: the off-line optimum of its state against the most probable design."""

    phase: Phase
    optimum: Design | None
    learned: Design | None

    @property
    def agrees(self) -> bool | None:
        if self.optimum is None or self.learned is None:
            return None
        return self.optimum.label == self.learned.label


_last_reports: list[tuple[ExperimentResult, list[PhaseReport]]] = []
"""The reports of the last result asked for (``learn`` asks twice: for summary.json, then for the
report it prints)."""


def phase_reports(result: ExperimentResult) -> list[PhaseReport]:
    """Per phase: the optimum (from the machine file's reliabilities) vs the learned design.
    Computed once per result: asked again for the same result object, the same list."""
    if _last_reports and _last_reports[0][0] is result:
        return list(_last_reports[0][1])
    reports = _phase_reports(result)
    _last_reports[:] = [(result, reports)]
    return list(reports)


def _phase_reports(result: ExperimentResult) -> list[PhaseReport]:
    machine = result.machine
    reports = []
    for phase in phases(result):
        learned_p = learned_probabilities(result, phase.last, phase.state)
        if result.optima is not None:
            optimum = result.optima[phase.state]
            learned = most_probable_design(machine, phase.state, learned_p)
        else:
            optimum = learned = None
        reports.append(PhaseReport(phase, optimum, learned))
    return reports


def recommended_designs(result: ExperimentResult) -> dict[str, dict[str, int]]:
    """Per automata set, how many runs recommend each design after the last iteration (the
    decision rule on their final point estimates, as :meth:`Learner.recommended`), most frequent
    first."""
    machine, settings = result.machine, result.settings
    hierarchy = settings.scheme.rule(hierarchy_of(machine, settings.coordination))
    automaton, slot = hierarchy.flat_index()
    runs = result.reliability.shape[-1]
    counts: dict[str, dict[str, int]] = {}
    for s, set_name in enumerate(result.set_names):
        values = np.zeros((*hierarchy.valid.shape, runs))
        values[automaton, slot] = result.reliability[s]
        weights = None
        if settings.propagation == "expected":
            weights = np.zeros_like(values)
            weights[automaton, slot] = result.final[0, s, : len(automaton)]
        tasks, slots = hierarchy.decide(values, weights).recommended()
        labels: dict[str, int] = {}
        for run in range(runs):
            task = hierarchy.tasks[tasks[run]]
            names = [
                machine.event(e).algorithms[slots[p, run]].name for p, e in enumerate(task.events)
            ]
            label = design_label(machine, task, names)
            labels[label] = labels.get(label, 0) + 1
        counts[set_name] = dict(sorted(labels.items(), key=lambda item: (-item[1], item[0])))
    return counts


def _design_json(design: Design | None) -> dict | None:
    if design is None:
        return None
    return {
        "task": design.task_string,
        "design": design.label,
        "algorithms": design.algorithm_per_event,
        "reliability": design.reliability,
        "cost": design.cost,
        "J": design.objective,
    }


def _versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for package in ("im_drake", "numpy", "scipy"):
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = "not installed"
    return versions


def summary(result: ExperimentResult, machine_file: str | None = None) -> dict:
    """The experiment's settings, versions, final values, learned reliabilities and optima."""
    machine = result.machine
    final_mean, final_se = result.mean[-1], result.se[-1]
    final: dict[str, list[dict]] = {}
    for s, set_name in enumerate(result.set_names):
        final[set_name] = [
            {
                "level": a.level,
                "decision": a.decision,
                "alternative": a.name,
                "probability": float(final_mean[0, s, i]),
                "probability_se": _finite(final_se[0, s, i]),
                "cost": float(final_mean[1, s, i]),
                "cost_se": _finite(final_se[1, s, i]),
            }
            for i, a in enumerate(result.alternatives)
        ]
    coordination = [a for a in result.alternatives if a.level == "coordination"]
    reliability = {
        set_name: [
            {
                "event": alternative.event,
                "key": alternative.key,
                "decision": alternative.decision,
                "algorithm": alternative.name,
                "estimate": float(result.reliability[s, i].mean()),
                "observations": float(result.observations[s, i].mean()),
            }
            for i, alternative in enumerate(coordination)
        ]
        for s, set_name in enumerate(result.set_names)
    }
    return {
        "machine": {
            "name": machine.name,
            "file": machine_file,
            "states": list(machine.states),
            "rho": machine.rho,
        },
        "environment": result.environment,
        "settings": result.settings.as_dict(),
        "seed": result.settings.seed,
        "versions": _versions(),
        "learning_seconds": result.learning_seconds,
        "final": final,
        "learned_reliability": reliability,
        "recommended": recommended_designs(result),
        "phases": [
            {
                "first_iteration": report.phase.first,
                "last_iteration": report.phase.last,
                "state": machine.states[report.phase.state],
                "optimum": _design_json(report.optimum),
                "most_probable": _design_json(report.learned),
                "agrees": report.agrees,
            }
            for report in phase_reports(result)
        ],
        "optimum": (
            {state: _design_json(result.optima[s]) for s, state in enumerate(machine.states)}
            if result.optima is not None
            else None
        ),
    }


def _finite(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def strict_json(document: Any, indent: int | None = 2) -> str:
    """``document`` as strict JSON text (RFC 8259: no ``NaN`` or ``Infinity``): every non-finite
    number is written as ``null``; numpy scalars as Python numbers."""
    try:  # most documents hold only finite numbers and built-in types: no walk over them first
        return json.dumps(document, indent=indent, allow_nan=False, default=_numpy_scalar)
    except (ValueError, TypeError):
        return json.dumps(_json_ready(document), indent=indent, allow_nan=False)


def _numpy_scalar(value: Any) -> Any:
    """A numpy scalar or array that :mod:`json` does not know, as Python values."""
    if isinstance(value, np.generic | np.ndarray):
        return _json_ready(value.tolist())
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def _json_ready(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {key: _json_ready(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_json_ready(item) for item in value]
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return _finite(value)
    return value


def save(result: ExperimentResult, out: Path, machine_file: str | None = None) -> list[Path]:
    """Write ``curves.csv``, ``summary.json`` (and ``runs.npz`` when trajectories were kept)."""
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "curves.csv", out / "summary.json"]
    write_curves(result, written[0])
    written[1].write_text(strict_json(summary(result, machine_file)) + "\n", encoding="utf-8")
    if result.trajectories is not None:
        written.append(out / "runs.npz")
        np.savez_compressed(
            written[-1],
            trajectories=result.trajectories,
            reliability=result.reliability,
            observations=result.observations,
        )
    return written

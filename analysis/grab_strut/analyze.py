"""``im-drake analyze`` for Grab-Strut (``analysis.cli`` dispatches here by the machine's case
study): for every (event, algorithm, lights state[, pose source]) the model-based reliability and
its bound, the Drake Monte Carlo with its Wilson interval and (with ``--learned``) the HLSA's
estimate, side by side; the off-line optimum per state from the model and from the Monte Carlo,
and Storm's on the Monte Carlo.

:func:`analyze_grab_strut` is the library call (a notebook can use it), returning a
:class:`GrabStrutAnalysis` that :meth:`~GrabStrutAnalysis.write` writes and
:func:`print_analysis` prints; :func:`analyze` is the command: parse, call, publish, print.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from analysis.agreement import AgreementRow, Learned, agreement_rows, markdown_table, write_csv
from analysis.analyze_command import analyze_into_out
from analysis.grab_strut.reliability import (
    Optima,
    conditional_table,
    measured_reliabilities,
    model_predictions,
    optima,
)
from analysis.learned_reliability import learned_option
from analysis.monte_carlo import read_monte_carlo_cache
from analysis.storm import storm_optima_kept
from im_drake.checkpoint import Checkpoint
from im_drake.execution import Backend
from im_drake.machine import Machine
from im_drake.options import backend, check_output_file, check_output_folder
from im_drake.results import strict_json
from systems.grab_strut.primitive_specs import STATE_NAMES
from systems.grab_strut.primitives import all_cases
from systems.grab_strut.scenario import GrabStrutScenario

TABLES = ("agreement.csv", "agreement.md", "optimum.json")
"""The files :meth:`GrabStrutAnalysis.write` writes (beside Storm's MDPs)."""


@dataclass(frozen=True)
class GrabStrutAnalysis:
    """What :func:`analyze_grab_strut` found: the agreement rows, the off-line optima from the
    model and the Monte Carlo, Storm's optimum on the Monte Carlo per state (design, J, R) and the
    names of the MDP files it kept."""

    rows: list[AgreementRow]
    optima: Optima
    storm: dict[str, dict[str, Any]]
    prism_files: list[str]

    @property
    def table(self) -> str:
        """The agreement table, Markdown."""
        return markdown_table(self.rows)

    def optimum_record(self) -> dict:
        """``optimum.json``: the optimum per state from each source."""
        sources = (("model", self.optima.model), ("monte_carlo", self.optima.monte_carlo))
        record: dict = {
            source: {
                state: {"design": d.label, "J": d.objective, "R": d.reliability}
                for state, d in designs.items()
            }
            for source, designs in sources
        }
        record["storm_monte_carlo"] = self.storm
        return record

    def write(self, folder: Path) -> list[str]:
        """Write :data:`TABLES` into ``folder`` (where the MDPs are); every file's name,
        ``optimum.json`` (the mark of a finished analysis) among them."""
        write_csv(self.rows, folder / "agreement.csv")
        (folder / "agreement.md").write_text(self.table + "\n", encoding="utf-8")
        record = strict_json(self.optimum_record()) + "\n"
        (folder / "optimum.json").write_text(record, encoding="utf-8")
        return [*TABLES, *self.prism_files]


def analyze_grab_strut(
    machine: Machine,
    episodes: int,
    seed: int,
    folder: Path,
    learned: dict[tuple[str, str, str], Learned] | None = None,
    *,
    cache: Path | None = None,
    backend: Backend | None = None,
    checkpoint: Checkpoint | None = None,
    progress: bool = False,
) -> GrabStrutAnalysis:
    """Every case's model prediction and Drake Monte Carlo (``episodes`` each, from ``seed``; read
    from ``cache`` when it holds this very measurement), their agreement with ``learned`` beside
    them, the optima, and Storm's optimum on the Monte Carlo (grasps conditional on the pose
    source; the MDPs kept in ``folder``)."""
    cases = all_cases()
    models = model_predictions(cases, GrabStrutScenario())
    measured = measured_reliabilities(
        cases,
        episodes,
        seed,
        progress=progress,
        cache=cache,
        backend=backend,
        checkpoint=checkpoint,
    )
    rows = agreement_rows(models, measured, learned)
    table = conditional_table({k: p.estimate for k, p in measured.items()}, machine)
    prism_files, storm = storm_optima_kept(machine, table, folder)
    return GrabStrutAnalysis(rows, optima(machine, models, measured), storm, prism_files)


def print_analysis(analysis: GrabStrutAnalysis) -> None:
    """The table, the agreement count and the optima, as ``analyze`` prints them."""
    rows = analysis.rows
    print(analysis.table)
    agreeing = sum(r.agrees for r in rows)
    holding = sum(r.bound_holds for r in rows)
    print(f"\n{agreeing}/{len(rows)} rows agree; the bound holds in {holding}/{len(rows)}")
    best = analysis.optima
    for state in best.model:
        model, measured_best = best.model[state], best.monte_carlo[state]
        storm = analysis.storm[state]
        print(
            f"optimum, {state}: model {model.label} (J={model.objective:.3f}); "
            f"Monte Carlo {measured_best.label} (J={measured_best.objective:.3f}); "
            f"Storm on the Monte Carlo {storm['design']} (J={storm['J']:.3f})"
        )


def analyze(arguments: argparse.Namespace, machine: Machine) -> int:
    """``im-drake analyze`` for Grab-Strut: check the options, :func:`analyze_grab_strut` into the
    output folder's scratch space, publish (``optimum.json`` last), print."""
    if arguments.table is not None:
        raise ValueError(
            "--table: only the reactor's table twin is written (--machine reactor-drake)"
        )
    learned = learned_option(arguments.learned, STATE_NAMES)
    check_output_folder(arguments.out)
    if arguments.cache is not None:
        check_output_file(arguments.cache, "--cache")
        if arguments.cache.is_file():  # a foreign file is refused before any work
            read_monte_carlo_cache(arguments.cache)
    analysis, written = analyze_into_out(
        arguments,
        lambda scratch, kept: analyze_grab_strut(
            machine,
            arguments.episodes,
            arguments.seed,
            scratch,
            learned,
            cache=arguments.cache,
            backend=backend(arguments),
            checkpoint=kept,
            progress=not arguments.no_progress,
        ),
    )
    print_analysis(analysis)
    for name in written:
        print(f"wrote {arguments.out / name}")
    return 0

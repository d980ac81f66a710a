"""``im-drake analyze --machine reactor-drake``: the reactor's primitives by model, by Drake Monte
Carlo and as learned, side by side, judged by Holm's correction; the off-line optimum per state
from the model and from the Monte Carlo, and Storm's on the Monte Carlo; optionally the table
twin ``reactor-drake-table`` written from the same Monte Carlo (``--table FILE``).

The agreement table holds the rows with a model (:data:`analysis.reactor.models.MODELLED_EVENTS`),
then the shortfall of the regulation rows it rejects, part by part of the spec
(:mod:`analysis.reactor.shortfall`); ``measured.csv`` every case's Monte Carlo with its Wilson
interval. The model optimum takes the
Monte Carlo's values where the model has none (the relay and the PI it tunes).
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import dataclass
from pathlib import Path

from analysis.agreement import (
    AgreementRow,
    agreement_rows,
    family_verdict,
    markdown_table,
    write_csv,
)
from analysis.analyze_command import analyze_into_out
from analysis.learned_reliability import learned_option
from analysis.monte_carlo import Proportion
from analysis.reactor.measure import case_key, measured_reliabilities, reliability_table
from analysis.reactor.models import LEFT_OUT, MODELLED_EVENTS, model_predictions
from analysis.reactor.shortfall import shortfall_markdown, shortfalls
from analysis.reactor.table import write_table_machine
from analysis.storm import storm_optima_kept
from im_drake.checkpoint import Checkpoint
from im_drake.design import optimal_designs
from im_drake.execution import Backend
from im_drake.machine import Machine
from im_drake.options import backend, check_output_file, check_output_folder
from im_drake.results import strict_json
from systems.reactor.primitive_specs import STATE_NAMES
from systems.reactor.primitives import all_cases

MEASURED_COLUMNS = (
    *("event", "algorithm", "state", "condition", "successes", "trials", "estimate"),
    *("low", "high", "mean_error", "faults"),
)
"""The columns of ``measured.csv``: a case, its Monte Carlo count and Wilson interval."""


@dataclass(frozen=True)
class ReactorAnalysis:
    """What :func:`analyze_reactor` found: every case's Monte Carlo, the agreement rows of the
    modelled cases with Holm's verdict, the shortfall of the rejected regulation rows (Markdown),
    the optima per source (``optimum.json``'s content) and the names of the MDP files Storm kept."""

    measured: dict[tuple[str, str, str, str], Proportion]
    rows: list[AgreementRow]
    shortfall: str
    optimum: dict[str, dict]
    prism_files: list[str]

    def write(self, folder: Path) -> list[str]:
        """``agreement.csv``, ``agreement.md``, ``measured.csv`` and ``optimum.json`` in
        ``folder`` (beside the kept MDPs); their names, ``optimum.json`` last."""
        write_csv(self.rows, folder / "agreement.csv")
        left_out = "\n".join(f"- {item}" for item in LEFT_OUT)
        (folder / "agreement.md").write_text(
            f"{markdown_table(self.rows)}\n\n{self.shortfall}\n\nWhat the linear model leaves "
            f"out:\n\n{left_out}\n",
            encoding="utf-8",
        )
        with (folder / "measured.csv").open("w", newline="", encoding="utf-8") as handle:
            writer = csv.writer(handle)
            writer.writerow(MEASURED_COLUMNS)
            for key, p in self.measured.items():
                writer.writerow([*key, p.successes, p.trials, p.estimate, *p.interval()]
                                + [p.mean_error, p.faults])  # fmt: skip
        (folder / "optimum.json").write_text(strict_json(self.optimum) + "\n", encoding="utf-8")
        return ["agreement.csv", "agreement.md", "measured.csv", *self.prism_files, "optimum.json"]


def analyze_reactor(
    machine: Machine,
    episodes: int,
    seed: int,
    folder: Path,
    learned: dict | None = None,
    *,
    backend: Backend | None = None,
    checkpoint: Checkpoint | None = None,
    progress: bool = False,
) -> ReactorAnalysis:
    """Every case's Drake Monte Carlo (``episodes`` each, from ``seed``), the model of the
    modelled events beside it (and ``learned``), Holm's verdict, the shortfall of the rejected
    rows, the optimum per state from the model and from the Monte Carlo, and Storm's on the Monte
    Carlo (its MDPs kept in ``folder``)."""
    cases = all_cases()
    measured = measured_reliabilities(
        cases, episodes, seed, progress=progress, backend=backend, checkpoint=checkpoint
    )
    measured = {case_key(case): measured[case_key(case)] for case in cases}
    modelled = [key for key in measured if key[0] in MODELLED_EVENTS]
    models = model_predictions(modelled)
    rows = agreement_rows(models, {key: measured[key] for key in modelled}, learned)
    estimates = {key: p.estimate for key, p in measured.items()}
    points = {**estimates, **{key: m.point for key, m in models.items()}}
    optimum: dict[str, dict] = {}
    for name, values in {"model": points, "monte_carlo": estimates}.items():
        designs = optimal_designs(machine, reliability_table(values, machine))
        optimum[name] = {
            state: {"design": d.label, "J": d.objective, "R": d.reliability}
            for state, d in designs.items()
        }
    prism_files, optimum["storm_monte_carlo"] = storm_optima_kept(
        machine, reliability_table(estimates, machine), folder
    )
    verdict = family_verdict(rows)
    optimum["verdict"] = {
        "rows": verdict.rows,
        "disagreeing": verdict.disagreeing,
        "bounds_failing": verdict.bounds_failing,
        "chi_square_p_value": verdict.chi_square_p_value,
    }
    shortfall = shortfall_markdown(shortfalls(rows, seed=seed))
    return ReactorAnalysis(measured, rows, shortfall, optimum, prism_files)


def print_reactor_analysis(analysis: ReactorAnalysis, machine: Machine) -> None:
    """The table, the agreement count, the shortfall and the optima, as ``analyze`` prints them."""
    rows, optimum = analysis.rows, analysis.optimum
    print(markdown_table(rows))
    print(f"\n{sum(r.agrees for r in rows)}/{len(rows)} rows agree\n\n{analysis.shortfall}")
    for state in machine.states:
        model, measured = optimum["model"][state], optimum["monte_carlo"][state]
        storm = optimum["storm_monte_carlo"][state]
        print(
            f"optimum, {state}: model {model['design']} (J={model['J']:.3f}); Monte Carlo "
            f"{measured['design']} (J={measured['J']:.3f}); Storm on the Monte Carlo "
            f"{storm['design']} (J={storm['J']:.3f})"
        )


def analyze(arguments: argparse.Namespace, machine: Machine) -> int:
    """``im-drake analyze --machine reactor-drake``: check the options, :func:`analyze_reactor`
    into the output folder's scratch space, publish (``optimum.json`` last), write the table twin
    with ``--table``, print."""
    learned = learned_option(arguments.learned, STATE_NAMES)
    check_output_folder(arguments.out)
    if arguments.table is not None:
        check_output_file(arguments.table, "--table")

    def write_table(analysis: ReactorAnalysis) -> None:
        write_table_machine(arguments.table, analysis.measured, arguments.episodes, arguments.seed)

    analysis, written = analyze_into_out(
        arguments,
        lambda scratch, kept: analyze_reactor(
            machine,
            arguments.episodes,
            arguments.seed,
            scratch,
            learned,
            backend=backend(arguments),
            checkpoint=kept,
            progress=not arguments.no_progress,
        ),
        None if arguments.table is None else write_table,
    )
    print_reactor_analysis(analysis, machine)
    for name in written:
        print(f"wrote {arguments.out / name}")
    if arguments.table is not None:
        print(f"wrote {arguments.table}")
    return 0

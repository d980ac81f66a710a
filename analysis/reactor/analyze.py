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

from analysis.agreement import agreement_rows, family_verdict, markdown_table, write_csv
from analysis.learned_reliability import learned_reliabilities
from analysis.reactor.measure import case_key, measured_reliabilities, reliability_table
from analysis.reactor.models import LEFT_OUT, MODELLED_EVENTS, model_predictions
from analysis.reactor.shortfall import shortfall_markdown, shortfalls
from analysis.reactor.table import write_table_machine
from analysis.storm import storm_optima_kept
from im_drake.cli import print_resumed
from im_drake.design import optimal_designs
from im_drake.machine import Machine
from im_drake.options import backend, check_output_file, check_output_folder, checkpoint
from im_drake.publish import Publisher
from im_drake.results import strict_json
from systems.reactor.primitive_specs import STATE_NAMES
from systems.reactor.primitives import all_cases


def analyze(arguments: argparse.Namespace, machine: Machine) -> int:
    learned = None
    if arguments.learned is not None:
        summary = arguments.learned / "summary.json"
        if not summary.is_file():
            raise ValueError(f"--learned: no summary.json in {arguments.learned}")
        learned = learned_reliabilities(summary, STATE_NAMES)
    check_output_folder(arguments.out)
    if arguments.table is not None:
        check_output_file(arguments.table, "--table")
    with Publisher(arguments.out) as publisher:
        kept = checkpoint(arguments, arguments.out)
        publisher.keep(kept)
        cases = all_cases()
        measured = measured_reliabilities(
            cases,
            arguments.episodes,
            arguments.seed,
            progress=not arguments.no_progress,
            backend=backend(arguments),
            checkpoint=kept,
        )
        modelled = [key for key in measured if key[0] in MODELLED_EVENTS]
        models = model_predictions(modelled)
        rows = agreement_rows(models, {key: measured[key] for key in modelled}, learned)
        estimates = {key: p.estimate for key, p in measured.items()}
        points = {**estimates, **{key: m.point for key, m in models.items()}}
        sources = {"model": points, "monte_carlo": estimates}
        optimum: dict[str, dict] = {}
        for name, values in sources.items():
            designs = optimal_designs(machine, reliability_table(values, machine))
            optimum[name] = {
                state: {"design": d.label, "J": d.objective, "R": d.reliability}
                for state, d in designs.items()
            }
        scratch = publisher.scratch()
        write_csv(rows, scratch / "agreement.csv")
        verdict = family_verdict(rows)
        left_out = "\n".join(f"- {item}" for item in LEFT_OUT)
        table = markdown_table(rows)
        shortfall = shortfall_markdown(shortfalls(rows, seed=arguments.seed))
        (scratch / "agreement.md").write_text(
            f"{table}\n\n{shortfall}\n\nWhat the linear model leaves out:\n\n{left_out}\n",
            encoding="utf-8",
        )
        with (scratch / "measured.csv").open("w", newline="", encoding="utf-8") as handle:
            writer = csv.writer(handle)
            writer.writerow(
                [
                    "event",
                    "algorithm",
                    "state",
                    "condition",
                    "successes",
                    "trials",
                    "estimate",
                    "low",
                    "high",
                    "mean_error",
                    "faults",
                ]
            )
            for case in cases:
                p = measured[case_key(case)]
                writer.writerow(
                    [
                        *case_key(case),
                        p.successes,
                        p.trials,
                        p.estimate,
                        *p.interval(),
                        p.mean_error,
                        p.faults,
                    ]
                )
        mc_table = reliability_table(estimates, machine)
        models, optimum["storm_monte_carlo"] = storm_optima_kept(machine, mc_table, scratch)
        written = ["agreement.csv", "agreement.md", "measured.csv", "optimum.json", *models]
        optimum["verdict"] = {
            "rows": verdict.rows,
            "disagreeing": verdict.disagreeing,
            "bounds_failing": verdict.bounds_failing,
            "chi_square_p_value": verdict.chi_square_p_value,
        }
        (scratch / "optimum.json").write_text(strict_json(optimum) + "\n", encoding="utf-8")
        publisher.publish([scratch / name for name in written], last="optimum.json")
        if arguments.table is not None:
            write_table_machine(arguments.table, measured, arguments.episodes, arguments.seed)
        kept.remove()
    print_resumed(kept)
    print(table)
    print(f"\n{sum(r.agrees for r in rows)}/{len(rows)} rows agree\n\n{shortfall}")
    for state in machine.states:
        print(
            f"optimum, {state}: model {optimum['model'][state]['design']} "
            f"(J={optimum['model'][state]['J']:.3f}); Monte Carlo "
            f"{optimum['monte_carlo'][state]['design']} "
            f"(J={optimum['monte_carlo'][state]['J']:.3f}); Storm on the Monte Carlo "
            f"{optimum['storm_monte_carlo'][state]['design']} "
            f"(J={optimum['storm_monte_carlo'][state]['J']:.3f})"
        )
    for name in written:
        print(f"wrote {arguments.out / name}")
    if arguments.table is not None:
        print(f"wrote {arguments.table}")
    return 0

"""``im-drake analyze`` for Grab-Strut (``analysis.cli`` dispatches here by the machine's case
study): for every (event, algorithm, lights state[, pose source]) the model-based reliability and
its bound, the Drake Monte Carlo with its Wilson interval and (with ``--learned``) the HLSA's
estimate, side by side; the off-line optimum per state from the model and from the Monte Carlo,
and Storm's on the Monte Carlo."""

from __future__ import annotations

import argparse

from analysis.agreement import agreement_rows, markdown_table, write_csv
from analysis.grab_strut.reliability import (
    conditional_table,
    measured_reliabilities,
    model_predictions,
    optima,
    read_monte_carlo_cache,
)
from analysis.learned_reliability import learned_reliabilities
from analysis.storm import storm_optima_kept
from im_drake.cli import backend, check_output_file, check_output_folder, checkpoint, print_resumed
from im_drake.machine import Machine
from im_drake.publish import Publisher
from im_drake.results import strict_json
from systems.grab_strut.primitive_specs import STATE_NAMES
from systems.grab_strut.primitives import all_cases
from systems.grab_strut.scenario import GrabStrutScenario


def analyze(arguments: argparse.Namespace, machine: Machine) -> int:
    """``im-drake analyze`` for Grab-Strut (see the module docstring)."""
    if arguments.table is not None:
        raise ValueError(
            "--table: only the reactor's table twin is written (--machine reactor-drake)"
        )
    learned = None
    if arguments.learned is not None:
        summary = arguments.learned / "summary.json"
        if not summary.is_file():
            raise ValueError(f"--learned: no summary.json in {arguments.learned}")
        learned = learned_reliabilities(summary, STATE_NAMES)
    check_output_folder(arguments.out)
    if arguments.cache is not None:
        check_output_file(arguments.cache, "--cache")
        if arguments.cache.is_file():  # a foreign file is refused before any work
            read_monte_carlo_cache(arguments.cache)
    with Publisher(arguments.out) as publisher:
        kept = checkpoint(arguments, arguments.out)
        publisher.keep(kept)
        chosen = backend(arguments)
        scenario = GrabStrutScenario()
        cases = all_cases()
        models = model_predictions(cases, scenario)
        measured = measured_reliabilities(
            cases,
            arguments.episodes,
            arguments.seed,
            progress=not arguments.no_progress,
            cache=arguments.cache,
            backend=chosen,
            checkpoint=kept,
        )
        rows = agreement_rows(models, measured, learned)
        best = optima(machine, models, measured)
        # Written into the scratch folder, then published (optimum.json last): never half a table.
        scratch = publisher.scratch()
        write_csv(rows, scratch / "agreement.csv")
        table = markdown_table(rows)
        (scratch / "agreement.md").write_text(table + "\n", encoding="utf-8")
        optimum = {
            source: {
                state: {"design": d.label, "J": d.objective, "R": d.reliability}
                for state, d in designs.items()
            }
            for source, designs in (("model", best.model), ("monte_carlo", best.monte_carlo))
        }
        # Storm on the Monte Carlo table, grasps conditional on the pose source; the MDPs kept.
        table_mc = conditional_table({k: p.estimate for k, p in measured.items()}, machine)
        models, optimum["storm_monte_carlo"] = storm_optima_kept(machine, table_mc, scratch)
        written = ["agreement.csv", "agreement.md", "optimum.json", *models]
        (scratch / "optimum.json").write_text(strict_json(optimum) + "\n", encoding="utf-8")
        # An earlier run's optimum.json goes first: killed while the files move in, the folder holds
        # no optimum.json beside the checkpoint that resumes it, never one beside other files.
        publisher.publish([scratch / name for name in written], last="optimum.json")
        kept.remove()
    print_resumed(kept)
    print(table)
    agreeing = sum(r.agrees for r in rows)
    holding = sum(r.bound_holds for r in rows)
    print(f"\n{agreeing}/{len(rows)} rows agree; the bound holds in {holding}/{len(rows)}")
    for state in best.model:
        model, measured_best = best.model[state], best.monte_carlo[state]
        storm = optimum["storm_monte_carlo"][state]
        print(
            f"optimum, {state}: model {model.label} (J={model.objective:.3f}); "
            f"Monte Carlo {measured_best.label} (J={measured_best.objective:.3f}); "
            f"Storm on the Monte Carlo {storm['design']} (J={storm['J']:.3f})"
        )
    for name in written:
        print(f"wrote {arguments.out / name}")
    return 0

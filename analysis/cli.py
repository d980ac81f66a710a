"""``im-drake`` commands of the analysis package (registered through the ``im_drake.commands``
entry point): ``analyze`` and ``report``. Heavy imports happen inside the handlers, so that the
core CLI starts fast and works without this package's optional dependencies."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from im_drake.cli import positive_int


def register(commands: argparse._SubParsersAction) -> None:
    analyze = commands.add_parser(
        "analyze",
        help="model vs Drake Monte Carlo vs learned reliability of every primitive",
        description=(
            "For every (event, algorithm, lights state[, pose source]) of the Drake Grab-Strut "
            "scenario: the model-based reliability and its bound, the Drake Monte Carlo estimate "
            "with its 95%% Wilson interval, and (with --learned) the HLSA's learned estimate and "
            "count; flags whether the bound holds and the model agrees. Also the off-line optimal "
            "design per state from the model and from the Monte Carlo, and by Storm from the "
            "Monte Carlo (grasps conditional on the pose source). Writes agreement.csv, "
            "agreement.md, optimum.json and the Storm model of each state "
            "(grab-strut-drake-<state>.prism, PRISM MDP) into --out."
        ),
    )
    analyze.add_argument(
        "--out", type=Path, default=Path("out/analyze"), help="output folder (default: out/analyze)"
    )
    analyze.add_argument(
        "--episodes",
        type=positive_int,
        default=300,
        help="Monte Carlo episodes per case (default: 300)",
    )
    analyze.add_argument(
        "--learned",
        type=Path,
        default=None,
        help="a learning run's output folder (its summary.json)",
    )
    analyze.add_argument("--seed", type=int, default=0, help="seed (default: 0)")
    analyze.add_argument(
        "--workers", type=positive_int, default=1, help="worker processes (default: 1)"
    )
    analyze.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    analyze.set_defaults(handler=_analyze)

    report = commands.add_parser(
        "report",
        help="execute the report notebooks and write them as HTML",
        description=(
            "Execute every report notebook (notebooks/NN_name.py, jupytext) at full size, or at "
            "the small test sizes with --small, and write one HTML file per notebook into --out."
        ),
    )
    report.add_argument(
        "--out", type=Path, default=Path("out/report"), help="output folder (default: out/report)"
    )
    report.add_argument("--small", action="store_true", help="run at the small sizes the tests use")
    report.add_argument(
        "--notebooks",
        type=Path,
        default=None,
        help="folder of the notebooks (default: ./notebooks, else the source checkout's)",
    )
    report.set_defaults(handler=_report)


def _report(arguments: argparse.Namespace) -> int:
    from analysis.report import SMALL_PARAMETERS, notebook_paths, run_notebook

    shared = {"cache_dir": str(arguments.out.resolve())}
    for path in notebook_paths(arguments.notebooks):
        parameters = SMALL_PARAMETERS.get(path.stem, {}) if arguments.small else {}
        run = run_notebook(path, parameters, html_dir=arguments.out, shared=shared)
        print(f"wrote {run.html}")
    return 0


def _analyze(arguments: argparse.Namespace) -> int:
    from analysis.agreement import agreement_rows, markdown_table, write_csv
    from analysis.grab_strut import (
        conditional_table,
        learned_reliabilities,
        measured_reliabilities,
        model_predictions,
        optima,
    )
    from analysis.model_checking import storm_optimum, write_prism
    from im_drake.machine import load_machine
    from systems.primitives import all_cases
    from systems.scenario import GrabStrutScenario

    learned = None
    if arguments.learned is not None:
        summary = arguments.learned / "summary.json"
        if not summary.is_file():
            raise ValueError(f"--learned: no summary.json in {arguments.learned}")
        learned = learned_reliabilities(summary)
    scenario = GrabStrutScenario()
    machine = load_machine("grab-strut-drake")
    cases = all_cases()
    models = model_predictions(cases, scenario)
    measured = measured_reliabilities(
        cases, arguments.episodes, arguments.seed, arguments.workers, not arguments.no_progress
    )
    rows = agreement_rows(models, measured, learned)
    best = optima(machine, models, measured)
    arguments.out.mkdir(parents=True, exist_ok=True)
    write_csv(rows, arguments.out / "agreement.csv")
    table = markdown_table(rows)
    (arguments.out / "agreement.md").write_text(table + "\n", encoding="utf-8")
    optimum = {
        source: {
            state: {"design": d.label, "J": d.objective, "R": d.reliability}
            for state, d in designs.items()
        }
        for source, designs in (("model", best.model), ("monte_carlo", best.monte_carlo))
    }
    # Storm on the Monte Carlo table, grasps conditional on the pose source; the MDPs kept.
    table_mc = conditional_table({k: p.estimate for k, p in measured.items()}, machine)
    optimum["storm_monte_carlo"] = {}
    written = ["agreement.csv", "agreement.md", "optimum.json"]
    for index, state in enumerate(machine.states):
        name = f"{machine.name}-{state}.prism"
        write_prism(arguments.out / name, machine, index, table_mc)
        written.append(name)
        storm = storm_optimum(machine, index, table_mc)
        optimum["storm_monte_carlo"][state] = {
            "design": storm.design.label,
            "J": storm.value,
            "R": storm.design.reliability,
        }
    (arguments.out / "optimum.json").write_text(json.dumps(optimum, indent=2) + "\n")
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

"""``im-drake`` commands of the analysis package (registered through the ``im_drake.commands``
entry point): ``analyze`` and ``report``. Heavy imports happen inside the handlers, so that the
core CLI starts fast and works without this package's optional dependencies."""

from __future__ import annotations

import argparse
import json
import os
import shutil
from pathlib import Path

from im_drake.cli import execution_options, positive_int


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
    analyze.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    execution_options(analyze)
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
    execution_options(report, resumable=False, workers=None)
    report.set_defaults(handler=_report)


def _report(arguments: argparse.Namespace) -> int:
    """The notebooks keep their Drake runs in caches in --out (with checkpoints beside them while
    they run): a report started again re-uses them. Their parallel work goes to the backend of
    the options: a Dask scheduler reaches the notebooks' kernels through the environment
    variable, a local cluster is started here for all of them."""
    from analysis.report import SMALL_PARAMETERS, notebook_paths, run_notebook
    from im_drake.cli import check_output_folder
    from im_drake.execution import SCHEDULER_VARIABLE, Backend, local_scheduler

    check_output_folder(arguments.out)
    shared = {"cache_dir": str(arguments.out.resolve())}
    if arguments.workers is not None:
        shared["workers"] = arguments.workers
    chosen = Backend.choose(arguments.workers or 1, arguments.cluster, arguments.scheduler)
    chosen.check()
    with local_scheduler(chosen) as address:
        if address is not None:
            os.environ[SCHEDULER_VARIABLE] = address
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
    from im_drake.cli import backend, check_output_folder, checkpoint, print_resumed
    from im_drake.machine import load_machine
    from systems.primitives import all_cases
    from systems.scenario import GrabStrutScenario

    learned = None
    if arguments.learned is not None:
        summary = arguments.learned / "summary.json"
        if not summary.is_file():
            raise ValueError(f"--learned: no summary.json in {arguments.learned}")
        learned = learned_reliabilities(summary)
    check_output_folder(arguments.out)
    kept = checkpoint(arguments, arguments.out)
    chosen = backend(arguments)
    scenario = GrabStrutScenario()
    machine = load_machine("grab-strut-drake")
    cases = all_cases()
    models = model_predictions(cases, scenario)
    measured = measured_reliabilities(
        cases,
        arguments.episodes,
        arguments.seed,
        progress=not arguments.no_progress,
        backend=chosen,
        checkpoint=kept,
    )
    rows = agreement_rows(models, measured, learned)
    best = optima(machine, models, measured)
    # Written beside the checkpoint, then renamed in (optimum.json last): never half a table.
    scratch = kept.folder / "output"
    shutil.rmtree(scratch, ignore_errors=True)
    scratch.mkdir(parents=True)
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
    optimum["storm_monte_carlo"] = {}
    written = ["agreement.csv", "agreement.md", "optimum.json"]
    for index, state in enumerate(machine.states):
        name = f"{machine.name}-{state}.prism"
        write_prism(scratch / name, machine, index, conditional=table_mc)
        written.append(name)
        storm = storm_optimum(machine, index, conditional=table_mc)
        optimum["storm_monte_carlo"][state] = {
            "design": storm.design.label,
            "J": storm.value,
            "R": storm.design.reliability,
        }
    (scratch / "optimum.json").write_text(json.dumps(optimum, indent=2) + "\n")
    for name in sorted(written, key=lambda name: name == "optimum.json"):
        os.replace(scratch / name, arguments.out / name)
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

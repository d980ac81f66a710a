"""``im-drake`` commands of the analysis package (registered through the ``im_drake.commands``
entry point): ``primitive``, ``analyze``, ``report`` and ``verify``. Heavy imports happen inside
the handlers, so that the core CLI starts fast and works without this package's optional
dependencies."""

from __future__ import annotations

import argparse
import os
from importlib import import_module
from pathlib import Path
from typing import TYPE_CHECKING

from im_drake.options import execution_options, path_argument, positive_int, seed_int
from systems.cli import scenario_option

if TYPE_CHECKING:
    from im_drake.machine import Machine


def register(commands: argparse._SubParsersAction) -> None:
    """Add this package's commands to ``im-drake`` (the ``im_drake.commands`` entry point)."""
    _add_analyze(commands)
    _add_primitive(commands)
    _add_report(commands)
    _add_verify(commands)


def _add_analyze(commands: argparse._SubParsersAction) -> None:
    """``analyze``: model vs Drake Monte Carlo vs learned, per case study."""
    analyze = commands.add_parser(
        "analyze",
        help="model vs Drake Monte Carlo vs learned reliability of every primitive",
        description=(
            "For every (event, algorithm, lights state[, pose source]) of the Drake Grab-Strut "
            "scenario: the model-based reliability and its bound, the Drake Monte Carlo estimate "
            "with its 95% Wilson interval, and (with --learned) the HLSA's learned estimate and "
            "count; flags whether the bound holds and the model agrees. Also the off-line optimal "
            "design per state from the model and from the Monte Carlo, and by Storm from the "
            "Monte Carlo (grasps conditional on the pose source). Writes agreement.csv, "
            "agreement.md, optimum.json and the Storm model of each state "
            "(grab-strut-drake-<state>.prism, PRISM MDP) into --out."
        ),
    )
    analyze.add_argument(
        "--out",
        type=path_argument,
        default=Path("out/analyze"),
        help="output folder (default: out/analyze)",
    )
    analyze.add_argument(
        "--episodes",
        type=positive_int,
        default=300,
        help="Monte Carlo episodes per case (default: 300)",
    )
    analyze.add_argument(
        "--learned",
        type=path_argument,
        default=None,
        help="a learning run's output folder (its summary.json)",
    )
    analyze.add_argument("--seed", type=seed_int, default=0, help="seed, >= 0 (default: 0)")
    analyze.add_argument(
        "--cache",
        type=path_argument,
        default=None,
        help="a Monte Carlo cache file (JSON; `im-drake report` keeps one as monte-carlo.json in "
        "its --out): read when it holds this very measurement (episodes, seed, cases, "
        "scenario), else measured and written to it (default: none)",
    )
    analyze.add_argument(
        "--machine",
        type=path_argument,
        default=None,
        help="the Drake machine whose case study to analyse (default: grab-strut-drake; "
        "reactor-drake: the CSTR, docs/reactor.md)",
    )
    analyze.add_argument(
        "--table",
        type=path_argument,
        default=None,
        help="with --machine reactor-drake: also write the table twin (reactor-drake-table) "
        "from this Monte Carlo into this file",
    )
    analyze.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    execution_options(analyze)
    analyze.set_defaults(handler=_analyze)


def _add_primitive(commands: argparse._SubParsersAction) -> None:
    """``primitive``: one Drake primitive's Monte Carlo reliability."""
    primitive = commands.add_parser(
        "primitive",
        help="Monte Carlo reliability of one Drake primitive",
        description=(
            "Run EVENT's ALGORITHM in N fresh random Grab-Strut episodes and print its "
            "reliability with a 95% Wilson interval and the mean measured error (e1: palm "
            "position error in m; e2/e5: force error in N; e3: error over its eps3 box, <= 1 "
            "meets the spec; e4: path deviation in m; e0: prior's horizontal error in m). Grasps "
            "(e2, e5) are conditional on the pose they act on: --pose-source."
        ),
    )
    primitive.add_argument("event", help="event id: e0 .. e5")
    primitive.add_argument("algorithm", help="algorithm name, e.g. PI, MSD4, M0, Paul")
    primitive.add_argument(
        "--state", default="0", help="lights: 0 / lights-on or 1 / lights-off (default: 0)"
    )
    primitive.add_argument(
        "--episodes", type=positive_int, default=100, help="episodes (default: 100)"
    )
    primitive.add_argument(
        "--pose-source",
        default=None,
        help="for the grasps (e2, e5): the localisation the grasp acts on, prior, M0 or M1 "
        "(default: M0)",
    )
    primitive.add_argument(
        "--machine",
        default=None,
        help="the case study's machine (default: grab-strut-drake; reactor-drake: the CSTR, "
        "with --condition for the context value: the sensors of an estimator, the estimator of "
        "a controller)",
    )
    primitive.add_argument(
        "--condition",
        default=None,
        help="with --machine reactor-drake: the case's context value (default: the first)",
    )
    primitive.add_argument("--seed", type=seed_int, default=0, help="seed, >= 0 (default: 0)")
    scenario_option(primitive)
    primitive.add_argument(
        "--out",
        type=path_argument,
        default=None,
        help="folder for primitive.json (the result) and, while it runs, the checkpoint of its "
        "finished batches of episodes: a run killed at any moment resumes (default: print only)",
    )
    primitive.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    execution_options(primitive)
    primitive.set_defaults(handler=_primitive)


def _add_report(commands: argparse._SubParsersAction) -> None:
    """``report``: the notebooks executed and written as HTML and results.md."""
    report = commands.add_parser(
        "report",
        help="execute the report notebooks and write them as HTML",
        description=(
            "Execute every report notebook (notebooks/NN_name.py, jupytext) at full size, or at "
            "the small test sizes with --small, and write into --out one HTML file per notebook "
            "(narrative, results, tables and figures; the code stays in the notebooks) and "
            "results.md (every table, printed result and figure, with the date, versions and "
            "settings; the figures in results-figures/)."
        ),
    )
    report.add_argument(
        "--out",
        type=path_argument,
        default=Path("out/report"),
        help="output folder (default: out/report)",
    )
    report.add_argument("--small", action="store_true", help="run at the small sizes the tests use")
    report.add_argument(
        "--notebooks",
        type=path_argument,
        default=None,
        help="folder of the notebooks (default: ./notebooks, else the source checkout's)",
    )
    execution_options(report, resumable=False, workers=None)
    report.set_defaults(handler=_report)


def _add_verify(commands: argparse._SubParsersAction) -> None:
    """``verify``: Storm, the enumeration, a learned machine as a DTMC, the Pareto front."""
    verify = commands.add_parser(
        "verify",
        help="Storm's optimum beside the enumeration, a learned machine as a DTMC, Pareto front",
        description=(
            "For a machine file (or a shipped machine) with reliabilities (per context value where "
            "an event declares a context), in every environment state (or --state): Storm's "
            "minimal expected J and its scheduler's design beside the enumerated optimum; with "
            "--learned, the learned machine's final probabilities checked as a DTMC (P(success), "
            "expected cost and J against the optimum); and the reliability-cost Pareto front. "
            "Prints a short table and writes verify.json, the PRISM model of each state "
            "(<machine>-<state>.prism, and <machine>-<state>-learned.prism with --learned) and "
            "pareto.png into --out."
        ),
    )
    verify.add_argument(
        "machine",
        type=path_argument,
        metavar="MACHINE",
        help="machine file, or a shipped machine's name",
    )
    verify.add_argument(
        "--learned",
        type=path_argument,
        default=None,
        help="an `im-drake learn` output folder: its summary.json's final probabilities",
    )
    verify.add_argument(
        "--state", default=None, help="only this environment state, by index or name"
    )
    verify.add_argument(
        "--out",
        type=path_argument,
        default=Path("out/verify"),
        help="output folder (default: out/verify)",
    )
    verify.set_defaults(handler=_verify)


REPORT_SIZES = {
    True: "The notebooks ran at the small sizes the tests use (`im-drake report --small`): the "
    "numbers show what the report holds, they are not statistically meaningful.",
    False: "The notebooks ran at their full sizes (`im-drake report`).",
}


def _report(arguments: argparse.Namespace) -> int:
    """The notebooks keep their Drake runs in caches in --out (with checkpoints beside them while
    they run): a report started again re-uses them. Their parallel work goes to the backend of
    the options: a Dask scheduler reaches the notebooks' kernels through the environment
    variable, a local cluster is started here for all of them."""
    from analysis.report import (
        FIGURES,
        SMALL_PARAMETERS,
        notebook_paths,
        results_markdown,
        run_notebook,
    )
    from im_drake.execution import SCHEDULER_VARIABLE, Backend, local_scheduler
    from im_drake.options import check_output_folder
    from im_drake.publish import Publisher

    check_output_folder(arguments.out)
    shared = {"cache_dir": str(arguments.out.resolve())}
    if arguments.workers is not None:
        shared["workers"] = arguments.workers
    chosen = Backend.choose(arguments.workers or 1, arguments.cluster, arguments.scheduler)
    chosen.check()
    with Publisher(arguments.out) as publisher, local_scheduler(chosen) as address:
        if address is not None:
            os.environ[SCHEDULER_VARIABLE] = address
        # The pages and figures are written into the scratch folder and published with
        # results.md, the mark of a finished report, last.
        scratch = publisher.scratch()
        runs = []
        for path in notebook_paths(arguments.notebooks):
            parameters = SMALL_PARAMETERS.get(path.stem, {}) if arguments.small else {}
            runs.append(run_notebook(path, parameters, html_dir=scratch, shared=shared))
        results = scratch / "results.md"
        text = results_markdown(runs, REPORT_SIZES[arguments.small], scratch / FIGURES)
        results.write_text(text, encoding="utf-8")
        files = [*(run.html for run in runs), scratch / FIGURES, results]
        written = publisher.publish(files, last="results.md")
    for path in written:
        print(f"wrote {path}")
    return 0


def _case_study(arguments: argparse.Namespace) -> tuple[str, Machine]:
    """The package of ``--machine``'s case study (:func:`systems.environment.case_study_of`; the
    default machine is Grab-Strut's) and the machine."""
    from im_drake.machine_file import load_machine
    from systems.environment import case_study_of

    machine = load_machine("grab-strut-drake" if arguments.machine is None else arguments.machine)
    return case_study_of(machine).package, machine


def _primitive(arguments: argparse.Namespace) -> int:
    """``primitive``: the case study's ``analysis.<package>.primitive.primitive``."""
    package, machine = _case_study(arguments)
    return import_module(f"analysis.{package}.primitive").primitive(arguments, machine)


def _analyze(arguments: argparse.Namespace) -> int:
    """``analyze``: the case study's ``analysis.<package>.analyze.analyze``."""
    package, machine = _case_study(arguments)
    return import_module(f"analysis.{package}.analyze").analyze(arguments, machine)


def _verify(arguments: argparse.Namespace) -> int:
    """``verify``: parse, :func:`analysis.verify.verify`, write the report's files, print it."""
    from analysis.verify import print_verify, verify
    from im_drake.learned import read_learned
    from im_drake.machine import MachineError
    from im_drake.machine_file import load_machine
    from im_drake.options import check_output_folder
    from im_drake.publish import Publisher
    from im_drake.results import strict_json

    machine = load_machine(arguments.machine)
    check_output_folder(arguments.out)
    if not machine.has_reliabilities:
        raise ValueError(
            f"{arguments.machine}: machine {machine.name!r} has no reliability for "
            f"{machine.missing_reliabilities_listed()}: verify needs 'reliability = [...]' for "
            "every algorithm (per context value where the event has a context), e.g. the shipped "
            "grab-strut-drake-table"
        )
    try:
        states = (
            list(range(len(machine.states)))
            if arguments.state is None
            else [machine.parse_state(arguments.state)]
        )
    except MachineError as error:
        raise ValueError(f"--state: {error}") from None
    summary, learned = None, None
    if arguments.learned is not None:
        summary = arguments.learned / "summary.json"
        if not summary.is_file():
            raise ValueError(
                f"--learned: no summary.json in {arguments.learned} (give an `im-drake learn` "
                "output folder)"
            )
        learned = read_learned(summary, machine, states)
    with Publisher(arguments.out) as publisher:
        report = verify(machine, states, learned, str(arguments.machine), summary)
        # Everything is computed: write into the scratch folder inside --out, then publish.
        scratch = publisher.scratch()
        for name, text in report.files().items():
            (scratch / name).write_text(text, encoding="utf-8")
        report.figure().savefig(scratch / "pareto.png", dpi=120)
        record = strict_json(report.record()) + "\n"
        (scratch / "verify.json").write_text(record, encoding="utf-8")
        names = [*report.files(), "pareto.png", "verify.json"]
        written = publisher.publish([scratch / name for name in names], last="verify.json")
    print_verify(report)
    print()
    for path in written:
        print(f"wrote {path}")
    return 0

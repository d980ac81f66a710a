"""``im-drake`` commands of the analysis package (registered through the ``im_drake.commands``
entry point): ``primitive``, ``analyze``, ``report`` and ``verify``. Heavy imports happen inside
the handlers, so that the core CLI starts fast and works without this package's optional
dependencies."""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import TYPE_CHECKING

from im_drake.options import execution_options, path_argument, positive_int, seed_int
from systems.cli import scenario_option

if TYPE_CHECKING:
    from analysis.monte_carlo import Proportion
    from im_drake.publish import Publisher
    from systems.primitives import PrimitiveCase


def register(commands: argparse._SubParsersAction) -> None:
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


def _primitive(arguments: argparse.Namespace) -> int:
    import contextlib
    import functools

    if arguments.machine is not None:
        from im_drake.machine_file import load_machine as load
        from systems.environment import case_study_of

        if case_study_of(load(arguments.machine)).name == "reactor":
            return _reactor_primitive(arguments)
    if arguments.condition is not None:
        raise ValueError("--condition applies to the reactor (--machine reactor-drake)")

    from analysis.monte_carlo import monte_carlo
    from im_drake.cli import print_resumed
    from im_drake.machine import MachineError
    from im_drake.options import backend, check_output_folder, checkpoint
    from im_drake.publish import Publisher
    from systems.cli import lights_state, scenario_from
    from systems.primitive_specs import GRASP_EVENTS, POSE_SOURCES, STATE_NAMES
    from systems.primitives import PrimitiveCase, PrimitiveTrials

    lights = lights_state(arguments.state)
    source = arguments.pose_source
    if source is not None and source not in POSE_SOURCES:
        raise MachineError(
            f"--pose-source: unknown pose source {source!r} ({', '.join(POSE_SOURCES)})"
        )
    if arguments.event in GRASP_EVENTS:
        source = source or "M0"
    elif source is not None:
        raise MachineError(
            f"--pose-source applies to grasps ({', '.join(GRASP_EVENTS)}), not {arguments.event}"
        )
    case = PrimitiveCase(arguments.event, arguments.algorithm, lights, source or "")
    scenario = scenario_from(arguments)
    kept = None
    publisher = contextlib.nullcontext()
    if arguments.out is not None:
        check_output_folder(arguments.out)
        publisher = Publisher(arguments.out)
    with publisher:
        if arguments.out is not None:
            kept = checkpoint(arguments, arguments.out, {"scenario": repr(scenario)})
            publisher.keep(kept)
        result = monte_carlo(
            functools.partial(PrimitiveTrials, scenario),
            [case],
            arguments.episodes,
            arguments.seed,
            backend=backend(arguments),
            progress=not arguments.no_progress,
            checkpoint=kept,
        )[case]
        if kept is not None:
            target = _write_primitive(publisher, case, arguments, result)
            kept.remove()
    low, high = result.interval()
    condition = f", pose from {case.pose_source}" if case.pose_source else ""
    state = STATE_NAMES[lights]
    print(
        f"{case.event} {case.algorithm} ({state}{condition}): R = {result.estimate:.3f}  "
        f"95% Wilson [{low:.3f}, {high:.3f}]  ({result.successes}/{result.trials} episodes)"
    )
    print(f"mean measured error: {result.mean_error:.4g}; faults: {result.faults}")
    if kept is not None:
        print_resumed(kept)
        print(f"wrote {target}")
    return 0


def _write_primitive(
    publisher: Publisher, case: PrimitiveCase, arguments: argparse.Namespace, result: Proportion
) -> Path:
    """``primitive.json`` (the case, its sizes, the result and its Wilson interval) published."""
    import dataclasses

    from im_drake.results import strict_json

    record = {
        "case": dataclasses.asdict(case),
        "episodes": arguments.episodes,
        "seed": arguments.seed,
        "result": dataclasses.asdict(result),
        "interval": list(result.interval()),
    }
    path = publisher.scratch() / "primitive.json"
    path.write_text(strict_json(record) + "\n", encoding="utf-8")
    (target,) = publisher.publish([path], last="primitive.json")
    return target


def _reactor_primitive(arguments: argparse.Namespace) -> int:
    """``primitive`` for the reactor: one case's Monte Carlo with its Wilson interval."""
    import functools

    from analysis.monte_carlo import monte_carlo
    from im_drake.machine import MachineError
    from im_drake.options import backend
    from systems.reactor.primitive_specs import SPEC_OF, STATE_NAMES
    from systems.reactor.primitives import ReactorCase, ReactorTrials
    from systems.reactor.scenario import load_scenario

    if arguments.out is not None or arguments.pose_source is not None:
        raise MachineError("--out and --pose-source apply to Grab-Strut's primitives")
    text = arguments.state
    names = {
        **{str(i): i for i in range(len(STATE_NAMES))},
        **{n: i for i, n in enumerate(STATE_NAMES)},
    }
    if text not in names:
        raise MachineError(f"--state: unknown reactor state {text!r} ({', '.join(STATE_NAMES)})")
    spec = SPEC_OF.get(arguments.event)
    if spec is None:
        raise MachineError(f"unknown reactor event {arguments.event!r} ({', '.join(SPEC_OF)})")
    if spec.condition is None:
        raise MachineError(f"{arguments.event} has no spec of its own: nothing to measure")
    condition = arguments.condition or spec.condition.names[0]
    try:
        case = ReactorCase(arguments.event, arguments.algorithm, names[text], condition)
    except ValueError as error:
        raise MachineError(str(error)) from None
    scenario = None if arguments.scenario is None else load_scenario(arguments.scenario)
    result = monte_carlo(
        functools.partial(ReactorTrials, scenario),
        [case],
        arguments.episodes,
        arguments.seed,
        backend=backend(arguments),
        progress=not arguments.no_progress,
    )[case]
    low, high = result.interval()
    print(
        f"{case.event} {case.algorithm} ({STATE_NAMES[case.state]}, {spec.condition.name} "
        f"{condition}): R = {result.estimate:.3f}  95% Wilson [{low:.3f}, {high:.3f}]  "
        f"({result.successes}/{result.trials} episodes)"
    )
    print(
        f"mean measured error ({spec.error_unit}): {result.mean_error:.4g}; faults: {result.faults}"
    )
    return 0


def _shortened(name: str, width: int = 60) -> str:
    """``name`` cut to ``width`` characters (ending in "..."), for a figure's title."""
    return name if len(name) <= width else name[: width - 3] + "..."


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


ANALYSES = {"reactor": "analysis.reactor.analyze"}
"""The analysis of each case study other than Grab-Strut's (below), by case-study name: a module
with ``analyze(arguments, machine) -> int``."""


def _analyze(arguments: argparse.Namespace) -> int:
    if arguments.machine is not None:
        import importlib

        from im_drake.machine_file import load_machine as load
        from systems.environment import case_study_of

        machine = load(arguments.machine)
        study = case_study_of(machine).name
        if study in ANALYSES:
            return importlib.import_module(ANALYSES[study]).analyze(arguments, machine)
    if arguments.table is not None:
        raise ValueError(
            "--table: only the reactor's table twin is written (--machine reactor-drake)"
        )
    return _analyze_grab_strut(arguments)


def _analyze_grab_strut(arguments: argparse.Namespace) -> int:
    from analysis.agreement import agreement_rows, markdown_table, write_csv
    from analysis.grab_strut import (
        conditional_table,
        learned_reliabilities,
        measured_reliabilities,
        model_predictions,
        optima,
        read_monte_carlo_cache,
    )
    from analysis.storm import storm_optima_kept
    from im_drake.cli import print_resumed
    from im_drake.machine_file import load_machine
    from im_drake.options import backend, check_output_file, check_output_folder, checkpoint
    from im_drake.publish import Publisher
    from im_drake.results import strict_json
    from systems.primitives import all_cases
    from systems.scenario import GrabStrutScenario

    learned = None
    if arguments.learned is not None:
        summary = arguments.learned / "summary.json"
        if not summary.is_file():
            raise ValueError(f"--learned: no summary.json in {arguments.learned}")
        learned = learned_reliabilities(summary)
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
        machine = load_machine("grab-strut-drake")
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


def _verify(arguments: argparse.Namespace) -> int:
    from matplotlib.figure import Figure

    from analysis.pareto import pareto_front, plot_pareto_front
    from analysis.prism import prism_dtmc, prism_mdp
    from analysis.storm import storm_optimum, verify_learned
    from im_drake.design import TIE_TOLERANCE, enumerate_designs
    from im_drake.learned import read_learned
    from im_drake.machine import MachineError
    from im_drake.machine_file import load_machine
    from im_drake.options import check_output_folder
    from im_drake.publish import Publisher, file_stems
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
    if arguments.state is None:
        states = list(range(len(machine.states)))
    else:
        text = arguments.state
        try:
            states = [machine.parse_state(text)]
        except MachineError as error:
            raise ValueError(f"--state: {error}") from None
    learned = None
    if arguments.learned is not None:
        summary = arguments.learned / "summary.json"
        if not summary.is_file():
            raise ValueError(
                f"--learned: no summary.json in {arguments.learned} (give an `im-drake learn` "
                "output folder)"
            )
        learned = read_learned(summary, machine, states)

    def design_record(design) -> dict:
        return {
            "design": design.label,
            "task": design.task_string,
            "algorithms": list(design.algorithms),
            "reliability": design.reliability,
            "cost": design.cost,
            "J": design.objective,
        }

    stems = dict(zip(machine.states, file_stems(machine.name, machine.states), strict=True))

    def file_name(state: str, suffix: str) -> str:
        """Capped and distinct (``s 0`` and ``s_0`` would both be ``s_0``):
        :func:`im_drake.publish.file_stems`."""
        return stems[state] + suffix

    with Publisher(arguments.out) as publisher:
        texts: dict[str, str] = {}
        records: dict[str, dict] = {}
        figure = Figure(figsize=(5.5 * len(states), 4.2), layout="constrained")
        axes = figure.subplots(1, len(states), squeeze=False)[0]
        for ax, index in zip(axes, states, strict=True):
            state = machine.states[index]
            designs = enumerate_designs(machine, index)
            optimum = designs[0]
            storm = storm_optimum(machine, index)
            tied = abs(storm.design.objective - optimum.objective) <= TIE_TOLERANCE
            texts[file_name(state, ".prism")] = prism_mdp(machine, index)
            front = pareto_front(machine, index)
            record: dict = {
                "enumeration": design_record(optimum),
                "storm": {
                    "J": storm.value,
                    "design": design_record(storm.design),
                    "same_design": storm.design.choice == optimum.choice,
                    "agrees": abs(storm.value - optimum.objective) <= 1e-9 and tied,
                    "states": storm.states,
                    "transitions": storm.transitions,
                    "seconds": storm.seconds,
                },
                "pareto": {
                    "cost": front.cost.tolist(),
                    "reliability": front.reliability.tolist(),
                    "optimum_on_front": bool(
                        abs(front.max_reliability(optimum.cost) - optimum.reliability) <= 1e-9
                    ),
                },
                "prism": file_name(state, ".prism"),
            }
            if learned is not None:
                check = verify_learned(machine, index, learned[index])
                texts[file_name(state, "-learned.prism")] = prism_dtmc(
                    machine, index, learned[index]
                )
                record["learned"] = {
                    "keying": learned[index].keying,
                    "success_probability": check.success_probability,
                    "expected_cost": check.expected_cost,
                    "expected_J": check.expected_objective,
                    "J_gap": check.objective_gap,
                    "most_probable": design_record(check.most_probable),
                    "converged_to_optimum": check.converged_to_optimum,
                    "states": check.states,
                }
                record["prism_learned"] = file_name(state, "-learned.prism")
            records[state] = record
            plot_pareto_front(front, designs, machine.rho, ax)
            ax.set_title(f"{_shortened(machine.name)}, {_shortened(state)}")
        contexts = {e.id: list(e.context_values) for e in machine.events if e.context is not None}
        report = {
            "machine": {
                "name": machine.name,
                "file": str(arguments.machine),
                "rho": machine.rho,
                "states": list(machine.states),
                "contexts": contexts,
            },
            "learned": None
            if arguments.learned is None
            else str(arguments.learned / "summary.json"),
            "states": records,
        }

        # Everything is computed: write into the scratch folder inside --out, then publish.
        scratch = publisher.scratch()
        for name, text in texts.items():
            (scratch / name).write_text(text, encoding="utf-8")
        figure.savefig(scratch / "pareto.png", dpi=120)
        (scratch / "verify.json").write_text(strict_json(report) + "\n", encoding="utf-8")
        names = [*texts, "pareto.png", "verify.json"]
        written = publisher.publish([scratch / name for name in names], last="verify.json")
    width = max(len(machine.states[i]) for i in states) + 2
    where = f", per context value for {', '.join(contexts)}" if contexts else ""
    print(f"{machine.name} (rho = {machine.rho:g}): reliabilities from the machine file{where}")
    print()
    print('optimum per state: the enumeration against Storm\'s R{"J"}min=? [F "done"]')
    print(f"  {'state':<{width}}{'J enum':>10}{'J Storm':>10}  {'Storm':<11}{'states':>7}  design")
    for state, record in records.items():
        storm_record = record["storm"]
        verdict = (
            "same"
            if storm_record["same_design"]
            else "tied"
            if storm_record["agrees"]
            else "DIFFERS"
        )
        print(
            f"  {state:<{width}}{record['enumeration']['J']:>10.6f}{storm_record['J']:>10.6f}  "
            f"{verdict:<11}{storm_record['states']:>7}  {record['enumeration']['design']}"
        )
    if learned is not None:
        keying = {learned[i].keying for i in states}
        print()
        print(
            f"learned machine ({arguments.learned / 'summary.json'}, automata keyed by "
            f"{', '.join(sorted(keying))}) as a DTMC"
        )
        print(
            f"  {'state':<{width}}{'P(success)':>11}{'E[cost]':>9}{'E[J]':>8}{'J*':>8}"
            f"{'E[J]-J*':>9}  most probable design"
        )
        for state, record in records.items():
            row = record["learned"]
            print(
                f"  {state:<{width}}{row['success_probability']:>11.4f}"
                f"{row['expected_cost']:>9.4f}{row['expected_J']:>8.4f}"
                f"{record['enumeration']['J']:>8.4f}{row['J_gap']:>9.4f}  "
                f"{row['most_probable']['design']}"
            )
    print()
    print("reliability-cost Pareto front (Storm): vertices C -> R; the J-optimal design on it?")
    for state, record in records.items():
        pareto = record["pareto"]
        vertices = ", ".join(
            f"{c:.3g} -> {r:.3f}"
            for c, r in zip(pareto["cost"], pareto["reliability"], strict=True)
        )
        on_front = "yes" if pareto["optimum_on_front"] else "NO"
        print(f"  {state:<{width}}{vertices}; optimum on the front: {on_front}")
    print()
    for path in written:
        print(f"wrote {path}")
    return 0

"""The ``im-drake`` command line.

Core commands (``reproduce``, ``learn``) live here; packages that depend on this one (Drake
simulations in ``systems``, model-based analysis in ``analysis``) add their commands and
environments through the entry-point groups ``im_drake.commands`` and ``im_drake.environments``,
so that this package never imports them.
"""

from __future__ import annotations

import argparse
import gc
import re
import sys
from collections.abc import Callable, Sequence
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

from im_drake.checkpoint import Checkpoint
from im_drake.environment import EnvironmentPlugin
from im_drake.execution import ExecutionError, Interrupted, Terminated, stop_on_sigterm
from im_drake.experiment import (
    PAPER_FORGETTING,
    EnvironmentFactory,
    ExperimentResult,
    ExperimentSettings,
    Schedule,
)
from im_drake.hierarchy import KEYINGS
from im_drake.jobs import CompareReport, LearnReport, compare_into, learn_into, reproduce_into
from im_drake.learner import PriorBelief
from im_drake.machine import Machine, MachineError
from im_drake.machine_file import load_machine
from im_drake.options import (
    OUT_HELP,
    UsageError,
    backend,
    execution_options,
    forgetting_option,
    iterations_list,
    path_argument,
    positive_int,
    progress_option,
    seed_int,
    split_list,
    state_option,
)
from im_drake.priors import load_prior
from im_drake.schemes import SCHEMES, Scheme, parse_scheme

if TYPE_CHECKING:
    from im_drake.compare import CompareSettings

COMMAND_GROUP = "im_drake.commands"
ENVIRONMENT_GROUP = "im_drake.environments"


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, ``im-drake: error: ...`` (exit status 2 from
    :func:`main`), for the main command and every subcommand (the subparsers, also those that
    installed packages register, are made of this class)."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{message} (see '{self.prog} --help')")


def main(argv: Sequence[str] | None = None) -> int:
    unraisable = sys.unraisablehook
    try:
        arguments = build_parser().parse_args(argv)
        with stop_on_sigterm():
            return arguments.handler(arguments)
    except (MachineError, UsageError, ValueError, ExecutionError) as error:
        print(f"im-drake: error: {one_line(str(error))}", file=sys.stderr)
        return 2
    except Interrupted as stop:
        sys.unraisablehook = _ignore_unraisable
        print(f"im-drake: {one_line(str(stop))}", file=sys.stderr)
        return 130
    except KeyboardInterrupt as stop:
        sys.unraisablehook = _ignore_unraisable
        how = "terminated" if isinstance(stop, Terminated) else "interrupted"
        print(f"im-drake: {how}; nothing was written", file=sys.stderr)
        return 130
    finally:
        if sys.unraisablehook is _ignore_unraisable:
            # The interrupt's traceback held the frames it stopped; they are freed on leaving the
            # handler (and here, those in reference cycles) before the hook is put back.
            gc.collect()
            sys.unraisablehook = unraisable


def _ignore_unraisable(_: object) -> None:
    """After an interrupt, the errors of objects it left half-built as they are freed: an
    interrupt inside ``zipfile.ZipFile.__init__`` (numpy writing a unit or an output) leaves one
    whose ``__del__`` fails, which Python would print after the command's one line."""


def one_line(message: str) -> str:
    """``message`` as one line safe to print on a terminal: each line break (and the white space
    around it) made one space, then every character that is not printable (controls such as ESC
    or VT, the line and paragraph separators, NEL, format characters such as U+202E or U+200B)
    written as its escape, ``\\x1b``, ``\\u2028``: a name in a message can neither act on the
    terminal nor break the line."""
    flat = re.sub(r"\s*[\r\n]+\s*", " ", message.strip())
    return "".join(c if c.isprintable() else ascii(c)[1:-1] for c in flat)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="im-drake",
        description=(
            "Hierarchical reinforcement learning for Intelligent Machines (Lima & Saridis): a "
            "two-level learning stochastic automaton that learns which task and which primitive "
            "algorithms to use from success/failure feedback."
        ),
    )
    parser.add_argument("--version", action="version", version=_version())
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_reproduce(commands)
    _add_learn(commands)
    _add_compare(commands)
    for entry_point in metadata.entry_points(group=COMMAND_GROUP):
        try:
            register: Callable[[argparse._SubParsersAction], None] = entry_point.load()
        except ImportError:  # the package providing these commands is not importable here
            continue
        register(commands)
    return parser


# -- the commands' options -----------------------------------------------------------------------


def _add_reproduce(commands: argparse._SubParsersAction) -> None:
    reproduce = commands.add_parser(
        "reproduce",
        help="run the paper's experiment (Figures 1-2) on its Table 1",
        description=(
            "The paper's experiment on the Grab-Strut machine shipped with the package: 50 runs "
            "of 800 iterations, lights switched off (state 0 -> 1) after iteration 400 without the "
            f"machine being told, reliability estimates with forgetting factor {PAPER_FORGETTING}. "
            "Writes curves.csv, summary.json and the figures, and prints the off-line optimum per "
            "state against the most probable design at the end of that state's phase."
        ),
    )
    reproduce.add_argument(
        "--out",
        type=path_argument,
        default=Path("out/reproduce"),
        help=f"{OUT_HELP} (default: out/reproduce)",
    )
    reproduce.add_argument(
        "--runs", type=positive_int, default=50, help="independent runs (default: 50)"
    )
    reproduce.add_argument(
        "--iterations",
        type=_reproduce_iterations,
        default=800,
        help="iterations per run, >= 2: the lights switch off after half of them (default: 800)",
    )
    reproduce.add_argument(
        "--seed", type=seed_int, default=0, help="seed of all randomness (default: 0)"
    )
    progress_option(reproduce)
    execution_options(reproduce)
    reproduce.set_defaults(handler=_reproduce)


def _add_learn(commands: argparse._SubParsersAction) -> None:
    learn = commands.add_parser(
        "learn",
        help="run the HLSA on any machine file",
        description=(
            "Run R independent HLSAs on MACHINE.toml for T iterations and write curves.csv, "
            "summary.json and figures (plus runs.npz with --keep-runs)."
        ),
    )
    learn.add_argument(
        "machine",
        type=path_argument,
        metavar="MACHINE.toml",
        help="machine file (docs/machine-file.md), or a shipped machine: grab-strut (Table 1), "
        "grab-strut-drake (for --env drake), grab-strut-drake-table (its Monte Carlo table) or "
        "sense-filter-control (a sensor that decides which filter works)",
    )
    learn.add_argument(
        "--runs", type=positive_int, default=50, help="independent runs (default: 50)"
    )
    learn.add_argument(
        "--iterations", type=positive_int, default=800, help="iterations per run (default: 800)"
    )
    _schedule_options(
        learn,
        state="initial environment state, by name or index; a name wins over an index (a state "
        'named "1" is that state, not state 1) (default: 0)',
        switch="switch the environment state after iteration K (K < --iterations)",
        observed="the machine observes the state: one set of automata per state "
        "(default: one shared set)",
    )
    _forgetting_option(learn, "reliability estimate")
    learn.add_argument(
        "--propagation",
        choices=("best", "expected"),
        default="best",
        help="event R and C for the task cost: the best-rated algorithm's, or the "
        "probability-weighted mean (default: best)",
    )
    _learning_options(learn)
    _environment_option(learn, "Bernoulli draws from the machine file")
    learn.add_argument(
        "--scenario",
        type=path_argument,
        default=None,
        metavar="FILE",
        help="TOML file of overrides of the simulated environment's scenario (--env drake: "
        "fields of systems.grab_strut.scenario.GrabStrutScenario, e.g. [station.contact] "
        "stiffness_range = [1e9, 1e9]; see docs/drake-station.md)",
    )
    learn.add_argument(
        "--keep-runs", action="store_true", help="also write every run's trajectories to runs.npz"
    )
    learn.add_argument("--out", type=path_argument, required=True, help=OUT_HELP)
    progress_option(learn)
    execution_options(learn)
    learn.set_defaults(handler=_learn)


def _add_compare(commands: argparse._SubParsersAction) -> None:
    compare = commands.add_parser(
        "compare",
        help="run several learning schemes side by side against the off-line optimum",
        description=(
            "Run every scheme of --schemes on the same environment random numbers and record, per "
            "iteration: the fraction of runs whose recommended design (least estimated J) is "
            "within 0.01 of J* (with its Wilson interval), the expected J of the policy minus "
            "J*, and the cumulative regret in J. Writes compare.csv and compare.png and prints "
            "the measures at the end of each phase (and at --at)."
        ),
    )
    compare.add_argument(
        "machine",
        type=path_argument,
        metavar="MACHINE.toml",
        help="machine file or shipped machine",
    )
    compare.add_argument(
        "--schemes",
        default="fu,thompson",
        help="comma-separated schemes, each NAME[:PARAM=VALUE;...][@KEYING], ';' between "
        f"parameters, '@event'/'@task'/'@context' for a keying of its own (schemes: "
        f"{', '.join(SCHEMES)}; default: fu,thompson)",
    )
    compare.add_argument(
        "--runs", type=positive_int, default=500, help="runs per scheme (default: 500)"
    )
    compare.add_argument(
        "--iterations", type=positive_int, default=400, help="iterations per run (default: 400)"
    )
    _schedule_options(
        compare,
        state="initial environment state, by index or name (default: 0)",
        switch="switch the state after iteration K",
        observed="the machine observes the environment state",
    )
    compare.add_argument(
        "--truth",
        type=path_argument,
        default=None,
        metavar="MACHINE.toml",
        help="machine file whose reliabilities give J* and the table outcomes (default: the "
        "machine itself); e.g. grab-strut-drake-table for grab-strut-drake --env drake",
    )
    compare.add_argument(
        "--at", default="", metavar="T1,T2,...", help="also print the measures at these iterations"
    )
    _learning_options(compare, schemes=False)
    _forgetting_option(compare, "fu/pursuit reliability estimate")
    _environment_option(compare, "Bernoulli draws from the truth table")
    compare.add_argument("--out", type=path_argument, required=True, help="output folder")
    progress_option(compare)
    execution_options(compare, resumable=False)
    compare.set_defaults(handler=_compare)


def _schedule_options(
    parser: argparse.ArgumentParser, state: str, switch: str, observed: str
) -> None:
    """``--state``, ``--switch-at``, ``--switch-to`` and ``--observed`` (read by
    :func:`_schedule`), with the command's own help texts."""
    parser.add_argument("--state", default="0", help=state)
    parser.add_argument("--switch-at", type=positive_int, metavar="K", help=switch)
    parser.add_argument(
        "--switch-to", default=None, help="state after the switch (default: the next state)"
    )
    parser.add_argument("--observed", action="store_true", help=observed)


def _forgetting_option(parser: argparse.ArgumentParser, estimate: str) -> None:
    parser.add_argument(
        "--forgetting",
        type=float,
        default=1.0,
        metavar="B",
        help=f"forgetting factor of the {estimate}, in (0, 1]; 1 is the plain recursive mean of "
        "eq. 2 (default: 1)",
    )


def _environment_option(parser: argparse.ArgumentParser, table: str) -> None:
    parser.add_argument(
        "--env",
        default="table",
        help=f"environment: table ({table}) or one registered by an installed package "
        f"({', '.join(_environment_names()) or 'none installed'})",
    )


def _learning_options(parser: argparse.ArgumentParser, schemes: bool = True) -> None:
    """The options that choose how the machine learns, shared by ``learn`` and ``compare``."""
    parser.add_argument(
        "--coordination",
        choices=KEYINGS,
        default="context",
        help="what the Coordination automata and their reliability statistics are keyed by: "
        "the event (the paper's), the (task, event) pair, or the event's context as the machine "
        "file declares it (the same as 'event' for a machine without contexts; default: context)",
    )
    if schemes:
        parser.add_argument(
            "--scheme",
            default="fu",
            metavar="NAME[:PARAM=VALUE,...]",
            help=f"learning scheme: {', '.join(SCHEMES)} (default: fu, the paper's; see "
            "docs/design.md for each scheme's parameters)",
        )
    parser.add_argument(
        "--seed", type=seed_int, default=0, help="seed of all randomness, >= 0 (default: 0)"
    )
    parser.add_argument(
        "--prior",
        type=path_argument,
        default=None,
        metavar="FILE",
        help="model-based reliabilities as Beta priors: the agreement.csv of `im-drake analyze` "
        "or a TOML prior file (docs/design.md, 'Learning schemes')",
    )
    parser.add_argument(
        "--prior-strength",
        type=float,
        default=None,
        metavar="N",
        help="pseudo-observations of every prior reliability (default: from the file: its "
        "'strength', or derived from the model's bound)",
    )


def _reproduce_iterations(text: str) -> int:
    value = positive_int(text)
    if value < 2:
        raise argparse.ArgumentTypeError(
            f"reproduce switches the lights off after half of the iterations, so it needs >= 2, "
            f"got {value}"
        )
    return value


def _version() -> str:
    try:
        return metadata.version("im_drake")
    except metadata.PackageNotFoundError:
        return "unknown"


# -- the commands: parse, one library call (im_drake.jobs), print ------------------------------


def _reproduce(arguments: argparse.Namespace) -> int:
    report = reproduce_into(
        arguments.out,
        arguments.runs,
        arguments.iterations,
        arguments.seed,
        progress=not arguments.no_progress,
        backend=backend(arguments),
        restart=arguments.restart,
    )
    print_learn_report(report)
    return 0


def _learn(arguments: argparse.Namespace) -> int:
    machine = load_machine(arguments.machine)
    settings = _learn_settings(arguments, machine)
    factory, scenario = with_scenario(
        environment_factory(arguments.env), arguments.scenario, arguments.env
    )
    if factory is None and not machine.has_reliabilities:
        simulated = ", ".join(_environment_names())
        raise UsageError(
            f"{arguments.machine}: the table environment needs a 'reliability' for every "
            f"algorithm; missing at {machine.missing_reliabilities_listed()}: add "
            f"'reliability = [...]' to each (docs/machine-file.md)"
            + (f", or run a simulated environment (--env {simulated})" if simulated else "")
        )
    report = learn_into(
        arguments.out,
        machine,
        settings,
        factory,
        machine_file=str(arguments.machine),
        # A run resumed with another scenario would be another run.
        fingerprint={} if scenario is None else {"scenario": repr(scenario)},
        keep_trajectories=arguments.keep_runs,
        progress=not arguments.no_progress,
        backend=backend(arguments),
        restart=arguments.restart,
    )
    print_learn_report(report)
    return 0


def _compare(arguments: argparse.Namespace) -> int:
    machine = load_machine(arguments.machine)
    truth = machine if arguments.truth is None else load_machine(arguments.truth)
    at = iterations_list(arguments.at, arguments.iterations)
    settings = _compare_settings(arguments, machine)
    report = compare_into(
        arguments.out,
        machine,
        settings,
        truth,
        environment_factory(arguments.env),
        progress=not arguments.no_progress,
        backend=backend(arguments),
    )
    print_compare_report(report, at)
    return 0


def _learning_settings(arguments: argparse.Namespace, machine: Machine) -> dict[str, object]:
    """The :class:`~im_drake.experiment.LearningSettings` fields ``learn`` and ``compare`` share."""
    return {
        "runs": arguments.runs,
        "iterations": arguments.iterations,
        "schedule": _schedule(machine, arguments),
        "observed": arguments.observed,
        "coordination": arguments.coordination,
        "forgetting": forgetting_option(arguments.forgetting),
        "seed": arguments.seed,
        "prior": _prior(arguments, machine),
    }


def _learn_settings(arguments: argparse.Namespace, machine: Machine) -> ExperimentSettings:
    return ExperimentSettings(
        **_learning_settings(arguments, machine),  # type: ignore[arg-type]
        propagation=arguments.propagation,
        scheme=_scheme(arguments.scheme),
    )


def _compare_settings(arguments: argparse.Namespace, machine: Machine) -> CompareSettings:
    from im_drake.compare import CompareSettings

    common = _learning_settings(arguments, machine)
    specs = tuple(_compare_entry(entry) for entry in split_list(arguments.schemes))
    if not specs:
        raise UsageError("--schemes: name at least one scheme")
    if len(set(specs)) != len(specs):
        raise UsageError(f"--schemes: a scheme is named twice ({arguments.schemes})")
    return CompareSettings(schemes=specs, **common)  # type: ignore[arg-type]


def _scheme(spec: str, option: str = "--scheme") -> Scheme:
    try:
        return parse_scheme(spec)
    except ValueError as error:
        raise UsageError(f"{option}: {error}") from None


def _prior(arguments: argparse.Namespace, machine: Machine) -> PriorBelief | None:
    if arguments.prior is None:
        if arguments.prior_strength is not None:
            raise UsageError("--prior-strength needs --prior FILE")
        return None
    return load_prior(arguments.prior, machine, arguments.prior_strength)


def _schedule(machine: Machine, arguments: argparse.Namespace) -> Schedule:
    initial = state_option(machine, arguments.state, "--state")
    if arguments.switch_at is not None and arguments.switch_at >= arguments.iterations:
        raise UsageError(
            f"--switch-at {arguments.switch_at} must be below --iterations "
            f"{arguments.iterations}: the state switches after iteration K"
        )
    if arguments.switch_at is not None:
        after = (
            state_option(machine, arguments.switch_to, "--switch-to")
            if arguments.switch_to is not None
            else (initial + 1) % len(machine.states)
        )
        return Schedule.switch(initial, after, at=arguments.switch_at)
    if arguments.switch_to is not None:
        raise UsageError("--switch-to needs --switch-at K")
    return Schedule.constant(initial)


def _compare_entry(entry: str) -> str:
    """``NAME[:P=V;...][@KEYING]`` of ``--schemes`` in its canonical form."""
    spec, at, keying = entry.partition("@")
    if at and keying.strip() not in KEYINGS:
        raise UsageError(
            f"--schemes: {entry!r}: unknown keying {keying.strip()!r} after '@' (keyings: "
            f"{', '.join(KEYINGS)})"
        )
    name, colon, _ = spec.partition(":")
    if not colon and "=" in name:
        head, semicolon, parameters = name.partition(";")
        if semicolon:
            raise UsageError(
                f"--schemes: {entry!r}: write ':' after the scheme name "
                f"({head.strip()}:{parameters.strip()})"
            )
        raise UsageError(
            f"--schemes: {entry!r}: is a parameter, not a scheme: in --schemes the parameters of "
            "one scheme are separated by ';' (e.g. thompson:base=1;trust=0.5)"
        )
    canonical = _scheme(spec.replace(";", ","), "--schemes").spec
    return canonical + (f"@{keying.strip()}" if at else "")


# -- environments --------------------------------------------------------------------------------


def _environment_names() -> list[str]:
    return sorted(
        entry_point.name for entry_point in metadata.entry_points(group=ENVIRONMENT_GROUP)
    )


def environment_factory(name: str) -> EnvironmentFactory | None:
    """None for the table environment, else the factory an installed package registered."""
    if name == "table":
        return None
    for entry_point in metadata.entry_points(group=ENVIRONMENT_GROUP):
        if entry_point.name == name:
            plugin = entry_point.load()
            if not isinstance(plugin, EnvironmentPlugin):
                raise UsageError(
                    f"--env {name}: {entry_point.value} is not an "
                    "im_drake.environment.EnvironmentPlugin (reinstall the package providing it)"
                )
            return plugin
    known = ", ".join(["table", *_environment_names()])
    raise UsageError(f"unknown environment {name!r} (known: {known})")


def with_scenario(
    factory: EnvironmentFactory | None, scenario: Path | None, env: str
) -> tuple[EnvironmentFactory | None, object | None]:
    """``factory`` bound to the scenario read from ``scenario`` (when given), read here, before
    any work, by the environment's ``load_scenario`` (which raises naming the file and field),
    and that scenario (None without ``scenario``)."""
    if scenario is None:
        return factory, None
    if not isinstance(factory, EnvironmentPlugin) or factory.load_scenario is None:
        raise UsageError(f"--scenario: the {env} environment takes no scenario (use --env drake)")
    bound = factory.with_scenario(scenario)
    return bound, bound.scenario


# -- printers ------------------------------------------------------------------------------------


def print_resumed(kept: Checkpoint) -> None:
    _print_resumed(kept.resumed, kept.folder)


def _print_resumed(units: int, folder: Path) -> None:
    if units:
        print(f"resumed: {units} finished unit(s) re-used from {folder}")


def print_learn_report(report: LearnReport) -> None:
    """What ``learn`` and ``reproduce`` print: the resumed units, the run, the off-line optimum
    per state against the learned design, the files written."""
    _print_resumed(report.resumed, report.checkpoint)
    print_report(report.result, report.written)


def print_report(result: ExperimentResult, written: Sequence[Path]) -> None:
    from im_drake.results import phase_reports

    print(
        f"{result.machine.name}: {result.settings.runs} runs x {result.settings.iterations} "
        f"iterations against the {result.environment} environment in "
        f"{result.learning_seconds:.2f} s"
    )
    reports = phase_reports(result)
    if reports and reports[0].optimum is not None:
        print()
        print("Off-line optimum per state (machine file's reliabilities) against the most probable")
        print("design at the end of that state's phase (mean probabilities over runs):")
        for report in reports:
            state = result.machine.states[report.phase.state]
            phase = f"iterations {report.phase.first}-{report.phase.last}"
            print(f"  {state} ({phase}):")
            print(f"    optimum  J={report.optimum.objective:.3f}  {report.optimum.label}")
            print(f"    learned  J={report.learned.objective:.3f}  {report.learned.label}")
            print(f"    {'agrees' if report.agrees else 'differs'}")
    print()
    for path in written:
        print(f"wrote {path}")


def print_compare_report(report: CompareReport, at: Sequence[int]) -> None:
    """What ``compare`` prints: J* per state, the measures at the end of each phase and at
    ``at``, each scheme's time, the files written."""
    from im_drake.compare import format_table

    result, settings = report.result, report.result.settings
    machine = result.machine
    phase_ends = [first - 1 for first, _ in settings.schedule.changes[1:]] + [settings.iterations]
    print(
        f"{machine.name}: {len(settings.schemes)} scheme(s) x {settings.runs} runs x "
        f"{settings.iterations} iterations against the {result.environment} environment "
        f"(J* from {result.truth.name}; Coordination keyed by {settings.coordination})"
    )
    for state, design in result.optimum.items():
        print(f"  J* {machine.states[state]}: {design.objective:.4f}  {design.label}")
    print()
    print(format_table(result, sorted(set(phase_ends) | set(at))))
    print()
    for curves in result.curves:
        print(f"  {curves.scheme}: {curves.seconds:.2f} s")
    print()
    for path in report.written:
        print(f"wrote {path}")


if __name__ == "__main__":
    sys.exit(main())

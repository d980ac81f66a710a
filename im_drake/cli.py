"""The ``im-drake`` command line.

Core commands (``reproduce``, ``learn``) live here; packages that depend on this one (Drake
simulations in ``systems``, model-based analysis in ``analysis``) add their commands and
environments through the entry-point groups ``im_drake.commands`` and ``im_drake.environments``,
so that this package never imports them.
"""

from __future__ import annotations

import argparse
import gc
import json
import re
import sys
import tempfile
from collections.abc import Callable, Sequence
from importlib import metadata
from pathlib import Path
from typing import NoReturn

from tqdm import tqdm

from im_drake.checkpoint import Checkpoint
from im_drake.environment import EnvironmentPlugin
from im_drake.execution import (
    SCHEDULER_VARIABLE,
    Backend,
    ExecutionError,
    Interrupted,
    Terminated,
    stop_on_sigterm,
)
from im_drake.experiment import (
    PAPER_FORGETTING,
    EnvironmentFactory,
    ExperimentResult,
    ExperimentSettings,
    Schedule,
    run_experiment,
)
from im_drake.hierarchy import KEYINGS
from im_drake.learner import PriorBelief
from im_drake.machine import Machine, MachineError, default_machine_path, load_machine
from im_drake.priors import load_prior
from im_drake.publish import BOOKKEEPING, Publisher, refuse_inside_bookkeeping
from im_drake.schemes import SCHEMES, Scheme, parse_scheme

"""Forgetting factor of ``reproduce``: the paper used one but does not give its value."""

COMMAND_GROUP = "im_drake.commands"
ENVIRONMENT_GROUP = "im_drake.environments"


class UsageError(Exception):
    """A command-line input problem, reported as one line without a traceback."""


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
    _progress_option(reproduce)
    execution_options(reproduce)
    reproduce.set_defaults(handler=_reproduce)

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
    learn.add_argument(
        "--state",
        default="0",
        help="initial environment state, by name or index; a name wins over an index (a state "
        'named "1" is that state, not state 1) (default: 0)',
    )
    learn.add_argument(
        "--switch-at",
        type=positive_int,
        metavar="K",
        help="switch the environment state after iteration K (K < --iterations)",
    )
    learn.add_argument(
        "--switch-to", default=None, help="state after the switch (default: the next state)"
    )
    learn.add_argument(
        "--observed",
        action="store_true",
        help="the machine observes the state: one set of automata per state "
        "(default: one shared set)",
    )
    learn.add_argument(
        "--forgetting",
        type=float,
        default=1.0,
        metavar="B",
        help="forgetting factor of the reliability estimate, in (0, 1]; 1 is the plain "
        "recursive mean of eq. 2 (default: 1)",
    )
    learn.add_argument(
        "--propagation",
        choices=("best", "expected"),
        default="best",
        help="event R and C for the task cost: the best-rated algorithm's, or the "
        "probability-weighted mean (default: best)",
    )
    _learning_options(learn)
    learn.add_argument(
        "--env",
        default="table",
        help="environment: table (Bernoulli draws from the machine file) or one registered "
        f"by an installed package ({', '.join(_environment_names()) or 'none installed'})",
    )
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
    _progress_option(learn)
    execution_options(learn)
    learn.set_defaults(handler=_learn)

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
    compare.add_argument(
        "--state", default="0", help="initial environment state, by index or name (default: 0)"
    )
    compare.add_argument(
        "--switch-at", type=positive_int, metavar="K", help="switch the state after iteration K"
    )
    compare.add_argument(
        "--switch-to", default=None, help="state after the switch (default: the next state)"
    )
    compare.add_argument(
        "--observed", action="store_true", help="the machine observes the environment state"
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
        "--at",
        default="",
        metavar="T1,T2,...",
        help="also print the measures at these iterations",
    )
    _learning_options(compare, schemes=False, forgetting=True)
    compare.add_argument(
        "--env",
        default="table",
        help="environment: table (Bernoulli draws from the truth table) or a registered one "
        f"({', '.join(_environment_names()) or 'none installed'})",
    )
    compare.add_argument("--out", type=path_argument, required=True, help="output folder")
    _progress_option(compare)
    execution_options(compare, resumable=False)
    compare.set_defaults(handler=_compare)

    for entry_point in metadata.entry_points(group=COMMAND_GROUP):
        try:
            register: Callable[[argparse._SubParsersAction], None] = entry_point.load()
        except ImportError:  # the package providing these commands is not importable here
            continue
        register(commands)
    return parser


def _learning_options(
    parser: argparse.ArgumentParser, schemes: bool = True, forgetting: bool = False
) -> None:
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
    if forgetting:
        parser.add_argument(
            "--forgetting",
            type=float,
            default=1.0,
            metavar="B",
            help="forgetting factor of the fu/pursuit reliability estimate, in (0, 1]; 1 is the "
            "plain recursive mean of eq. 2 (default: 1)",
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


OUT_HELP = (
    "output folder; a new run replaces the files an earlier run of this command wrote there "
    "(curves.csv, summary.json, runs.npz, curves-*.png) and leaves other files alone; one command "
    "at a time per folder, which keeps its checkpoint in --out/.checkpoint"
)

CHECKPOINT_FOLDER = BOOKKEEPING
"""The checkpoint of a command, inside its ``--out`` (removed once the outputs are written)."""


def execution_options(
    parser: argparse.ArgumentParser, *, resumable: bool = True, workers: int | None = 1
) -> None:
    """Add the options of where the work runs (``--workers``, ``--cluster``, ``--scheduler``)
    and, for a ``resumable`` command, ``--restart`` (see :func:`backend`). ``workers`` is the
    default of ``--workers`` (None: the command's own choice)."""
    group = parser.add_argument_group("execution")
    group.add_argument(
        "--workers",
        type=positive_int,
        default=workers,
        help="local worker processes; 1 runs everything in this process "
        f"(default: {workers or 'each notebook its own'})",
    )
    group.add_argument(
        "--cluster",
        metavar="local[:N]",
        default=None,
        help="run on a local Dask cluster of N worker processes (default N: --workers)",
    )
    group.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="run on the Dask cluster of the scheduler at ADDRESS, e.g. tcp://host:8786 "
        f"(default: ${SCHEDULER_VARIABLE} when set)",
    )
    if resumable:
        group.add_argument(
            "--restart",
            action="store_true",
            help=f"discard the checkpoint in --out/{CHECKPOINT_FOLDER} and start afresh (without "
            "it, an interrupted run of the same arguments is resumed and one of other arguments "
            "is refused)",
        )


def backend(arguments: argparse.Namespace) -> Backend:
    """The execution backend of the options added by :func:`execution_options`, its scheduler
    (if any) reached before any work."""
    chosen = Backend.choose(arguments.workers, arguments.cluster, arguments.scheduler)
    chosen.check()
    return chosen


def checkpoint(
    arguments: argparse.Namespace, out: Path, context: dict[str, object] | None = None
) -> Checkpoint:
    """The checkpoint of a resumable command writing into ``out``; ``context`` joins its
    fingerprint (what else makes the run this run, e.g. its scenario)."""
    return Checkpoint(out / CHECKPOINT_FOLDER, restart=arguments.restart, context=context)


def print_resumed(kept: Checkpoint) -> None:
    if kept.resumed:
        print(f"resumed: {kept.resumed} finished unit(s) re-used from {kept.folder}")


def check_output_folder(path: Path, option: str = "--out") -> None:
    """Fail before any work (:class:`UsageError`) unless ``path`` can be a folder written into:
    an existing folder, or creatable inside a writable existing folder, and not inside another
    folder's bookkeeping (:func:`~im_drake.publish.refuse_inside_bookkeeping`)."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"{option} {path}: exists and is not a folder; give a folder path")
    refuse_inside_bookkeeping(path, option)
    _check_writable(path if path.is_dir() else _existing_ancestor(path, option), path, option)


def check_output_file(path: Path, option: str = "--out") -> None:
    """Fail before any work (:class:`UsageError`) unless ``path`` can be written as a file."""
    if path.is_dir():
        raise UsageError(f"{option} {path}: is a folder; give a file path")
    _check_writable(_existing_ancestor(path, option), path, option)


def _existing_ancestor(path: Path, option: str) -> Path:
    ancestor = path.absolute().parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise UsageError(
            f"{option} {path}: {ancestor} is a file, not a folder; choose another path"
        )
    return ancestor


def _check_writable(folder: Path, path: Path, option: str) -> None:
    try:
        Path(tempfile.mkdtemp(prefix=".im-drake-probe-", dir=folder)).rmdir()
    except OSError as error:
        raise UsageError(
            f"{option} {path}: cannot write in {folder} ({error.strerror}); choose a writable place"
        ) from None


KEEP_RUNS_WARNING_BYTES = 256 * 2**20
"""``--keep-runs`` warns (before the work) when the trajectories take more than this."""


def check_keep_runs(machine: Machine, settings: ExperimentSettings) -> None:
    """Before a ``--keep-runs`` run: the size of its trajectories, a warning line when large and
    a :class:`UsageError` when the memory they need (the trajectories twice: the workers'
    records and their concatenation) exceeds the memory available."""
    quantities, sets, width = settings.make_learner(machine, 1).snapshot().shape[:3]
    size = settings.iterations * quantities * sets * width * settings.runs * 8
    needed = 2 * size
    sizes = f"{settings.runs} runs x {settings.iterations} iterations"
    check_memory(
        needed,
        f"--keep-runs: the trajectories of {sizes}",
        "fewer --runs or --iterations, or leave out --keep-runs",
    )
    if size > KEEP_RUNS_WARNING_BYTES:
        print(
            f"im-drake: warning: --keep-runs: the trajectories of {sizes} take {_gb(size)} "
            f"(about {_gb(needed)} of memory at the end; runs.npz and the checkpoint up to "
            f"{_gb(size)} each on disk)",
            file=sys.stderr,
        )


def check_memory(needed: int, what: str, fix: str) -> None:
    """Fail before any work (:class:`UsageError`) when ``what`` needs more memory (bytes) than
    is available: it says how much each, and ``fix``."""
    available = _available_memory()
    if available is not None and needed > available:
        raise UsageError(
            f"{what} need about {_gb(needed)} of memory and {_gb(available)} is available: {fix}"
        )


def check_record_memory(machine: Machine, settings: ExperimentSettings, episodes: bool) -> None:
    """Before a learning run: the memory its per-iteration records take
    (:meth:`ExperimentSettings.record_bytes`) must be available."""
    check_memory(
        settings.record_bytes(machine, episodes),
        f"the records of {settings.runs} runs x {settings.iterations} iterations",
        "give fewer --runs or --iterations",
    )


def _available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux MemAvailable), None if unknown."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def _gb(size: int) -> str:
    return f"{size / 1e9:.1f} GB"


def _progress_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-progress", action="store_true", help="do not show a progress bar")


def _whole_number(text: str, minimum: int, what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"{what} >= {minimum}, got {value}")
    return value


def seed_int(text: str) -> int:
    """argparse type: a seed, a whole number >= 0."""
    return _whole_number(text, 0, "a seed must be")


def _reproduce_iterations(text: str) -> int:
    value = positive_int(text)
    if value < 2:
        raise argparse.ArgumentTypeError(
            f"reproduce switches the lights off after half of the iterations, so it needs >= 2, "
            f"got {value}"
        )
    return value


def positive_int(text: str) -> int:
    """argparse type: a whole number >= 1."""
    return _whole_number(text, 1, "must be")


def path_argument(text: str) -> Path:
    """argparse type: a file or folder path. An empty one (an unset shell variable, say) is an
    error: ``Path("")`` would be the current folder."""
    if not text:
        raise argparse.ArgumentTypeError(
            "the path is empty; give a file or folder path ('.' for the current folder)"
        )
    return Path(text)


def _version() -> str:
    try:
        return metadata.version("im_drake")
    except metadata.PackageNotFoundError:
        return "unknown"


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


def _reproduce(arguments: argparse.Namespace) -> int:
    machine = load_machine()
    settings = ExperimentSettings.paper(arguments.runs, arguments.iterations, arguments.seed)
    check_output_folder(arguments.out)
    check_record_memory(machine, settings, episodes=False)
    with Publisher(arguments.out) as publisher:
        kept = checkpoint(arguments, arguments.out)
        publisher.keep(kept)
        result = run_experiment(
            machine,
            settings,
            progress=not arguments.no_progress,
            backend=backend(arguments),
            checkpoint=kept,
        )
        written = write_outputs(result, publisher, str(default_machine_path()))
        kept.remove()
    print_resumed(kept)
    print_report(result, written)
    return 0


def _learn(arguments: argparse.Namespace) -> int:
    machine = load_machine(arguments.machine)
    schedule = _schedule(machine, arguments)
    if not 0.0 < arguments.forgetting <= 1.0:
        raise UsageError(f"--forgetting must be in (0, 1], got {arguments.forgetting}")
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
    settings = ExperimentSettings(
        runs=arguments.runs,
        iterations=arguments.iterations,
        schedule=schedule,
        observed=arguments.observed,
        forgetting=arguments.forgetting,
        propagation=arguments.propagation,
        coordination=arguments.coordination,
        scheme=_scheme(arguments.scheme),
        seed=arguments.seed,
        prior=_prior(arguments, machine),
    )
    check_output_folder(arguments.out)
    if arguments.keep_runs:
        check_keep_runs(machine, settings)
    check_record_memory(machine, settings, episodes=factory is not None)
    with Publisher(arguments.out) as publisher:
        # A run resumed with another scenario would be another run.
        kept = checkpoint(
            arguments, arguments.out, {} if scenario is None else {"scenario": repr(scenario)}
        )
        publisher.keep(kept)
        result = run_experiment(
            machine,
            settings,
            factory,
            keep_trajectories=arguments.keep_runs,
            progress=not arguments.no_progress,
            backend=backend(arguments),
            checkpoint=kept,
        )
        written = write_outputs(result, publisher, str(arguments.machine))
        kept.remove()
    print_resumed(kept)
    print_report(result, written)
    return 0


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
    initial = _state(machine, arguments.state, "--state")
    if arguments.switch_at is not None and arguments.switch_at >= arguments.iterations:
        raise UsageError(
            f"--switch-at {arguments.switch_at} must be below --iterations "
            f"{arguments.iterations}: the state switches after iteration K"
        )
    if arguments.switch_at is not None:
        after = (
            _state(machine, arguments.switch_to, "--switch-to")
            if arguments.switch_to is not None
            else (initial + 1) % len(machine.states)
        )
        return Schedule.switch(initial, after, at=arguments.switch_at)
    if arguments.switch_to is not None:
        raise UsageError("--switch-to needs --switch-at K")
    return Schedule.constant(initial)


def _compare(arguments: argparse.Namespace) -> int:
    from im_drake.compare import CompareSettings, compare, format_table, plot, write_csv

    machine = load_machine(arguments.machine)
    truth = machine if arguments.truth is None else load_machine(arguments.truth)
    schedule = _schedule(machine, arguments)
    specs = tuple(_compare_entry(entry) for entry in _split(arguments.schemes))
    if not specs:
        raise UsageError("--schemes: name at least one scheme")
    if len(set(specs)) != len(specs):
        raise UsageError(f"--schemes: a scheme is named twice ({arguments.schemes})")
    try:
        at = sorted({int(t) for t in _split(arguments.at)})
    except ValueError:
        raise UsageError(f"--at: give iterations as T1,T2,..., got {arguments.at!r}") from None
    if any(not 1 <= t <= arguments.iterations for t in at):
        raise UsageError(f"--at: iterations must be in 1..{arguments.iterations}, got {at}")
    if not 0.0 < arguments.forgetting <= 1.0:
        raise UsageError(f"--forgetting must be in (0, 1], got {arguments.forgetting}")
    factory = environment_factory(arguments.env)
    settings = CompareSettings(
        schemes=specs,
        runs=arguments.runs,
        iterations=arguments.iterations,
        schedule=schedule,
        observed=arguments.observed,
        coordination=arguments.coordination,
        forgetting=arguments.forgetting,
        seed=arguments.seed,
        prior=_prior(arguments, machine),
    )
    from im_drake.compare import check_truth

    check_truth(machine, truth)
    check_output_folder(arguments.out)
    check_memory(
        settings.record_bytes(),
        f"the records of {len(specs)} scheme(s) x {arguments.runs} runs x "
        f"{arguments.iterations} iterations",
        "give fewer --runs or --iterations",
    )
    with Publisher(arguments.out) as publisher:
        chosen = backend(arguments)
        total = len(specs) * arguments.runs * arguments.iterations
        with tqdm(
            total=total, disable=arguments.no_progress, desc="iterations", leave=False
        ) as bar:
            result = compare(machine, settings, truth, factory, backend=chosen, progress=bar.update)
        phase_ends = [first - 1 for first, _ in schedule.changes[1:]] + [arguments.iterations]
        print(
            f"{machine.name}: {len(specs)} scheme(s) x {arguments.runs} runs x "
            f"{arguments.iterations} iterations against the {result.environment} environment "
            f"(J* from {truth.name}; Coordination keyed by {arguments.coordination})"
        )
        for state, design in result.optimum.items():
            print(f"  J* {machine.states[state]}: {design.objective:.4f}  {design.label}")
        print()
        print(format_table(result, sorted(set(phase_ends) | set(at))))
        print()
        for curves in result.curves:
            print(f"  {curves.scheme}: {curves.seconds:.2f} s")

        def write(scratch: Path) -> list[Path]:
            import matplotlib.pyplot as plt

            write_csv(result, scratch / "compare.csv")
            figure = plot(result)
            figure.savefig(scratch / "compare.png", dpi=120)
            plt.close(figure)
            summary = {
                "machine": machine.name,
                "truth": truth.name,
                "environment": result.environment,
                "settings": settings.as_dict(),
                "optimum": {
                    machine.states[s]: {"design": d.label, "J": d.objective}
                    for s, d in result.optimum.items()
                },
                "seconds": {c.scheme: c.seconds for c in result.curves},
                "final designs": {c.scheme: c.final_counts() for c in result.curves},
            }
            (scratch / "compare.json").write_text(json.dumps(summary, indent=2) + "\n")
            return [scratch / "compare.csv", scratch / "compare.png", scratch / "compare.json"]

        written = publisher.write(write, last="compare.json")
    print()
    for path in written:
        print(f"wrote {path}")
    return 0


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


def _split(text: str) -> list[str]:
    return [part.strip() for part in text.split(",") if part.strip()]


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


def _state(machine: Machine, text: str, option: str) -> int:
    """A state by name, else by index: a name wins (a state named "1" is that state); the
    one parser, :func:`im_drake.machine.parse_state`, with ``option`` named in its error."""
    try:
        return machine.parse_state(text)
    except MachineError as error:
        raise UsageError(f"{option}: {error}") from None


OWN_FILES = ("curves.csv", "summary.json", "runs.npz", "curves-*.png")
"""The names of the files ``learn`` and ``reproduce`` write into ``--out``."""


def write_outputs(result: ExperimentResult, publisher: Publisher, machine_file: str) -> list[Path]:
    """Write the run's files into the publisher's ``--out`` so that the folder never mixes two runs
    and never looks finished before it is (:meth:`Publisher.publish
    <im_drake.publish.Publisher.publish>`): written whole into the scratch folder, then the old
    ``summary.json`` (the mark of a finished run) and the files of :data:`OWN_FILES` that this run
    does not write (an earlier run's ``runs.npz`` or figures) removed, the new files renamed in,
    ``summary.json`` last. Other files in ``--out`` are left alone. Killed at any moment, ``--out``
    holds either a finished run, or no ``summary.json`` beside the checkpoint that resumes it.
    """
    from im_drake.figures import save_figures
    from im_drake.results import save

    scratch = publisher.scratch()
    files = save(result, scratch, machine_file) + save_figures(result, scratch)
    return publisher.publish(files, last="summary.json", own=OWN_FILES)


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


if __name__ == "__main__":
    sys.exit(main())

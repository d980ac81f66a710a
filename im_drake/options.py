"""Command-line options and their validators, shared by every ``im-drake`` command: the core's
(``reproduce``, ``learn``, ``compare``) and those that ``systems`` and ``analysis`` register.

Each validator fails before any work with a :class:`UsageError` (one line naming the option and
the fix, exit status 2 from :func:`im_drake.cli.main`). argparse types (:func:`positive_int`,
:func:`seed_int`, :func:`path_argument`) raise argparse's own error, which the parser turns into
the same one line.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from im_drake.checkpoint import Checkpoint
from im_drake.execution import SCHEDULER_VARIABLE, Backend
from im_drake.machine import Machine, MachineError
from im_drake.publish import BOOKKEEPING, refuse_inside_bookkeeping


class UsageError(Exception):
    """A command-line input problem, reported as one line without a traceback."""


OUT_HELP = (
    "output folder; a new run replaces the files an earlier run of this command wrote there "
    "(curves.csv, summary.json, runs.npz, curves-*.png) and leaves other files alone; one command "
    "at a time per folder, which keeps its checkpoint in --out/.checkpoint"
)

CHECKPOINT_FOLDER = BOOKKEEPING
"""The checkpoint of a command, inside its ``--out`` (removed once the outputs are written)."""


# -- argparse types ------------------------------------------------------------------------------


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


# -- values checked against the machine ----------------------------------------------------------


def state_option(machine: Machine, text: str, option: str) -> int:
    """A state by name, else by index: a name wins (a state named "1" is that state); the
    one parser, :func:`im_drake.machine.parse_state`, with ``option`` named in its error."""
    try:
        return machine.parse_state(text)
    except MachineError as error:
        raise UsageError(f"{option}: {error}") from None


def forgetting_option(value: float, option: str = "--forgetting") -> float:
    """A forgetting factor, in (0, 1]."""
    if not 0.0 < value <= 1.0:
        raise UsageError(f"{option} must be in (0, 1], got {value}")
    return value


def iterations_list(text: str, iterations: int, option: str = "--at") -> list[int]:
    """``T1,T2,...``: sorted distinct iterations, each in ``1..iterations``."""
    try:
        at = sorted({int(t) for t in split_list(text)})
    except ValueError:
        raise UsageError(f"{option}: give iterations as T1,T2,..., got {text!r}") from None
    if any(not 1 <= t <= iterations for t in at):
        raise UsageError(f"{option}: iterations must be in 1..{iterations}, got {at}")
    return at


def split_list(text: str) -> list[str]:
    """The non-empty items of a comma-separated option, stripped."""
    return [part.strip() for part in text.split(",") if part.strip()]


# -- output folders and memory -------------------------------------------------------------------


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


def check_memory(needed: int, what: str, fix: str) -> None:
    """Fail before any work (:class:`UsageError`) when ``what`` needs more memory (bytes) than
    is available: it says how much each, and ``fix``."""
    available = available_memory()
    if available is not None and needed > available:
        raise UsageError(
            f"{what} need about {gigabytes(needed)} of memory and {gigabytes(available)} is "
            f"available: {fix}"
        )


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux MemAvailable), None if unknown."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def gigabytes(size: int) -> str:
    return f"{size / 1e9:.1f} GB"


# -- where the work runs -------------------------------------------------------------------------


def progress_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-progress", action="store_true", help="do not show a progress bar")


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

"""The work of ``reproduce``, ``learn`` and ``compare`` as library calls, each returning a report
object: check the output folder and the memory before any work, run, publish the files into the
folder (:class:`~im_drake.publish.Publisher`: a lock on it, scratch space inside it, the file that
marks completion written last). The command line parses its options into these calls' arguments
and prints the report; a script or notebook calls them directly::

    from pathlib import Path
    from im_drake.experiment import ExperimentSettings
    from im_drake.jobs import learn_into
    from im_drake.machine import load_machine

    report = learn_into(Path("out/run"), load_machine(), ExperimentSettings(runs=50))
    report.result.curves  # the learning curves, as curves.csv holds them
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from im_drake.checkpoint import Checkpoint
from im_drake.execution import Backend
from im_drake.experiment import (
    EnvironmentFactory,
    ExperimentResult,
    ExperimentSettings,
    run_experiment,
)
from im_drake.machine import Machine
from im_drake.machine_file import default_machine_path, load_machine
from im_drake.options import CHECKPOINT_FOLDER, check_memory, check_output_folder, gigabytes
from im_drake.publish import Publisher

if TYPE_CHECKING:  # im_drake.compare is imported by the calls that use it (scipy.stats is slow)
    from im_drake.compare import CompareResult, CompareSettings

OWN_FILES = ("curves.csv", "summary.json", "runs.npz", "curves-*.png")
"""The names of the files ``learn`` and ``reproduce`` write into ``--out``."""

KEEP_RUNS_WARNING_BYTES = 256 * 2**20
"""``--keep-runs`` warns (before the work) when the trajectories take more than this."""


@dataclass(frozen=True)
class LearnReport:
    """A learning run written into its folder."""

    result: ExperimentResult
    written: list[Path]
    """The files written, the mark of completion (``summary.json``) last."""
    resumed: int
    """Finished units re-used from an interrupted run's checkpoint (0: a fresh run)."""
    checkpoint: Path
    """Where the checkpoint was kept while the run worked (removed once the files are in)."""


def learn_into(
    out: Path,
    machine: Machine,
    settings: ExperimentSettings,
    environment: EnvironmentFactory | None = None,
    *,
    machine_file: str = "",
    fingerprint: dict[str, object] | None = None,
    keep_trajectories: bool = False,
    progress: bool = False,
    backend: Backend | None = None,
    restart: bool = False,
) -> LearnReport:
    """Run the experiment (:func:`~im_drake.experiment.run_experiment`) into ``out``:
    ``curves.csv``, ``summary.json`` (naming ``machine_file``), the figures, and ``runs.npz``
    with ``keep_trajectories``. An interrupted run of the same arguments (and ``fingerprint``:
    what else makes the run this run, e.g. its scenario) is resumed from its checkpoint in
    ``out``; ``restart`` discards that checkpoint."""
    check_output_folder(out)
    if keep_trajectories:
        check_keep_runs(machine, settings)
    check_record_memory(machine, settings, episodes=environment is not None)
    with Publisher(out) as publisher:
        kept = Checkpoint(out / CHECKPOINT_FOLDER, restart=restart, context=fingerprint)
        publisher.keep(kept)
        result = run_experiment(
            machine,
            settings,
            environment,
            keep_trajectories=keep_trajectories,
            progress=progress,
            backend=backend,
            checkpoint=kept,
        )
        written = write_outputs(result, publisher, machine_file)
        kept.remove()
    return LearnReport(result, written, kept.resumed, kept.folder)


def reproduce_into(
    out: Path,
    runs: int = 50,
    iterations: int = 800,
    seed: int = 0,
    *,
    progress: bool = False,
    backend: Backend | None = None,
    restart: bool = False,
) -> LearnReport:
    """The paper's experiment (:meth:`ExperimentSettings.paper`) on the shipped Grab-Strut
    machine, into ``out``."""
    return learn_into(
        out,
        load_machine(),
        ExperimentSettings.paper(runs, iterations, seed),
        machine_file=str(default_machine_path()),
        progress=progress,
        backend=backend,
        restart=restart,
    )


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


def check_keep_runs(machine: Machine, settings: ExperimentSettings) -> None:
    """Before a run that keeps its trajectories: their size, a warning line when large and a
    :class:`~im_drake.options.UsageError` when the memory they need (the trajectories twice: the
    workers' records and their concatenation) exceeds the memory available."""
    quantities, sets, width = settings.footprint(machine).snapshot_shape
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
            f"im-drake: warning: --keep-runs: the trajectories of {sizes} take {gigabytes(size)} "
            f"(about {gigabytes(needed)} of memory at the end; runs.npz and the checkpoint up to "
            f"{gigabytes(size)} each on disk)",
            file=sys.stderr,
        )


def check_record_memory(machine: Machine, settings: ExperimentSettings, episodes: bool) -> None:
    """Before a learning run: the memory its per-iteration records take
    (:meth:`ExperimentSettings.record_bytes`) must be available."""
    check_memory(
        settings.record_bytes(machine, episodes),
        f"the records of {settings.runs} runs x {settings.iterations} iterations",
        "give fewer --runs or --iterations",
    )


@dataclass(frozen=True)
class CompareReport:
    """A comparison written into its folder."""

    result: CompareResult
    written: list[Path]
    """``compare.csv``, ``compare.png`` and ``compare.json`` (the mark of completion) last."""


def compare_into(
    out: Path,
    machine: Machine,
    settings: CompareSettings,
    truth: Machine | None = None,
    environment: EnvironmentFactory | None = None,
    *,
    progress: bool = False,
    backend: Backend | None = None,
) -> CompareReport:
    """Compare the schemes of ``settings`` (:func:`~im_drake.compare.compare`) and write
    ``compare.csv``, ``compare.png`` and ``compare.json`` into ``out``."""
    from tqdm import tqdm

    from im_drake.compare import check_truth, compare

    truth = machine if truth is None else truth
    check_truth(machine, truth)
    check_output_folder(out)
    check_memory(
        settings.record_bytes(),
        f"the records of {len(settings.schemes)} scheme(s) x {settings.runs} runs x "
        f"{settings.iterations} iterations",
        "give fewer --runs or --iterations",
    )
    with Publisher(out) as publisher:
        total = len(settings.schemes) * settings.runs * settings.iterations
        with tqdm(total=total, disable=not progress, desc="iterations", leave=False) as bar:
            result = compare(
                machine, settings, truth, environment, backend=backend, progress=bar.update
            )
        written = publisher.write(
            lambda scratch: write_compare(result, scratch), last="compare.json"
        )
    return CompareReport(result, written)


def write_compare(result: CompareResult, folder: Path) -> list[Path]:
    """``compare.csv`` (the measures per iteration and scheme), ``compare.png`` (their curves)
    and ``compare.json`` (the settings, J* per state, the seconds and final designs per scheme)
    in ``folder``, ``compare.json`` last."""
    import matplotlib.pyplot as plt

    from im_drake.compare import plot, write_csv

    write_csv(result, folder / "compare.csv")
    figure = plot(result)
    figure.savefig(folder / "compare.png", dpi=120)
    plt.close(figure)
    machine = result.machine
    summary = {
        "machine": machine.name,
        "truth": result.truth.name,
        "environment": result.environment,
        "settings": result.settings.as_dict(),
        "optimum": {
            machine.states[s]: {"design": d.label, "J": d.objective}
            for s, d in result.optimum.items()
        },
        "seconds": {c.scheme: c.seconds for c in result.curves},
        "final designs": {c.scheme: c.final_counts() for c in result.curves},
    }
    (folder / "compare.json").write_text(json.dumps(summary, indent=2) + "\n")
    return [folder / "compare.csv", folder / "compare.png", folder / "compare.json"]

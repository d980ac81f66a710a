"""Drake-in-the-loop learning runs of the Grab-Strut machine, as the reports make them.

The HLSA learns with the state observed, the lights on for the first half of the iterations and
off for the second, every primitive simulated in Drake. A run takes minutes per hundred
iterations, so a result can be kept in a cache file (a pickle of the
:class:`~im_drake.experiment.ExperimentResult`, with the settings and scenario it came from) and
is read back only for the very same experiment.
"""

from __future__ import annotations

import pickle
from pathlib import Path

from analysis.files import write_atomically
from im_drake.checkpoint import Checkpoint
from im_drake.experiment import ExperimentResult, ExperimentSettings, Schedule, run_experiment
from im_drake.hlsa import Coordination
from im_drake.machine import load_machine
from systems.environment import DrakeEnvironment
from systems.scenario import GrabStrutScenario

MACHINE_NAME = "grab-strut-drake"


def learning_settings(
    coordination: Coordination, runs: int, iterations: int, seed: int
) -> ExperimentSettings:
    """Observed state, lights on for iterations 1..iterations/2, then off."""
    return ExperimentSettings(
        runs=runs,
        iterations=iterations,
        schedule=Schedule.switch(0, 1, at=iterations // 2),
        observed=True,
        coordination=coordination,
        seed=seed,
    )


def drake_learning(
    coordination: Coordination,
    runs: int,
    iterations: int,
    seed: int = 0,
    workers: int = 1,
    cache: Path | None = None,
    progress: bool = False,
) -> ExperimentResult:
    """The learning run (trajectories kept); from ``cache`` when it holds this very experiment."""
    settings = learning_settings(coordination, runs, iterations, seed)
    fingerprint = {
        "machine": MACHINE_NAME,
        "settings": settings.as_dict(),
        "scenario": repr(GrabStrutScenario()),
    }
    if cache is not None and cache.is_file():
        with cache.open("rb") as file:
            stored = pickle.load(file)
        if stored["fingerprint"] == fingerprint:
            return stored["result"]
    # The finished runs are kept beside the cache, so that an interrupted report resumes.
    checkpoint = (
        Checkpoint(cache.with_name(cache.name + ".checkpoint"), discard_stale=True)
        if cache is not None
        else None
    )
    result = run_experiment(
        load_machine(MACHINE_NAME),
        settings,
        DrakeEnvironment,
        workers=workers,
        keep_trajectories=True,
        progress=progress,
        checkpoint=checkpoint,
    )
    if cache is not None:
        write_atomically(cache, pickle.dumps({"fingerprint": fingerprint, "result": result}))
        checkpoint.remove()
    return result

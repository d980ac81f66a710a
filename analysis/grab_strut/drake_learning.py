"""Drake-in-the-loop learning runs of the Grab-Strut machine, as the reports make them.

The HLSA learns with the state observed, the lights on for the first half of the iterations and
off for the second, every primitive simulated in Drake. A run takes minutes per hundred
iterations, so a result can be kept in a cache file and is read back only for the very same
experiment. The cache is data, never code: an ``.npz`` archive (read with
``allow_pickle=False``) of the result's arrays and one JSON text, ``meta``, holding the
experiment's fingerprint (machine, settings, scenario) and the result's other plain values; the
machine and the settings are rebuilt from the fingerprint, and the per-execution log
(``ExperimentResult.executions``) is not kept.
"""

from __future__ import annotations

import dataclasses
import io
import json
import zipfile
from pathlib import Path

import numpy as np

from analysis.files import write_atomically
from im_drake.checkpoint import Checkpoint
from im_drake.experiment import ExperimentResult, ExperimentSettings, Schedule, run_experiment
from im_drake.hierarchy import Keying
from im_drake.machine_file import load_machine
from im_drake.results import strict_json
from systems.grab_strut.environment import DrakeEnvironment
from systems.grab_strut.scenario import GrabStrutScenario

MACHINE_NAME = "grab-strut-drake"

CACHE_FORMAT = "im-drake learning run 1"
"""The ``format`` value of a learning-run cache's ``meta``; another value is a foreign file."""


def learning_settings(
    coordination: Keying, runs: int, iterations: int, seed: int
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
    coordination: Keying,
    runs: int,
    iterations: int,
    seed: int = 0,
    workers: int = 1,
    cache: Path | None = None,
    progress: bool = False,
) -> ExperimentResult:
    """The learning run (trajectories kept); from ``cache`` (an ``.npz`` file) when it holds
    this very experiment. A cache that is not one (corrupt, foreign, pickled) is an error."""
    settings = learning_settings(coordination, runs, iterations, seed)
    fingerprint = {
        "machine": MACHINE_NAME,
        "settings": settings.as_dict(),
        "scenario": repr(GrabStrutScenario()),
    }
    if cache is not None and cache.is_file():
        stored = read_cache(cache, fingerprint, settings)
        if stored is not None:
            return stored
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
        write_atomically(cache, cache_bytes(result, fingerprint))
        checkpoint.remove()
    return result


def cache_bytes(result: ExperimentResult, fingerprint: dict) -> bytes:
    """The ``.npz`` archive of ``result``: its arrays, and ``meta`` (JSON) with ``fingerprint``
    and its plain values (strings, numbers, booleans)."""
    arrays, plain = {}, {}
    for field in dataclasses.fields(ExperimentResult):
        value = getattr(result, field.name)
        if isinstance(value, np.ndarray):
            arrays[field.name] = value
        elif isinstance(value, str | int | float | bool):
            plain[field.name] = value
    meta = {"format": CACHE_FORMAT, "fingerprint": fingerprint, "values": plain}
    buffer = io.BytesIO()
    np.savez_compressed(buffer, meta=np.array(strict_json(meta, indent=None)), **arrays)
    return buffer.getvalue()


def read_cache(
    cache: Path, fingerprint: dict, settings: ExperimentSettings
) -> ExperimentResult | None:
    """The result kept in ``cache`` if it is of the experiment ``fingerprint`` (else None);
    raises :class:`ValueError` naming the file when it is not a learning-run cache."""
    try:
        with np.load(cache, allow_pickle=False) as archive:
            meta = json.loads(str(archive["meta"][()]))
            if not isinstance(meta, dict) or meta.get("format") != CACHE_FORMAT:
                raise ValueError("no im-drake 'meta' record")
            if meta["fingerprint"] != fingerprint:
                return None
            arrays = {name: archive[name] for name in archive.files if name != "meta"}
        return ExperimentResult(
            machine=load_machine(MACHINE_NAME), settings=settings, **meta["values"], **arrays
        )
    except (OSError, EOFError, zipfile.BadZipFile, KeyError, TypeError, ValueError) as error:
        raise ValueError(
            f"{cache}: not a learning-run cache of im-drake ({type(error).__name__}: {error}); "
            f"delete it to run the experiment again"
        ) from None

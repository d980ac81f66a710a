"""Monte Carlo reliability: success proportions with Wilson intervals, over seeded worker processes.

A *trial* is one execution of a primitive in a fresh random episode: ``trial(case, rng) ->
Outcome``. Trials are built once per worker process by a factory (Drake diagrams are built once and
re-used), and trial ``i`` of case ``c`` always draws from the same child of the seed, so the numbers
do not depend on the number of workers.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.stats import binomtest
from tqdm import tqdm

from analysis.files import write_atomically
from im_drake.checkpoint import Checkpoint, holds_arrays, run_units
from im_drake.environment import Outcome
from im_drake.execution import (
    Backend,
    Record,
    default_backend,
    generator,
    resource,
    spawn_seeds,
    tick,
)
from im_drake.inputs import read_text_input
from im_drake.results import strict_json

Trial = Callable[[Hashable, np.random.Generator], Outcome]
TrialFactory = Callable[[], Trial]


@dataclass(frozen=True)
class Proportion:
    """``successes`` out of ``trials``, with the mean measured error and the faults seen."""

    successes: int
    trials: int
    mean_error: float = math.nan
    faults: int = 0

    @property
    def estimate(self) -> float:
        return self.successes / self.trials if self.trials else math.nan

    def interval(self, confidence: float = 0.95) -> tuple[float, float]:
        """Wilson score interval for the success probability."""
        if self.trials == 0:
            return (0.0, 1.0)
        ci = binomtest(self.successes, self.trials).proportion_ci(confidence, method="wilson")
        return (float(ci.low), float(ci.high))

    def contains(self, value: float, confidence: float = 0.95) -> bool:
        low, high = self.interval(confidence)
        return low <= value <= high


def trial_seeds(seed: int, n_cases: int, trials: int) -> list[list[np.random.SeedSequence]]:
    """``seeds[c][i]``: the seed of trial ``i`` of case ``c``."""
    return [spawn_seeds(case, trials) for case in spawn_seeds(seed, n_cases)]


def _run_chunk(
    factory: TrialFactory, case: Hashable, seeds: Sequence[np.random.SeedSequence]
) -> Record:
    """One batch of trials of ``case`` on this worker's trial (built once per process), as data:
    per trial its success, measured error (NaN when none) and fault text ("" when none)."""
    trial = resource(factory)
    outcomes = []
    for seed in seeds:
        rng = generator(seed)
        try:
            outcomes.append(trial(case, rng))
        except Exception as error:  # noqa: BLE001 - a fault inside a primitive is its failure
            outcomes.append(Outcome(success=False, fault=f"{type(error).__name__}: {error}"))
        tick(1)
    return {
        "success": np.array([o.success for o in outcomes], dtype=bool),
        "error": np.array([np.nan if o.error is None else o.error for o in outcomes], dtype=float),
        "fault": np.array([o.fault or "" for o in outcomes], dtype=np.str_),
    }


def _usable(sizes: Sequence[int]) -> Callable[[int, Record], bool]:
    """Whether a record kept in a checkpoint (perhaps damaged) can be batch ``index``'s, of
    ``sizes[index]`` trials: the arrays :func:`_run_chunk` writes, one entry per trial."""

    def usable(index: int, record: Record) -> bool:
        trials = (sizes[index],)
        return holds_arrays(
            record, {"success": (trials, "b"), "error": (trials, "f"), "fault": (trials, "U")}
        )

    return usable


def _summarise(records: Sequence[Record]) -> Proportion:
    success = np.concatenate([r["success"] for r in records])
    errors = np.concatenate([r["error"] for r in records])
    errors = errors[np.isfinite(errors)]
    return Proportion(
        successes=int(success.sum()),
        trials=len(success),
        mean_error=float(np.mean(errors)) if len(errors) else math.nan,
        faults=int(sum(np.count_nonzero(r["fault"] != "") for r in records)),
    )


def monte_carlo(
    factory: TrialFactory,
    cases: Sequence[Hashable],
    trials: int,
    seed: int = 0,
    *,
    workers: int = 1,
    chunk: int = 25,
    progress: bool = False,
    backend: Backend | None = None,
    checkpoint: Checkpoint | None = None,
) -> dict[Hashable, Proportion]:
    """Run ``trials`` trials of every case, in batches of ``chunk`` on ``backend`` (default:
    ``workers`` local processes, or the Dask scheduler of the environment variable
    :data:`~im_drake.execution.SCHEDULER_VARIABLE`). With ``checkpoint`` every finished batch is
    kept there, and a checkpoint of the same Monte Carlo is resumed (a kept batch whose arrays are
    not a batch's of its size is run again)."""
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    backend = backend or default_backend(workers)
    seeds = trial_seeds(seed, len(cases), trials)
    jobs = [
        (c, start, min(trials, start + chunk))
        for c in range(len(cases))
        for start in range(0, trials, chunk)
    ]
    units = [(_run_chunk, (factory, cases[c], seeds[c][first:last])) for c, first, last in jobs]
    sizes = [last - first for _, first, last in jobs]
    fingerprint = {
        "command": "monte_carlo",
        "trials_of": f"{_named(factory).__module__}.{_named(factory).__qualname__}",
        "cases": [repr(case) for case in cases],
        "trials": trials,
        "seed": seed,
        "chunk": chunk,
    }
    with tqdm(total=len(cases) * trials, disable=not progress, desc="trials", leave=False) as bar:
        records = run_units(
            backend,
            units,
            checkpoint=checkpoint,
            fingerprint=fingerprint,
            usable=_usable(sizes),
            weights=sizes,
            bar=bar,
            name="trials",
        )
    return {
        case: _summarise([r for (c, _, _), r in zip(jobs, records, strict=True) if c == index])
        for index, case in enumerate(cases)
    }


def _named(factory: TrialFactory) -> TrialFactory:
    """The function behind a trial factory (a ``functools.partial`` names its function)."""
    return getattr(factory, "func", factory)


def read_monte_carlo_cache(cache: Path, kind: str = "Monte Carlo cache of im-drake") -> dict:
    """The stored fingerprint and proportions of a Monte Carlo cache file; raises
    :class:`ValueError` naming the file (``not a <kind>``) when it is not one."""
    try:
        stored = json.loads(read_text_input(cache, "Monte Carlo cache"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise _foreign_cache(cache, kind, str(error)) from None
    if not isinstance(stored, dict) or not {"fingerprint", "proportions"} <= stored.keys():
        raise _foreign_cache(cache, kind, "no 'fingerprint' and 'proportions'")
    return stored


def cached_proportions(
    cache: Path | None,
    fingerprint: dict,
    cases: Sequence[Hashable],
    key: Callable[[Hashable], Hashable],
    kind: str = "Monte Carlo cache of im-drake",
) -> dict[Hashable, Proportion] | None:
    """The proportions of ``cases`` (keyed by ``key(case)``) that ``cache`` holds for this very
    measurement (``fingerprint``), or None (no cache, no file, or another measurement's)."""
    if cache is None or not cache.is_file():
        return None
    stored = read_monte_carlo_cache(cache, kind)
    if stored["fingerprint"] != fingerprint:
        return None
    try:
        return {
            key(case): _cached_proportion(fields)
            for case, fields in zip(cases, stored["proportions"], strict=True)
        }
    except (TypeError, ValueError, AttributeError, KeyError):
        raise _foreign_cache(cache, kind, "malformed proportions") from None


def store_proportions(
    cache: Path, fingerprint: dict, cases: Sequence[Hashable], results: dict
) -> None:
    """Write ``results`` (a :class:`Proportion` per case) to ``cache`` under ``fingerprint``."""
    stored = {
        "fingerprint": fingerprint,
        "proportions": [dataclasses.asdict(results[case]) for case in cases],
    }
    write_atomically(cache, (strict_json(stored, indent=1) + "\n").encode("utf-8"))


def _cached_proportion(fields: dict) -> Proportion:
    """A cached proportion (strict JSON writes an unknown mean error, NaN, as null)."""
    values = dict(fields)
    if values.get("mean_error") is None:
        values["mean_error"] = math.nan
    return Proportion(**values)


def _foreign_cache(cache: Path, kind: str, why: str) -> ValueError:
    return ValueError(f"{cache}: not a {kind} ({why}): delete it to measure again")

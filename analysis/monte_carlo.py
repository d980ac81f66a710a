"""Monte Carlo reliability: success proportions with Wilson intervals, over seeded worker processes.

A *trial* is one execution of a primitive in a fresh random episode: ``trial(case, rng) ->
Outcome``. Trials are built once per worker process by a factory (Drake diagrams are built once and
re-used), and trial ``i`` of case ``c`` always draws from the same child of the seed, so the numbers
do not depend on the number of workers.
"""

from __future__ import annotations

import math
import multiprocessing
import os
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import binomtest
from tqdm import tqdm

from im_drake.environment import Outcome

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
    return [case.spawn(trials) for case in np.random.SeedSequence(seed).spawn(n_cases)]


_worker_trial: Trial | None = None


def _initialise(factory: TrialFactory) -> None:
    global _worker_trial
    _worker_trial = factory()


def _run_chunk(
    case_index: int, case: Hashable, seeds: Sequence[np.random.SeedSequence]
) -> tuple[int, list[Outcome]]:
    assert _worker_trial is not None
    outcomes = []
    for seed in seeds:
        rng = np.random.Generator(np.random.PCG64(seed))
        try:
            outcomes.append(_worker_trial(case, rng))
        except Exception as error:  # noqa: BLE001 - a fault inside a primitive is its failure
            outcomes.append(Outcome(success=False, fault=f"{type(error).__name__}: {error}"))
    return case_index, outcomes


def _summarise(outcomes: Sequence[Outcome]) -> Proportion:
    errors = [o.error for o in outcomes if o.error is not None and math.isfinite(o.error)]
    return Proportion(
        successes=sum(o.success for o in outcomes),
        trials=len(outcomes),
        mean_error=float(np.mean(errors)) if errors else math.nan,
        faults=sum(o.fault is not None for o in outcomes),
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
) -> dict[Hashable, Proportion]:
    """Run ``trials`` trials of every case; ``workers`` processes (fork) share the chunks."""
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    seeds = trial_seeds(seed, len(cases), trials)
    jobs = [
        (c, case, seeds[c][start : start + chunk])
        for c, case in enumerate(cases)
        for start in range(0, trials, chunk)
    ]
    collected: dict[int, list[Outcome]] = {c: [] for c in range(len(cases))}
    with tqdm(total=len(cases) * trials, disable=not progress, desc="trials", leave=False) as bar:
        if workers <= 1:
            _initialise(factory)
            results = (_run_chunk(*job) for job in jobs)
            for c, outcomes in results:
                collected[c].extend(outcomes)
                bar.update(len(outcomes))
        else:
            context = multiprocessing.get_context("fork" if os.name == "posix" else "spawn")
            with context.Pool(workers, _initialise, (factory,)) as pool:
                for c, outcomes in pool.imap(_star_chunk, jobs):
                    collected[c].extend(outcomes)
                    bar.update(len(outcomes))
    return {case: _summarise(collected[c]) for c, case in enumerate(cases)}


def _star_chunk(job: tuple[int, Hashable, Sequence[np.random.SeedSequence]]):
    return _run_chunk(*job)

"""The reactor's Drake Monte Carlo and its reliability tables.

Cases are :func:`systems.reactor.primitives.all_cases`; keys are ``(event, algorithm, state name,
condition)``, as :mod:`analysis.agreement` keys its rows. The sensing events have no spec of
their own: they succeed by definition (reliability 1) and have no case.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from analysis.agreement import Key
from analysis.monte_carlo import Proportion, cached_proportions, monte_carlo, store_proportions
from im_drake.checkpoint import Checkpoint
from im_drake.execution import Backend
from im_drake.machine import Machine
from systems.reactor.primitive_specs import SPECS, STATE_NAMES
from systems.reactor.primitives import ReactorCase, ReactorTrials
from systems.reactor.scenario import ReactorScenario


def case_key(case: ReactorCase) -> Key:
    return (case.event, case.algorithm, STATE_NAMES[case.state], case.condition)


def measured_reliabilities(
    cases: Sequence[ReactorCase],
    trials: int,
    seed: int = 0,
    *,
    workers: int = 1,
    progress: bool = False,
    backend: Backend | None = None,
    checkpoint: Checkpoint | None = None,
    cache: Path | None = None,
) -> dict[Key, Proportion]:
    """``trials`` Drake episodes of every case (default scenario), on ``backend``.

    With ``cache`` (a JSON file) the proportions are read from it when it holds this very
    measurement (the same cases, trials, seed and scenario), else measured and written to it:
    notebook 04 keeps its Monte Carlo in the report's folder this way. A file that is not such a
    cache is a ValueError naming it."""
    fingerprint = {
        "format": CACHE_FORMAT,
        "cases": [list(case_key(case)) for case in cases],
        "trials": trials,
        "seed": seed,
        "scenario": repr(ReactorScenario()),
    }
    stored = cached_proportions(cache, fingerprint, cases, case_key, CACHE_KIND)
    if stored is not None:
        return stored
    results = monte_carlo(
        ReactorTrials,
        cases,
        trials,
        seed,
        workers=workers,
        progress=progress,
        backend=backend,
        checkpoint=checkpoint,
    )
    measured = {case_key(case): results[case] for case in cases}
    if cache is not None:
        store_proportions(cache, fingerprint, cases, results)
    return measured


CACHE_FORMAT = "im-drake reactor Monte Carlo 1"
"""The ``format`` of a reactor Monte Carlo cache's fingerprint."""
CACHE_KIND = "reactor Monte Carlo cache"
"""What a reactor Monte Carlo cache is called when a file is not one."""


def reliability_table(
    values: Mapping[Key, float], machine: Machine
) -> dict[tuple[str, str, int, str], float]:
    """A reliability source for :mod:`im_drake.design` and :mod:`analysis.storm`, keyed
    ``(event, algorithm, state index, context value)``: ``values`` (per case) and 1 for the
    sensing events, which have no spec of their own, in every state."""
    table = {
        (event, algorithm, STATE_NAMES.index(state), condition): value
        for (event, algorithm, state, condition), value in values.items()
    }
    for spec in SPECS:
        if spec.condition is None:
            for algorithm in spec.algorithms:
                for state in range(len(machine.states)):
                    table[(spec.event, algorithm, state, "")] = 1.0
    return table

"""One reactor primitive on its own, in a fresh random episode: the Monte Carlo trial of its
reliability. A trial runs what a task would run before the primitive
(:func:`systems.reactor.primitive_specs.trial_setup`: the sensing for an estimator; the redundant
sensors and the case's estimator for a controller, and the relay before ``regulate-tuned``), then
the primitive. A set-up step that faults makes the trial a failure, reported as a fault."""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass

import numpy as np

from im_drake.environment import Outcome
from systems.case_study import run_trial
from systems.reactor.environment import ReactorEnvironment
from systems.reactor.primitive_specs import (
    PRIMITIVES,
    SPEC_OF,
    SPECS,
    STATE_NAMES,
    trial_setup,
)
from systems.reactor.scenario import ReactorScenario


@dataclass(frozen=True)
class ReactorCase:
    """Which primitive, in which state, after which condition value (``""`` for none)."""

    event: str
    algorithm: str
    state: int
    condition: str = ""

    def __post_init__(self) -> None:
        if self.algorithm not in PRIMITIVES.get(self.event, ()):
            known = ", ".join(f"{e}: {'/'.join(a)}" for e, a in PRIMITIVES.items())
            raise ValueError(f"unknown primitive {self.event} {self.algorithm} (known: {known})")
        if self.state not in range(len(STATE_NAMES)):
            raise ValueError(f"state must be 0 (clean) or 1 (fouled), got {self.state}")
        condition = SPEC_OF[self.event].condition
        if condition is not None and self.condition not in condition.names:
            raise ValueError(f"{self.event} needs a {condition.name} among {condition.names}")
        if condition is None and self.condition:
            raise ValueError(f"{self.event} takes no condition")


class ReactorTrials:
    """Runs trials of any reactor primitive on one environment (stations built once)."""

    def __init__(self, scenario: ReactorScenario | None = None) -> None:
        self.environment = ReactorEnvironment(None, scenario)

    def __call__(self, case: Hashable, rng: np.random.Generator) -> Outcome:
        assert isinstance(case, ReactorCase)
        setup = trial_setup(case.event, case.condition)
        return run_trial(self.environment, case.state, setup, (case.event, case.algorithm), rng)


def all_cases(states: tuple[int, ...] = (0, 1)) -> list[ReactorCase]:
    """Every (event, algorithm, state[, condition]) case with a spec of its own (the sensing
    events have none)."""
    cases = []
    for state in states:
        for spec in SPECS:
            if spec.condition is None:
                continue
            for algorithm in spec.algorithms:
                cases.extend(
                    ReactorCase(spec.event, algorithm, state, value)
                    for value in spec.condition.names
                )
    return cases

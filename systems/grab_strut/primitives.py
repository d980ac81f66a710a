"""One primitive on its own, in a fresh random episode: the Monte Carlo trial of its reliability.

A trial sets the world up the way a task would reach the primitive, then runs it once. How is
the primitive's spec's (:mod:`systems.grab_strut.primitive_specs`): first the execution that gives
the case's condition value (a grasp's pose source: e0 for ``prior``, e3 with ``M0`` or ``M1``), then
the spec's set-up steps (e1: plan with e4; a grasp: plan with e4, move there with the PI tracker),
then the primitive. So e0, e3 and e4 start from the start of the episode (e4 plans from the home
configuration), and a grasp's reliability is conditional on its pose source.

A set-up step that faults (no plan, a faulty move, the strut out of the cameras' view) makes the
trial a failure of the primitive, reported as a fault, as it would be in a task.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass

import numpy as np

from im_drake.environment import Outcome
from im_drake.machine_file import load_machine
from systems.case_study import run_trial
from systems.grab_strut.environment import DrakeEnvironment
from systems.grab_strut.primitive_specs import LIGHTS_STATES, PRIMITIVES, SPEC_OF, SPECS
from systems.grab_strut.primitive_specs import lights_matter as _lights_matter
from systems.grab_strut.scenario import GrabStrutScenario
from systems.specs import Execution


@dataclass(frozen=True)
class PrimitiveCase:
    """Which primitive, in which lights state, after which condition value (the pose source of
    a grasp; ``""`` for a primitive without a condition)."""

    event: str
    algorithm: str
    lights: int
    pose_source: str = ""

    def __post_init__(self) -> None:
        if self.algorithm not in PRIMITIVES.get(self.event, ()):
            known = ", ".join(f"{e}: {'/'.join(a)}" for e, a in PRIMITIVES.items())
            raise ValueError(f"unknown primitive {self.event} {self.algorithm} (known: {known})")
        if self.lights not in LIGHTS_STATES:
            raise ValueError(f"lights state must be 0 (on) or 1 (off), got {self.lights}")
        condition = SPEC_OF[self.event].condition
        if condition is not None and self.pose_source not in condition.names:
            raise ValueError(f"a grasp needs a pose source among {condition.names}")
        if condition is None and self.pose_source:
            raise ValueError(f"{self.event} does not take a pose source")

    @property
    def lights_matter(self) -> bool:
        """Whether the lights state enters this case's outcome (directly or through the pose
        source): cases that differ only in the lights then have the same model prediction."""
        return _lights_matter(self.event, self.pose_source)

    def setup(self) -> tuple[Execution, ...]:
        """What a trial runs before the primitive: the condition value's execution, then the
        spec's set-up steps."""
        spec = SPEC_OF[self.event]
        first = () if spec.condition is None else (spec.condition.execution(self.pose_source),)
        return (*first, *spec.setup)


class PrimitiveTrials:
    """Runs trials of any primitive on one environment (diagrams built once)."""

    def __init__(self, scenario: GrabStrutScenario | None = None) -> None:
        self.environment = DrakeEnvironment(load_machine(), scenario)

    def __call__(self, case: Hashable, rng: np.random.Generator) -> Outcome:
        assert isinstance(case, PrimitiveCase)
        execution = (case.event, case.algorithm)
        return run_trial(self.environment, case.lights, case.setup(), execution, rng)


def all_cases(lights_states: tuple[int, ...] = LIGHTS_STATES) -> list[PrimitiveCase]:
    """Every (event, algorithm, lights[, pose source]) case of the scenario."""
    cases = []
    for lights in lights_states:
        for spec in SPECS:
            sources = ("",) if spec.condition is None else spec.condition.names
            for algorithm in spec.algorithms:
                cases.extend(PrimitiveCase(spec.event, algorithm, lights, s) for s in sources)
    return cases

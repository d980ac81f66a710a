"""One primitive on its own, in a fresh random episode: the Monte Carlo trial of its reliability.

A trial sets the world up the way a task would reach the primitive, then runs it once:

- e0, e3: localise from the start of the episode;
- e4: plan from the home configuration to the pre-grasp pose above the believed strut;
- e1: that plan, executed by the algorithm;
- e2, e5: localise with ``pose_source`` (``prior``, ``M0`` or ``M1``), plan and move there with the
  PI tracker, then grasp with the algorithm: its reliability is conditional on the pose source.

A set-up step that fails (no plan, a faulty move) makes the trial a failure of the primitive,
reported as a fault, as it would be in a task.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass

import numpy as np

from im_drake.environment import Outcome
from im_drake.machine import Task, load_machine
from systems.environment import PRIMITIVES, DrakeEnvironment
from systems.scenario import GrabStrutScenario

POSE_SOURCES = ("prior", "M0", "M1")
GRASP_EVENTS = ("e2", "e5")


@dataclass(frozen=True)
class PrimitiveCase:
    """Which primitive, in which lights state, after which pose source (grasps only)."""

    event: str
    algorithm: str
    lights: int
    pose_source: str = ""

    def __post_init__(self) -> None:
        if self.algorithm not in PRIMITIVES.get(self.event, ()):
            known = ", ".join(f"{e}: {'/'.join(a)}" for e, a in PRIMITIVES.items())
            raise ValueError(f"unknown primitive {self.event} {self.algorithm} (known: {known})")
        if self.lights not in (0, 1):
            raise ValueError(f"lights state must be 0 (on) or 1 (off), got {self.lights}")
        if self.event in GRASP_EVENTS and self.pose_source not in POSE_SOURCES:
            raise ValueError(f"a grasp needs a pose source among {POSE_SOURCES}")
        if self.event not in GRASP_EVENTS and self.pose_source:
            raise ValueError(f"{self.event} does not take a pose source")


class PrimitiveTrials:
    """Runs trials of any primitive on one environment (diagrams built once)."""

    def __init__(self, scenario: GrabStrutScenario | None = None) -> None:
        self.environment = DrakeEnvironment(load_machine(), scenario)

    def __call__(self, case: Hashable, rng: np.random.Generator) -> Outcome:
        assert isinstance(case, PrimitiveCase)
        environment = self.environment
        context = environment.start_episode(case.lights, _NO_TASK, rng)
        if case.event in ("e0", "e3"):
            return environment.execute(case.lights, case.event, case.algorithm, context)
        if case.event in GRASP_EVENTS and case.pose_source != "prior":
            localised = environment.execute(case.lights, "e3", case.pose_source, context)
            if localised.fault:
                return Outcome(success=False, fault=f"set-up: {localised.fault}")
        planned = environment.execute(case.lights, "e4", "Paul", context)
        if case.event == "e4" or not planned.success:
            return planned if case.event == "e4" else _setup_failure(planned)
        tracker = case.algorithm if case.event == "e1" else "PI"
        moved = environment.execute(case.lights, "e1", tracker, context)
        if case.event == "e1":
            return moved
        if moved.fault:
            return _setup_failure(moved)
        return environment.execute(case.lights, case.event, case.algorithm, context)


_NO_TASK = Task(productions=(), events=())


def _setup_failure(outcome: Outcome) -> Outcome:
    return Outcome(success=False, fault=f"set-up: {outcome.fault or 'failed'}")


def all_cases(lights_states: tuple[int, ...] = (0, 1)) -> list[PrimitiveCase]:
    """Every (event, algorithm, lights[, pose source]) case of the scenario."""
    cases = []
    for lights in lights_states:
        for event, algorithms in PRIMITIVES.items():
            for algorithm in algorithms:
                sources = POSE_SOURCES if event in GRASP_EVENTS else ("",)
                cases.extend(PrimitiveCase(event, algorithm, lights, s) for s in sources)
    return cases

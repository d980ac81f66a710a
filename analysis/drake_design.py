"""Off-line optimal design of the Drake Grab-Strut machine, whose grasp reliabilities are
conditional on the pose source.

In Drake the events of a task are not independent: the grasp (e2, e5) succeeds or fails from the
pose error that the task's localisation leaves, so its reliability is ``R(grasp | pose source)``
with the pose source the design's e3 algorithm (``M0``, ``M1``) or ``prior`` for a task through
e0. A design's reliability is then the product of its events' reliabilities *given that source*:
each design is scored with the reliability table of its own pose source, and all are ranked
together (:func:`im_drake.design.rank_designs`).
"""

from __future__ import annotations

from collections.abc import Mapping

from im_drake.design import Design, enumerate_designs, rank_designs
from im_drake.machine import Machine

GRASP_EVENTS = ("e2", "e5")
LOCALISATION_EVENT = "e3"
POSE_SOURCES = ("prior", "M0", "M1")

ConditionalReliability = Mapping[tuple[str, str, int, str], float]
"""(event, algorithm, state index, condition) -> R; the condition is the pose source for grasps
and ``""`` for every other event."""


def pose_source(design: Design) -> str:
    """The localisation a design's grasp acts on: its e3 algorithm, or ``prior``."""
    return design.algorithm_per_event.get(LOCALISATION_EVENT, "prior")


def source_table(
    machine: Machine, reliability: ConditionalReliability, source: str
) -> dict[tuple[str, str, int], float]:
    """The unconditional table seen by a design whose pose comes from ``source``."""
    table = {}
    for event in machine.events:
        condition = source if event.id in GRASP_EVENTS else ""
        for algorithm in event.algorithms:
            for state in range(len(machine.states)):
                key = (event.id, algorithm.name, state, condition)
                if key not in reliability:
                    raise ValueError(f"the conditional reliabilities have no value for {key}")
                table[(event.id, algorithm.name, state)] = reliability[key]
    return table


def conditional_designs(
    machine: Machine, state: int, reliability: ConditionalReliability
) -> tuple[Design, ...]:
    """All per-event designs in ``state``, each scored given its own pose source, least J first."""
    designs = [
        design
        for source in POSE_SOURCES
        for design in enumerate_designs(machine, state, source_table(machine, reliability, source))
        if pose_source(design) == source
    ]
    return rank_designs(designs)


def conditional_optimum(machine: Machine, reliability: ConditionalReliability) -> dict[str, Design]:
    """The optimal design of every state, keyed by state name."""
    return {
        name: conditional_designs(machine, index, reliability)[0]
        for index, name in enumerate(machine.states)
    }

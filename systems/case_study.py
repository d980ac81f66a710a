"""What every case study of ``systems`` shares: its declaration (:class:`CaseStudy`), the check
of a machine against its primitives (:func:`check_machine`) and the Monte Carlo trial of one
primitive (:func:`run_trial`).

A case study is a package ``systems/<package>/`` (Grab-Strut's ``systems/grab_strut/``, the
reactor's ``systems/reactor/``) with a module ``case_study.py`` defining ``CASE_STUDY``, a
:class:`CaseStudy`. :mod:`systems.environment` finds every such package (a third case study
copies a folder's shape and touches nothing shared) and picks one by the machine's events.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from im_drake.environment import Environment, Outcome
from im_drake.machine import Machine, MachineError, Task
from systems.specs import Execution


@dataclass(frozen=True)
class CaseStudy:
    """A case study the ``drake`` environment simulates.

    ``package`` names its folders, ``systems/<package>/`` and ``analysis/<package>/`` (whose
    modules ``analyze`` and ``primitive`` hold its ``im-drake analyze`` and ``primitive``);
    ``primitives`` the (event, algorithm) pairs it simulates; ``environment`` its environment
    class, called ``(machine, scenario or None)``; ``scenario`` its scenario dataclass and
    ``load_scenario`` the reader of its scenario files (:mod:`systems.scenario_files`)."""

    name: str
    package: str
    primitives: Mapping[str, tuple[str, ...]]
    environment: Callable[..., Environment]
    scenario: type
    load_scenario: Callable[[str | Path], object]
    default_machine: str
    """The shipped machine that runs it in Drake."""


def check_machine(
    machine: Machine, primitives: Mapping[str, Sequence[str]], states: Sequence[str], where: str
) -> None:
    """Raise :class:`MachineError` naming any event or algorithm of ``machine`` without one of
    ``primitives``, or a number of states other than ``states``'; ``where`` names the simulator
    in the message (e.g. "Drake", "reactor")."""
    for event in machine.events:
        known = primitives.get(event.id)
        if known is None:
            raise MachineError(
                f"event {event.id!r} has no {where} primitive; the {where} environment simulates "
                f"{', '.join(primitives)}"
            )
        for algorithm in event.algorithms:
            if algorithm.name not in known:
                raise MachineError(
                    f"[events.{event.id}.algorithms.{algorithm.name}] has no {where} primitive; "
                    f"{event.id} has {', '.join(known)}"
                )
    if len(machine.states) != len(states):
        raise MachineError(
            f"the {where} environment has {len(states)} states ({', '.join(states)}); the "
            f"machine {machine.name!r} has {len(machine.states)}"
        )


class EpisodeEnvironment(Protocol):
    """An environment whose episodes start without a task (a Monte Carlo trial has none)."""

    def start_episode(self, state: int, task: Task, rng: np.random.Generator) -> object: ...

    def execute(self, state: int, event: str, algorithm: str, context: object) -> Outcome: ...


NO_TASK = Task(productions=(), events=())
"""The task of a trial: a primitive alone has none."""


def run_trial(
    environment: EpisodeEnvironment,
    state: int,
    setup: Sequence[Execution],
    execution: Execution,
    rng: np.random.Generator,
) -> Outcome:
    """One trial of ``execution`` in a fresh episode in ``state``: first the ``setup`` steps, as a
    task would reach the primitive; a set-up step that faults makes the trial a failure of the
    primitive (``fault`` "set-up: ..."), as it would be in a task."""
    context = environment.start_episode(state, NO_TASK, rng)
    for event, algorithm in setup:
        outcome = environment.execute(state, event, algorithm, context)
        if outcome.fault:
            return Outcome(success=False, fault=f"set-up: {outcome.fault}")
    event, algorithm = execution
    return environment.execute(state, event, algorithm, context)

"""A case study's primitives, declared once: shared by every case study of ``systems``.

A case study declares one :class:`PrimitiveSpec` per event of its machine (Grab-Strut's in
:mod:`systems.grab_strut.primitive_specs`, the reactor's in :mod:`systems.reactor.primitive_specs`):
its algorithms, what its spec judges and the unit of ``Outcome.error``, how a trial of it alone is
set up (the :class:`Condition` it depends on from earlier in a task, which the machine file declares
as the event's context, and the primitives run before it), whether the environment state enters its
own outcome, and its executor. The case study's environment runs the executors; its Monte Carlo
trials follow the set-up.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from im_drake.environment import Outcome

Execution = tuple[str, str]
"""An ``(event, algorithm)`` to execute."""

Executor = Callable[..., Outcome]
"""Runs one primitive: ``(station, scenario, algorithm, context) -> Outcome``, updating the
episode's ``context`` (each case study types its own)."""


@dataclass(frozen=True)
class Condition:
    """What a primitive's outcome depends on from earlier in the task: per value, the execution
    that gives it (the machine file declares the same as the event's ``context``)."""

    name: str
    values: tuple[tuple[str, Execution], ...]

    def execution(self, value: str) -> Execution:
        """The execution that gives ``value`` (ValueError naming the known values)."""
        for name, execution in self.values:
            if name == value:
                return execution
        known = ", ".join(name for name, _ in self.values)
        raise ValueError(f"unknown {self.name} {value!r}; expected one of {known}")

    @property
    def names(self) -> tuple[str, ...]:
        """The condition's values, in order."""
        return tuple(name for name, _ in self.values)


@dataclass(frozen=True)
class PrimitiveSpec:
    """One event of a case study: its algorithms, spec, error unit, trial set-up and executor
    (see the module docstring)."""

    event: str
    algorithms: tuple[str, ...]
    spec: str
    """What the primitive's success means."""
    error_unit: str
    """What ``Outcome.error`` measures, in which unit."""
    execute: Executor
    setup: tuple[Execution, ...] = ()
    """What a trial runs before the primitive (after the condition's execution)."""
    condition: Condition | None = None
    """What the primitive depends on: a trial first runs the execution of the case's value."""
    state_matters: bool = False
    """Whether the environment state enters the primitive's own outcome (Grab-Strut: the
    lights)."""

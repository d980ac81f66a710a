"""What the HLSA acts on: an environment executes one primitive algorithm and reports success.

An environment is anything with ``start_episode`` and ``execute`` (the :class:`Environment`
protocol). One task is one episode: ``start_episode`` gives a context that flows from event to event
(for the Drake environment, the world state: arm configuration, strut pose estimate), and every
``execute`` returns an :class:`Outcome`. An exception or a fault inside a primitive is that
primitive's failure: environments report it as ``Outcome(success=False, fault=...)``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from im_drake.machine import Machine, MachineError, Task


@dataclass(frozen=True)
class Outcome:
    """The feedback of one executed algorithm.

    ``success`` is the paper's z (True = met its spec). ``error`` is the measured spec quantity
    (e.g. a pose error in m, a force error in N) when the primitive measures one; ``fault`` names a
    simulation fault (solver failure, NaN, IK failure) that made the algorithm fail.
    """

    success: bool
    error: float | None = None
    fault: str | None = None
    details: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class Environment(Protocol):
    """The protocol between the HLSA and the world it acts on."""

    def start_episode(self, state: int, task: Task, rng: np.random.Generator) -> Any:
        """Begin one task in environment ``state``; return the episode's context."""

    def execute(self, state: int, event: str, algorithm: str, context: Any) -> Outcome:
        """Run ``algorithm`` for ``event`` in ``state`` within the episode ``context``."""


def environment_name(factory: object | None) -> str:
    """The name an environment factory goes by in results: ``"table"`` for none, else its
    ``name`` (an :class:`EnvironmentPlugin`'s) or its function name."""
    if factory is None:
        return "table"
    return getattr(factory, "name", getattr(factory, "__name__", "environment"))


@dataclass(frozen=True)
class EnvironmentPlugin:
    """What a package registers under the ``im_drake.environments`` entry point (``--env NAME``):
    the environment's ``name``, ``make(machine, scenario or None) -> Environment`` and, when the
    environment takes a scenario file (``--scenario FILE``), ``load_scenario(path) -> scenario``,
    which raises a ``ValueError`` naming the file and the field. Called with a machine, the plugin
    is the experiment's environment factory, with ``scenario`` (set by :meth:`with_scenario`)."""

    name: str
    make: Callable[[Machine, Any], Environment]
    load_scenario: Callable[[Path], Any] | None = None
    scenario: Any = None

    def __call__(self, machine: Machine, scenario: Any = None) -> Environment:
        return self.make(machine, self.scenario if scenario is None else scenario)

    def with_scenario(self, path: Path) -> EnvironmentPlugin:
        """This plugin with the scenario of the file ``path`` (ValueError when it takes none)."""
        if self.load_scenario is None:
            raise ValueError(f"--scenario: the {self.name} environment takes no scenario")
        return dataclasses.replace(self, scenario=self.load_scenario(path))


@dataclass
class TableContext:
    rng: np.random.Generator


class TableEnvironment:
    """Bernoulli successes drawn from the machine file's reliabilities (the paper's simulation)."""

    def __init__(self, machine: Machine) -> None:
        if not machine.has_reliabilities:
            raise MachineError(
                f"the table environment needs a 'reliability' for every algorithm; missing at "
                f"{machine.missing_reliabilities_listed()}"
            )
        self.machine = machine

    def start_episode(self, state: int, task: Task, rng: np.random.Generator) -> TableContext:
        return TableContext(rng)

    def execute(self, state: int, event: str, algorithm: str, context: TableContext) -> Outcome:
        spec = self.machine.event(event)
        reliability = spec.algorithms[spec.algorithm_index(algorithm)].reliability
        assert reliability is not None
        return Outcome(success=bool(context.rng.random() < reliability[state]))


@dataclass
class Execution:
    """One executed algorithm, as a learner records it (``Learner.step_environment``)."""

    run: int
    event: str
    algorithm: str
    outcome: Outcome


def execute_safely(
    environment: Environment, state: int, event: str, algorithm: str, context: Any
) -> Outcome:
    """Run a primitive; any exception it raises is that primitive's failure, recorded as a fault."""
    try:
        outcome = environment.execute(state, event, algorithm, context)
    except Exception as error:  # noqa: BLE001 - a fault inside a primitive is its failure
        return Outcome(success=False, fault=f"{type(error).__name__}: {error}")
    return outcome

"""Experiments: many independent runs (sample functions) of the HLSA, their curves and summary.

:func:`run_experiment` runs ``runs`` machines for ``iterations`` iterations against an environment
whose state follows a :class:`Schedule`. Against the table environment all runs advance together,
vectorised; against any other environment (Drake) each run is one sequence of episodes, spread over
worker processes, with its own generator spawned from the seed, so a run's numbers do not depend on
the number of workers.
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace

import numpy as np
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from im_drake.environment import Environment, TableEnvironment
from im_drake.hlsa import HLSA, Execution, LearningConfig, Propagation
from im_drake.learning import RecursiveMean
from im_drake.machine import Machine, MachineError

EnvironmentFactory = Callable[[Machine], Environment]


@dataclass(frozen=True)
class Schedule:
    """The environment state at each iteration: ``changes[i] = (first_iteration, state)``.

    Iterations count from 1. ``Schedule.switch(0, 1, at=400)`` is state 0 for iterations 1-400,
    then state 1: the paper's lights going off at step 400.
    """

    changes: tuple[tuple[int, int], ...] = ((1, 0),)

    def __post_init__(self) -> None:
        firsts = [first for first, _ in self.changes]
        if not firsts or firsts[0] != 1 or firsts != sorted(set(firsts)):
            raise ValueError(f"schedule must start at iteration 1 and increase, got {self.changes}")

    @classmethod
    def constant(cls, state: int) -> Schedule:
        return cls(((1, state),))

    @classmethod
    def switch(cls, before: int, after: int, at: int) -> Schedule:
        """State ``before`` for iterations 1..``at``, then ``after``."""
        if at < 1:
            raise ValueError(f"the switch iteration must be >= 1, got {at}")
        return cls(((1, before), (at + 1, after)))

    def state_at(self, iteration: int) -> int:
        state = self.changes[0][1]
        for first, next_state in self.changes:
            if iteration >= first:
                state = next_state
        return state

    def states(self, iterations: int) -> np.ndarray:
        return np.array([self.state_at(t) for t in range(1, iterations + 1)])


@dataclass(frozen=True)
class ExperimentSettings:
    """Everything that determines an experiment's numbers, besides the machine and environment."""

    runs: int = 50
    iterations: int = 800
    schedule: Schedule = field(default_factory=Schedule)
    observed: bool = False
    forgetting: float = 1.0
    propagation: Propagation = "best"
    seed: int = 0

    def validate(self, machine: Machine) -> None:
        if self.runs < 1 or self.iterations < 1:
            raise MachineError(
                f"runs and iterations must be >= 1, got {self.runs} and {self.iterations}"
            )
        if not 0.0 < self.forgetting <= 1.0:
            raise MachineError(f"the forgetting factor must be in (0, 1], got {self.forgetting}")
        for _, state in self.schedule.changes:
            machine.state_index(state)

    def learning_config(self) -> LearningConfig:
        return LearningConfig(
            observed=self.observed,
            propagation=self.propagation,
            estimator=RecursiveMean(self.forgetting),
        )

    def as_dict(self) -> dict:
        settings = asdict(self)
        settings["schedule"] = [list(change) for change in self.schedule.changes]
        return settings


@dataclass(frozen=True)
class Alternative:
    """One recorded alternative: an algorithm of an event, or a production of a conflict set."""

    level: str  # "coordination" or "organization"
    decision: str  # event id, or the conflict set's left-hand side
    name: str  # algorithm name, or the production written "S -> e3 A"


def alternatives(machine: Machine) -> tuple[Alternative, ...]:
    """The alternatives in the order of :meth:`HLSA.snapshot`."""
    algorithms = [
        Alternative("coordination", e.id, a.name) for e in machine.events for a in e.algorithms
    ]
    productions = [Alternative("organization", p.lhs, str(p)) for p in machine.grammar.productions]
    return tuple(algorithms + productions)


@dataclass
class ExperimentResult:
    """Curves (mean and standard error over runs) and the final state of every run.

    ``mean[t, q, s, a]`` and ``se[t, q, s, a]``: iteration ``t+1``, quantity ``q`` (0 probability,
    1 estimated J), automata set ``s``, alternative ``a`` (see :func:`alternatives`).
    ``final[q, s, a, run]`` the values after the last iteration; ``trajectories[t, q, s, a, run]``
    when kept. ``reliability`` and ``observations`` ``[set, algorithm, run]`` (algorithms in file
    order, event by event): the learned estimates and their counts at the end.
    """

    machine: Machine
    settings: ExperimentSettings
    environment: str
    mean: np.ndarray
    se: np.ndarray
    final: np.ndarray
    reliability: np.ndarray
    observations: np.ndarray
    learning_seconds: float
    trajectories: np.ndarray | None = None
    executions: list[tuple[int, int, int, Execution]] = field(default_factory=list)

    @property
    def set_names(self) -> tuple[str, ...]:
        return self.machine.states if self.settings.observed else ("shared",)

    @property
    def alternatives(self) -> tuple[Alternative, ...]:
        return alternatives(self.machine)


class _Recorder:
    """Records every iteration: the raw state of all runs when it fits in memory (the cheapest per
    iteration), else only sums over runs of the snapshot and of its square."""

    RAW_LIMIT_BYTES = 256 * 2**20

    def __init__(self, hlsa: HLSA, iterations: int, keep: bool) -> None:
        self.hlsa = hlsa
        self.runs = hlsa.runs
        arrays = hlsa.state_arrays()
        raw_bytes = iterations * sum(a.nbytes for a in arrays)
        self.raw = (
            [np.empty((iterations, *a.shape)) for a in arrays]
            if (keep or raw_bytes <= self.RAW_LIMIT_BYTES)
            else None
        )
        self.keep = keep
        quantities, sets, width, _ = hlsa.snapshot().shape
        self.moments = None if self.raw else np.zeros((iterations, 2, quantities, sets, width))

    def record(self, t: int) -> None:
        if self.raw is not None:
            for buffer, array in zip(self.raw, self.hlsa.state_arrays(), strict=True):
                buffer[t] = array
        else:
            self.moments[t] = self.hlsa.moments()

    def finish(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Mean and standard error over runs per iteration, and the trajectories if kept."""
        if self.raw is not None:
            trajectories = self.hlsa.arrange(*self.raw)
            mean, se = _mean_and_se(trajectories)
            return mean, se, trajectories if self.keep else None
        total, squares = self.moments[:, 0], self.moments[:, 1]
        mean = total / self.runs
        if self.runs < 2:
            return mean, np.full_like(mean, np.nan), None
        variance = np.maximum(squares - self.runs * mean**2, 0.0) / (self.runs - 1)
        return mean, np.sqrt(variance / self.runs), None


def _mean_and_se(trajectories: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard error over the last axis (the runs)."""
    runs = trajectories.shape[-1]
    mean = trajectories.mean(axis=-1)
    if runs < 2:
        return mean, np.full_like(mean, np.nan)
    return mean, trajectories.std(axis=-1, ddof=1) / np.sqrt(runs)


def run_experiment(
    machine: Machine,
    settings: ExperimentSettings,
    environment: EnvironmentFactory | None = None,
    *,
    workers: int = 1,
    keep_trajectories: bool = False,
    progress: bool = False,
) -> ExperimentResult:
    """Run the experiment; the table environment (vectorised) when ``environment`` is None.

    ``environment`` is a factory ``machine -> Environment``: it is called once per worker process
    (Drake diagrams are built once per worker and re-used across episodes).
    """
    settings.validate(machine)
    if environment is None:
        return _run_table(machine, settings, keep_trajectories, progress)
    return _run_episodes(machine, settings, environment, workers, keep_trajectories, progress)


def _run_table(
    machine: Machine, settings: ExperimentSettings, keep: bool, progress: bool
) -> ExperimentResult:
    table = TableEnvironment(machine).reliability_table()
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(settings.seed)))
    hlsa = HLSA(machine, settings.runs, settings.learning_config())
    table = table[:, hlsa.layout.events.alternative, None]
    states = settings.schedule.states(settings.iterations)
    recorder = _Recorder(hlsa, settings.iterations, keep)
    start = time.perf_counter()
    # The engine's matrix products are tiny: BLAS threads only add wake-up latency to each.
    with threadpool_limits(limits=1, user_api="blas"):
        for t in tqdm(
            range(settings.iterations), disable=not progress, desc="iterations", leave=False
        ):
            hlsa.step_table(states[t], table[states[t]], rng)
            recorder.record(t)
    seconds = time.perf_counter() - start
    mean, se, trajectories = recorder.finish()
    return ExperimentResult(
        machine=machine,
        settings=settings,
        environment="table",
        mean=mean,
        se=se,
        final=hlsa.snapshot(),
        reliability=hlsa.reliability[:, hlsa.layout.algorithm_rows],
        observations=hlsa.observations[:, hlsa.layout.algorithm_rows],
        learning_seconds=seconds,
        trajectories=trajectories,
    )


# -- episodes against a general environment, one run per job, over worker processes -------------

_worker_environment: Environment | None = None
_worker_ticks: multiprocessing.Queue | None = None


@dataclass
class _RunOutput:
    run: int
    trajectory: np.ndarray  # [iteration, quantity, set, alternative]
    reliability: np.ndarray  # [set, algorithm]
    observations: np.ndarray
    executions: list[tuple[int, int, Execution]]  # (iteration, state, execution)


def _initialise_worker(
    machine: Machine, factory: EnvironmentFactory, ticks: multiprocessing.Queue | None
) -> None:
    global _worker_environment, _worker_ticks
    _worker_environment = factory(machine)
    _worker_ticks = ticks


def _one_run(
    machine: Machine, settings: ExperimentSettings, run: int, seed: np.random.SeedSequence
) -> _RunOutput:
    assert _worker_environment is not None
    rng = np.random.Generator(np.random.PCG64(seed))
    hlsa = HLSA(machine, 1, settings.learning_config())
    states = settings.schedule.states(settings.iterations)
    trajectory = np.zeros((settings.iterations, *hlsa.snapshot()[..., 0].shape))
    log: list[tuple[int, int, Execution]] = []
    for t in range(settings.iterations):
        _, executions = hlsa.step_environment(int(states[t]), _worker_environment, [rng])
        log.extend((t + 1, int(states[t]), replace(e, run=run)) for e in executions)
        trajectory[t] = hlsa.snapshot()[..., 0]
        if _worker_ticks is not None:
            _worker_ticks.put(1)
    rows = hlsa.layout.algorithm_rows
    return _RunOutput(
        run, trajectory, hlsa.reliability[:, rows, 0], hlsa.observations[:, rows, 0], log
    )


def _run_episodes(
    machine: Machine,
    settings: ExperimentSettings,
    factory: EnvironmentFactory,
    workers: int,
    keep: bool,
    progress: bool,
) -> ExperimentResult:
    seeds = np.random.SeedSequence(settings.seed).spawn(settings.runs)
    jobs = [(machine, settings, run, seeds[run]) for run in range(settings.runs)]
    total_steps = settings.runs * settings.iterations
    start = time.perf_counter()
    with tqdm(total=total_steps, disable=not progress, desc="episodes", leave=False) as bar:
        if workers <= 1:
            _initialise_worker(machine, factory, None)
            outputs = []
            for job in jobs:
                outputs.append(_one_run(*job))
                bar.update(settings.iterations)
        else:
            outputs = _run_pool(machine, factory, jobs, workers, bar)
    seconds = time.perf_counter() - start
    outputs.sort(key=lambda output: output.run)

    trajectories = np.stack([o.trajectory for o in outputs], axis=-1)
    mean, se = _mean_and_se(trajectories)
    return ExperimentResult(
        machine=machine,
        settings=settings,
        environment=getattr(factory, "name", getattr(factory, "__name__", "environment")),
        mean=mean,
        se=se,
        final=trajectories[-1],
        reliability=np.stack([o.reliability for o in outputs], axis=-1),
        observations=np.stack([o.observations for o in outputs], axis=-1),
        learning_seconds=seconds,
        trajectories=trajectories if keep else None,
        executions=[(o.run, t, s, e) for o in outputs for t, s, e in o.executions],
    )


def _run_pool(
    machine: Machine,
    factory: EnvironmentFactory,
    jobs: Sequence[tuple],
    workers: int,
    bar: tqdm,
) -> list[_RunOutput]:
    context = multiprocessing.get_context("fork" if os.name == "posix" else "spawn")
    ticks = context.Queue()
    with context.Pool(workers, _initialise_worker, (machine, factory, ticks)) as pool:
        pending = [pool.apply_async(_one_run, job) for job in jobs]
        while not all(p.ready() for p in pending):
            try:
                bar.update(ticks.get(timeout=0.2))
            except queue.Empty:
                continue
        outputs = [p.get() for p in pending]
    return outputs

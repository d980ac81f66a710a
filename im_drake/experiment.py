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
from typing import TYPE_CHECKING

import numpy as np
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from im_drake.design import conditional_reliabilities
from im_drake.environment import Environment, TableEnvironment
from im_drake.hierarchy import KEYINGS, Hierarchy, Keying
from im_drake.hlsa import HLSA, Execution, LearningConfig, Propagation
from im_drake.learner import Learner, PriorBelief
from im_drake.learning import RecursiveMean
from im_drake.machine import Machine, MachineError
from im_drake.schemes import parse_scheme

EnvironmentFactory = Callable[[Machine], Environment]

if TYPE_CHECKING:
    from im_drake.compare import CompareSettings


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


PAPER_FORGETTING = 0.95
"""The forgetting factor of the reliability estimates in the paper's experiment."""


@dataclass(frozen=True)
class ExperimentSettings:
    """Everything that determines an experiment's numbers, besides the machine and environment."""

    runs: int = 50
    iterations: int = 800
    schedule: Schedule = field(default_factory=Schedule)
    observed: bool = False
    forgetting: float = 1.0
    propagation: Propagation = "best"
    coordination: Keying = "context"
    """What the Coordination automata are keyed by: ``"event"`` (the paper's), ``"task"``, or
    ``"context"`` (the machine's contexts; the same as ``"event"`` for a machine without)."""
    scheme: str = "fu"
    """The learning scheme, ``NAME[:PARAM=VALUE,...]`` (:func:`im_drake.schemes.parse_scheme`)."""
    seed: int = 0
    prior: PriorBelief | None = None
    """Model-based reliabilities to start from (``learn --prior``)."""

    def validate(self, machine: Machine) -> None:
        if self.runs < 1 or self.iterations < 1:
            raise MachineError(
                f"runs and iterations must be >= 1, got {self.runs} and {self.iterations}"
            )
        if not 0.0 < self.forgetting <= 1.0:
            raise MachineError(f"the forgetting factor must be in (0, 1], got {self.forgetting}")
        if self.coordination not in KEYINGS:
            raise MachineError(
                f"coordination must be one of {', '.join(KEYINGS)}, got {self.coordination!r}"
            )
        parse_scheme(self.scheme)
        for _, state in self.schedule.changes:
            machine.state_index(state)

    def uses_paper_engine(self, machine: Machine) -> bool:
        """True when the compiled HLSA of :mod:`im_drake.hlsa` runs the experiment (Fu's scheme
        without contexts or priors); otherwise the general :class:`~im_drake.learner.Learner`."""
        return (
            parse_scheme(self.scheme).name == "fu"
            and not machine.has_contexts
            and self.prior is None
        )

    def learning_config(self) -> LearningConfig:
        return LearningConfig(
            observed=self.observed,
            propagation=self.propagation,
            coordination="task" if self.coordination == "task" else "event",
            estimator=RecursiveMean(self.forgetting),
        )

    def make_learner(self, machine: Machine, runs: int) -> HLSA | Learner:
        """The engine of ``runs`` runs for this experiment (see :meth:`uses_paper_engine`)."""
        if self.uses_paper_engine(machine):
            return HLSA(machine, runs, self.learning_config())
        return Learner(
            machine,
            runs,
            scheme=parse_scheme(self.scheme),
            keying=self.coordination,
            observed=self.observed,
            forgetting=self.forgetting,
            propagation=self.propagation,
            prior=self.prior,
            prior_state=self.schedule.changes[0][1],
        )

    @classmethod
    def paper(cls, runs: int = 50, iterations: int = 800, seed: int = 0) -> ExperimentSettings:
        """The paper's protocol: state 0 (lights on) for the first half of the iterations, then
        state 1, unobserved, estimates with forgetting factor :data:`PAPER_FORGETTING`."""
        return cls(
            runs=runs,
            iterations=iterations,
            schedule=Schedule.switch(0, 1, at=iterations // 2),
            observed=False,
            forgetting=PAPER_FORGETTING,
            seed=seed,
        )

    def as_dict(self) -> dict:
        settings = asdict(replace(self, prior=None))
        settings["schedule"] = [list(change) for change in self.schedule.changes]
        settings["prior"] = None if self.prior is None else self.prior.source
        return settings


@dataclass(frozen=True)
class Alternative:
    """One recorded alternative: an algorithm of an event, or a production of a conflict set."""

    level: str  # "coordination" or "organization"
    decision: str  # the automaton's label (e2, e2 @ <task>, e2 [stereo]), or the conflict set's lhs
    name: str  # algorithm name, or the production written "S -> e3 A"
    event: str = ""  # the event id of a Coordination alternative
    key: str = ""  # the key its automaton is kept under: "", the task, or the learning key


def alternatives(machine: Machine, coordination: Keying = "context") -> tuple[Alternative, ...]:
    """The alternatives in the order of :meth:`HLSA.snapshot` and :meth:`Learner.snapshot`."""
    hierarchy = Hierarchy(
        machine, coordination if machine.has_contexts or coordination == "task" else "event"
    )
    algorithms = [
        Alternative("coordination", a.label, algorithm.name, machine.events[a.event].id, a.key)
        for a in hierarchy.automata
        for algorithm in machine.events[a.event].algorithms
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
        return alternatives(self.machine, self.settings.coordination)


class _Recorder:
    """Records every iteration: the raw state of all runs when it fits in memory (the cheapest per
    iteration), else only sums over runs of the snapshot and of its square."""

    RAW_LIMIT_BYTES = 256 * 2**20

    def __init__(self, hlsa: HLSA | Learner, iterations: int, keep: bool) -> None:
        self.hlsa = hlsa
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

    def finish(self) -> tuple[np.ndarray, np.ndarray | None]:
        """Sums over runs (of the values and their squares) per iteration; trajectories if kept."""
        if self.raw is None:
            return self.moments, None
        trajectories = self.hlsa.arrange(*self.raw)
        moments = np.stack([trajectories.sum(axis=-1), np.square(trajectories).sum(axis=-1)], 1)
        return moments, trajectories if self.keep else None


TABLE_CHUNK_RUNS = 2500
"""Vectorised table runs are advanced in chunks of at most this many runs, each with its own
generator spawned from the seed: the chunks can run in parallel, and the numbers do not depend on
the number of workers."""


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
    (Drake diagrams are built once per worker and re-used across episodes). ``workers`` processes
    share the runs (chunks of table runs, or single episode runs).
    """
    settings.validate(machine)
    if environment is None:
        sizes = _chunk_sizes(settings.runs)
        jobs = [
            (_table_chunk, (machine, settings, size, seed, keep_trajectories))
            for size, seed in zip(
                sizes, np.random.SeedSequence(settings.seed).spawn(len(sizes)), strict=True
            )
        ]
        name = "table"
    else:
        seeds = np.random.SeedSequence(settings.seed).spawn(settings.runs)
        jobs = [
            (_episode_run, (machine, settings, run, seeds[run])) for run in range(settings.runs)
        ]
        name = getattr(environment, "name", getattr(environment, "__name__", "environment"))
    start = time.perf_counter()
    total = settings.iterations * len(jobs)
    with tqdm(total=total, disable=not progress, desc="iterations", leave=False) as bar:
        outputs = _execute(jobs, machine, environment, workers, bar)
    seconds = time.perf_counter() - start

    moments = sum(o.moments for o in outputs)
    mean = moments[:, 0] / settings.runs
    if settings.runs > 1:
        variance = np.maximum(moments[:, 1] - settings.runs * mean**2, 0.0) / (settings.runs - 1)
        se = np.sqrt(variance / settings.runs)
    else:
        se = np.full_like(mean, np.nan)
    return ExperimentResult(
        machine=machine,
        settings=settings,
        environment=name,
        mean=mean,
        se=se,
        final=np.concatenate([o.final for o in outputs], axis=-1),
        reliability=np.concatenate([o.reliability for o in outputs], axis=-1),
        observations=np.concatenate([o.observations for o in outputs], axis=-1),
        learning_seconds=seconds,
        trajectories=(
            np.concatenate([o.trajectories for o in outputs], axis=-1)
            if keep_trajectories
            else None
        ),
        executions=[execution for o in outputs for execution in o.executions],
    )


def _chunk_sizes(runs: int) -> list[int]:
    chunks = -(-runs // TABLE_CHUNK_RUNS)
    return [len(part) for part in np.array_split(np.arange(runs), chunks)]


@dataclass
class _Output:
    """What one job (a chunk of table runs, or one episode run) hands back."""

    moments: np.ndarray  # [iteration, moment, quantity, set, alternative]: sums over its runs
    final: np.ndarray  # [quantity, set, alternative, run]
    reliability: np.ndarray  # [set, algorithm, run], algorithms in file order
    observations: np.ndarray
    trajectories: np.ndarray | None  # [iteration, quantity, set, alternative, run]
    executions: list[tuple[int, int, int, Execution]] = field(default_factory=list)


def _output(hlsa: HLSA | Learner, moments: np.ndarray, trajectories: np.ndarray | None) -> _Output:
    reliability, observations = hlsa.learned()
    return _Output(
        moments=moments,
        final=hlsa.snapshot(),
        reliability=reliability,
        observations=observations,
        trajectories=trajectories,
    )


def _table_chunk(
    machine: Machine,
    settings: ExperimentSettings,
    runs: int,
    seed: np.random.SeedSequence,
    keep: bool,
) -> _Output:
    hlsa = settings.make_learner(machine, runs)
    states = settings.schedule.states(settings.iterations)
    recorder = _Recorder(hlsa, settings.iterations, keep)
    if isinstance(hlsa, HLSA):
        rng = np.random.Generator(np.random.PCG64(seed))
        table = TableEnvironment(machine).reliability_table(hlsa.layout)[
            :, hlsa.layout.events.alternative, None
        ]

        def step(t: int) -> None:
            hlsa.step_table(states[t], table[states[t]], rng)
    else:
        learner = hlsa
        TableEnvironment(machine)  # names what the table lacks
        truth = np.stack(
            [
                learner.hierarchy.truth(conditional_reliabilities(machine, s))
                for s in range(len(machine.states))
            ]
        )
        scheme_seed, environment_seed = seed.spawn(2)
        rng = np.random.Generator(np.random.PCG64(scheme_seed))
        environment_rng = np.random.Generator(np.random.PCG64(environment_seed))
        shape = (learner.hierarchy.length, runs)

        def step(t: int) -> None:
            learner.step_table(int(states[t]), truth[states[t]], rng, environment_rng.random(shape))

    # The engine's matrix products are tiny: BLAS threads only add wake-up latency to each.
    with threadpool_limits(limits=1, user_api="blas"):
        for t in range(settings.iterations):
            step(t)
            recorder.record(t)
            _tick()
    moments, trajectories = recorder.finish()
    return _output(hlsa, moments, trajectories)


def _episode_run(
    machine: Machine, settings: ExperimentSettings, run: int, seed: np.random.SeedSequence
) -> _Output:
    assert _worker_environment is not None
    rng = np.random.Generator(np.random.PCG64(seed))
    hlsa = settings.make_learner(machine, 1)
    states = settings.schedule.states(settings.iterations)
    recorder = _Recorder(hlsa, settings.iterations, keep=True)
    log: list[tuple[int, int, int, Execution]] = []
    for t in range(settings.iterations):
        executions = hlsa.step_environment(int(states[t]), _worker_environment, [rng])[-1]
        log.extend((run, t + 1, int(states[t]), replace(e, run=run)) for e in executions)
        recorder.record(t)
        _tick()
    moments, trajectories = recorder.finish()
    output = _output(hlsa, moments, trajectories)
    output.executions = log
    return output


def run_compare_episodes(
    machine: Machine,
    truth: Machine,
    settings: CompareSettings,
    scheme_index: int,
    factory: EnvironmentFactory,
    workers: int,
    progress: Callable[[int], None] | None,
) -> tuple[np.ndarray, np.ndarray]:
    """One scheme of a comparison against an environment (Drake): each run its own sequence of
    episodes from its own generator (the same for every scheme), spread over ``workers``."""
    seeds = np.random.SeedSequence(settings.seed).spawn(settings.runs)
    jobs = [
        (_compare_run, (machine, truth, settings, scheme_index, seeds[run]))
        for run in range(settings.runs)
    ]
    with tqdm(total=settings.iterations * len(jobs), disable=True) as bar:
        if progress is not None:
            bar.update = progress  # type: ignore[method-assign]
        outputs = _execute(jobs, machine, factory, workers, bar)
    within = np.stack([o[0] for o in outputs], axis=1)
    gap = np.stack([o[1] for o in outputs], axis=1)
    return within, gap


def _compare_run(
    machine: Machine,
    truth: Machine,
    settings: CompareSettings,
    scheme_index: int,
    seed: np.random.SeedSequence,
) -> tuple[np.ndarray, np.ndarray]:
    from im_drake.compare import make_learner, measure, optimum_costs, truth_tables

    assert _worker_environment is not None
    rng = np.random.Generator(np.random.PCG64(seed))
    learner = make_learner(machine, 1, settings, scheme_index)
    table = truth_tables(truth, learner.hierarchy)
    states = settings.states()
    j_star = optimum_costs(truth, states)
    within = np.zeros(settings.iterations, dtype=bool)
    gap = np.zeros(settings.iterations)
    for t in range(settings.iterations):
        state = int(states[t])
        tasks, slots, _ = learner.step_environment(state, _worker_environment, [rng])
        within[t], gap[t] = (
            value[0]
            for value in measure(learner, table, state, tasks, slots, j_star[t], settings.tolerance)
        )
        _tick()
    return within, gap


# -- running jobs in this process or over worker processes --------------------------------------

_worker_environment: Environment | None = None
_worker_ticks: multiprocessing.Queue | None = None
_local_bar: tqdm | None = None


def _initialise_worker(
    machine: Machine, factory: EnvironmentFactory | None, ticks: multiprocessing.Queue | None
) -> None:
    global _worker_environment, _worker_ticks
    _worker_environment = factory(machine) if factory is not None else None
    _worker_ticks = ticks


def _tick() -> None:
    """One iteration done: advance the progress bar (through a queue from a worker process)."""
    if _worker_ticks is not None:
        _worker_ticks.put(1)
    elif _local_bar is not None:
        _local_bar.update(1)


def _call(job: tuple[Callable, tuple]) -> _Output:
    function, arguments = job
    return function(*arguments)


def _execute(
    jobs: Sequence[tuple[Callable, tuple]],
    machine: Machine,
    factory: EnvironmentFactory | None,
    workers: int,
    bar: tqdm,
) -> list[_Output]:
    global _local_bar
    if workers <= 1 or len(jobs) == 1:
        _initialise_worker(machine, factory, None)
        _local_bar = bar
        try:
            return [_call(job) for job in jobs]
        finally:
            _local_bar = None
    context = multiprocessing.get_context("fork" if os.name == "posix" else "spawn")
    ticks = context.Queue()
    with context.Pool(
        min(workers, len(jobs)), _initialise_worker, (machine, factory, ticks)
    ) as pool:
        pending = [pool.apply_async(_call, (job,)) for job in jobs]
        while not all(p.ready() for p in pending):
            try:
                bar.update(ticks.get(timeout=0.2))
            except queue.Empty:
                continue
        return [p.get() for p in pending]

"""Experiments: many independent runs (sample functions) of the HLSA, their curves and summary.

:func:`run_experiment` runs ``runs`` machines for ``iterations`` iterations against an environment
whose state follows a :class:`Schedule`. Against the table environment all runs advance together,
vectorised; against any other environment (Drake) each run is one sequence of episodes, spread over
worker processes, with its own generator spawned from the seed, so a run's numbers do not depend on
the number of workers.
"""

from __future__ import annotations

import functools
import hashlib
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields, replace

import numpy as np
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from im_drake.checkpoint import Checkpoint, holds_arrays, run_units
from im_drake.design import Design, conditional_reliabilities, optimal_design
from im_drake.environment import (
    Environment,
    Execution,
    Outcome,
    TableEnvironment,
    environment_name,
)
from im_drake.execution import (
    Backend,
    Record,
    array_text,
    default_backend,
    generator,
    resource,
    spawn_seeds,
    text_array,
    tick,
)
from im_drake.hierarchy import KEYINGS, Hierarchy, Keying, Propagation
from im_drake.learner import Footprint, Learner, PriorBelief
from im_drake.machine import Machine, MachineError
from im_drake.schemes import Fu, Scheme, parse_scheme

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
        if not _is_whole(at) or at < 1:
            raise ValueError(f"the switch iteration must be >= 1, got {at!r}")
        return cls(((1, before), (at + 1, after)))

    def state_at(self, iteration: int) -> int:
        state = self.changes[0][1]
        for first, next_state in self.changes:
            if iteration >= first:
                state = next_state
        return state

    def states(self, iterations: int) -> np.ndarray:
        return np.array([self.state_at(t) for t in range(1, iterations + 1)])


def _is_whole(value: object) -> bool:
    """True for an ``int`` (numpy's too), not a bool: a count, an iteration or a seed."""
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


PAPER_FORGETTING = 0.95
"""The forgetting factor of the reliability estimates in the paper's experiment."""


@dataclass(frozen=True)
class LearningSettings:
    """What determines learning runs' numbers besides the machine, the environment and the
    scheme: the one definition experiments (:class:`ExperimentSettings`, ``learn``) and
    comparisons (:class:`~im_drake.compare.CompareSettings`, ``compare``) share."""

    runs: int = 50
    iterations: int = 800
    schedule: Schedule = field(default_factory=Schedule)
    """The state at each iteration (a tuple of ``(first iteration, state)`` is made one)."""
    observed: bool = False
    forgetting: float = 1.0
    propagation: Propagation = "best"
    coordination: Keying = "context"
    """What the Coordination automata are keyed by: ``"event"`` (the paper's), ``"task"``, or
    ``"context"`` (the machine's contexts; the same as ``"event"`` for a machine without)."""
    seed: int = 0
    prior: PriorBelief | None = None
    """Model-based reliabilities to start from (``--prior``)."""

    def __post_init__(self) -> None:
        if isinstance(self.schedule, tuple):
            object.__setattr__(self, "schedule", Schedule(tuple(map(tuple, self.schedule))))
        for name, least in (("runs", 1), ("iterations", 1), ("seed", 0)):
            value = getattr(self, name)
            if not _is_whole(value) or value < least:
                raise ValueError(f"{name} must be a whole number >= {least}, got {value!r}")
        forgetting = self.forgetting
        if (
            isinstance(forgetting, bool)
            or not isinstance(forgetting, int | float)
            or not 0.0 < forgetting <= 1.0
        ):
            raise ValueError(f"the forgetting factor must be in (0, 1], got {forgetting!r}")
        if not isinstance(self.schedule, Schedule):
            raise ValueError(f"schedule must be a Schedule, got {self.schedule!r}")
        for first, _ in self.schedule.changes:
            if first > self.iterations:
                raise ValueError(
                    f"schedule: the state changes at iteration {first}, after the last of "
                    f"{self.iterations} iterations: switch at most at iteration "
                    f"{self.iterations - 1} (Schedule.switch(before, after, at=K) changes the "
                    "state after iteration K)"
                )

    def states(self) -> np.ndarray:
        """The state at each iteration (from 1)."""
        return self.schedule.states(self.iterations)

    def learner(
        self, machine: Machine, runs: int, scheme: Scheme, keying: Keying | None = None
    ) -> Learner:
        """A learner of ``runs`` runs with a fresh copy of ``scheme`` (a settings object's
        scheme is never bound), keyed by ``keying`` (default: :attr:`coordination`)."""
        return Learner(
            machine,
            runs,
            scheme=scheme.fresh(),
            keying=self.coordination if keying is None else keying,
            observed=self.observed,
            forgetting=self.forgetting,
            propagation=self.propagation,
            prior=self.prior,
            prior_state=self.schedule.changes[0][1],
        )

    def as_dict(self) -> dict:
        """The settings as JSON values (the prior by its source)."""
        settings = {f.name: getattr(self, f.name) for f in fields(LearningSettings)}
        settings["schedule"] = [list(change) for change in self.schedule.changes]
        settings["prior"] = None if self.prior is None else self.prior.source
        return settings


@dataclass(frozen=True)
class ExperimentSettings(LearningSettings):
    """Everything that determines an experiment's numbers, besides the machine and environment:
    the shared settings and one scheme."""

    scheme: Scheme = field(default_factory=Fu)
    """The learning scheme: an object, or ``NAME[:PARAM=VALUE,...]`` parsed once here
    (:func:`im_drake.schemes.parse_scheme`)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if isinstance(self.scheme, str):
            object.__setattr__(self, "scheme", parse_scheme(self.scheme))
        if not isinstance(self.scheme, Scheme):
            raise ValueError(f"scheme must be a Scheme or its spec, got {self.scheme!r}")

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
        for _, state in self.schedule.changes:
            machine.state_index(state)

    def record_bytes(self, machine: Machine, episodes: bool = False) -> int:
        """Memory (bytes) that the records of every iteration take before they are combined:
        each unit's record (:class:`_Recorder`: the raw state of its runs, or the sums over them)
        plus the combined curves. ``episodes``: one unit per run (an episode environment, whose
        units keep their raw state), else chunks of table runs."""
        footprint = self.footprint(machine)
        per_run = self.iterations * footprint.state_bytes_per_run
        quantities, sets, width = footprint.snapshot_shape
        moments = self.iterations * 2 * quantities * sets * width * 8
        if episodes:
            return self.runs * per_run + moments
        units = _chunk_count(self.runs)
        raw = per_run * -(-self.runs // units)  # the largest chunk's
        return units * (raw if raw <= _Recorder.RAW_LIMIT_BYTES else moments) + moments

    def footprint(self, machine: Machine) -> Footprint:
        """The sizes of this experiment's learners' records (:class:`Footprint`)."""
        return Footprint.of(machine, self.scheme, self.coordination, self.observed)

    def make_learner(self, machine: Machine, runs: int) -> Learner:
        """The learner of ``runs`` runs for this experiment."""
        return self.learner(machine, runs, self.scheme)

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
        settings = super().as_dict()
        settings["scheme"] = self.scheme.spec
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
    """The alternatives in the order of :meth:`Learner.snapshot`."""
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

    @functools.cached_property
    def alternatives(self) -> tuple[Alternative, ...]:
        """The recorded alternatives (:func:`alternatives`), built once."""
        return alternatives(self.machine, self.settings.coordination)

    @functools.cached_property
    def optima(self) -> tuple[Design, ...] | None:
        """The off-line optimum of every environment state from the machine file's reliabilities
        (:func:`~im_drake.design.optimal_design`), computed once; None for a machine without
        reliabilities."""
        if not self.machine.has_reliabilities:
            return None
        return tuple(optimal_design(self.machine, s) for s in range(len(self.machine.states)))


class _Recorder:
    """Records every iteration: the raw state of all runs when it fits in memory (the cheapest per
    iteration), else only sums over runs of the snapshot and of its square."""

    RAW_LIMIT_BYTES = 256 * 2**20

    def __init__(self, learner: Learner, iterations: int, keep: bool) -> None:
        self.learner = learner
        arrays = learner.state_arrays()
        raw_bytes = iterations * sum(a.nbytes for a in arrays)
        self.raw = (
            [np.empty((iterations, *a.shape)) for a in arrays]
            if (keep or raw_bytes <= self.RAW_LIMIT_BYTES)
            else None
        )
        self.keep = keep
        quantities, sets, width, _ = learner.snapshot().shape
        self.moments = None if self.raw else np.zeros((iterations, 2, quantities, sets, width))

    def record(self, t: int) -> None:
        if self.raw is not None:
            for buffer, array in zip(self.raw, self.learner.state_arrays(), strict=True):
                buffer[t] = array
        else:
            self.moments[t] = self.learner.moments()

    def finish(self) -> tuple[np.ndarray, np.ndarray | None]:
        """Sums over runs (of the values and their squares) per iteration; trajectories if kept."""
        if self.raw is None:
            return self.moments, None
        trajectories = self.learner.arrange(*self.raw)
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
    backend: Backend | None = None,
    checkpoint: Checkpoint | None = None,
) -> ExperimentResult:
    """Run the experiment; the table environment (vectorised) when ``environment`` is None.

    ``environment`` is a factory ``machine -> Environment``: it is called once per worker process
    (Drake diagrams are built once per worker and re-used across episodes). The units (chunks of
    table runs, or single episode runs) run on ``backend`` (default: ``workers`` local processes,
    or the Dask scheduler of :data:`~im_drake.execution.SCHEDULER_VARIABLE`). With
    ``checkpoint`` every finished unit is kept there and a checkpoint of the same experiment is
    resumed: the numbers are the same on any backend, resumed or not.
    """
    settings.validate(machine)
    if environment is None:
        sizes = _chunk_sizes(settings.runs)
        jobs = [
            (_table_chunk, (machine, settings, size, seed, keep_trajectories))
            for size, seed in zip(sizes, spawn_seeds(settings.seed, len(sizes)), strict=True)
        ]
    else:
        sizes = [1] * settings.runs
        seeds = spawn_seeds(settings.seed, settings.runs)
        jobs = [
            (_episode_run, (machine, settings, run, seeds[run])) for run in range(settings.runs)
        ]
    name = environment_name(environment)
    backend = backend or default_backend(workers)
    fingerprint = {
        "command": "experiment",
        "machine": hashlib.sha256(repr(machine).encode("utf-8")).hexdigest(),
        "settings": settings.as_dict(),
        "environment": name,
        "keep_trajectories": keep_trajectories,
        "units": len(jobs),
    }
    trajectories = keep_trajectories or environment is not None  # every episode run keeps them
    usable = _usable(machine, settings, sizes, trajectories) if checkpoint is not None else None
    start = time.perf_counter()
    total = settings.iterations * len(jobs)
    with tqdm(total=total, disable=not progress, desc="iterations", leave=False) as bar:
        outputs = _execute(
            jobs, machine, environment, backend, bar, checkpoint, fingerprint, usable
        )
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


def _chunk_count(runs: int) -> int:
    """How many chunks of at most :data:`TABLE_CHUNK_RUNS` runs advance ``runs`` table runs."""
    return -(-runs // TABLE_CHUNK_RUNS)


def _chunk_sizes(runs: int) -> list[int]:
    return [len(part) for part in np.array_split(np.arange(runs), _chunk_count(runs))]


@dataclass
class _Output:
    """What one job (a chunk of table runs, or one episode run) hands back."""

    moments: np.ndarray  # [iteration, moment, quantity, set, alternative]: sums over its runs
    final: np.ndarray  # [quantity, set, alternative, run]
    reliability: np.ndarray  # [set, algorithm, run], algorithms in file order
    observations: np.ndarray
    trajectories: np.ndarray | None  # [iteration, quantity, set, alternative, run]
    executions: list[tuple[int, int, int, Execution]] = field(default_factory=list)


def _output(learner: Learner, moments: np.ndarray, trajectories: np.ndarray | None) -> _Output:
    reliability, observations = learner.learned()
    return _Output(
        moments=moments,
        final=learner.snapshot(),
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
    learner = settings.make_learner(machine, runs)
    states = settings.schedule.states(settings.iterations)
    recorder = _Recorder(learner, settings.iterations, keep)
    TableEnvironment(machine)  # names what the table lacks
    truth = np.stack(
        [
            learner.hierarchy.truth(conditional_reliabilities(machine, s))
            for s in range(len(machine.states))
        ]
    )
    rng = generator(seed)

    def step(t: int) -> None:
        learner.step_table(int(states[t]), truth[states[t]], rng)

    # The engine's matrix products are tiny: BLAS threads only add wake-up latency to each.
    with threadpool_limits(limits=1, user_api="blas"):
        for t in range(settings.iterations):
            step(t)
            recorder.record(t)
            _tick()
    moments, trajectories = recorder.finish()
    return _output(learner, moments, trajectories)


def _episode_run(
    machine: Machine, settings: ExperimentSettings, run: int, seed: np.random.SeedSequence
) -> _Output:
    assert _worker_environment is not None
    rng = generator(seed)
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


# -- running jobs on the execution backend, their outputs as data ------------------------------

_worker_environment: Environment | None = None


def _initialise_worker(machine: Machine, factory: EnvironmentFactory | None) -> None:
    """The environment of this worker process: built on its first unit, then re-used."""
    global _worker_environment
    _worker_environment = resource(factory, machine) if factory is not None else None


def _tick() -> None:
    """One iteration done: advance the progress bar (see :func:`im_drake.execution.tick`)."""
    tick(1)


def _unit(
    function: Callable[..., _Output],
    arguments: tuple,
    machine: Machine,
    factory: EnvironmentFactory | None,
) -> Record:
    _initialise_worker(machine, factory)
    return _encode(function(*arguments))


def _execute(
    jobs: Sequence[tuple[Callable, tuple]],
    machine: Machine,
    factory: EnvironmentFactory | None,
    backend: Backend,
    bar: tqdm,
    checkpoint: Checkpoint | None = None,
    fingerprint: dict[str, object] | None = None,
    usable: Callable[[int, Record], bool] | None = None,
) -> list[_Output]:
    units = [(_unit, (function, arguments, machine, factory)) for function, arguments in jobs]
    records = run_units(
        backend,
        units,
        checkpoint=checkpoint,
        fingerprint=fingerprint,
        usable=usable,
        weights=[bar.total // len(jobs)] * len(jobs),
        bar=bar,
        name="run" if factory is not None else "chunk",
    )
    return [_decode(record) for record in records]


def _encode(output: _Output) -> Record:
    """A job's output as data (arrays, the executions as JSON): what a checkpoint keeps."""
    record: Record = {
        "moments": output.moments,
        "final": output.final,
        "reliability": output.reliability,
        "observations": output.observations,
        "executions": text_array(
            json.dumps(
                [
                    [run, t, state, e.run, e.event, e.algorithm, bool(e.outcome.success)]
                    + [e.outcome.error, e.outcome.fault, e.outcome.details]
                    for run, t, state, e in output.executions
                ],
                default=_plain,
            )
        ),
    }
    if output.trajectories is not None:
        record["trajectories"] = output.trajectories
    return record


def _decode(record: Record) -> _Output:
    executions = [
        (run, t, state, Execution(e_run, event, algorithm, Outcome(success, error, fault, details)))
        for run, t, state, e_run, event, algorithm, success, error, fault, details in json.loads(
            array_text(record["executions"])
        )
    ]
    return _Output(
        moments=record["moments"],
        final=record["final"],
        reliability=record["reliability"],
        observations=record["observations"],
        trajectories=record.get("trajectories"),
        executions=executions,
    )


def _usable(
    machine: Machine, settings: ExperimentSettings, sizes: Sequence[int], trajectories: bool
) -> Callable[[int, Record], bool]:
    """Whether a record kept in a checkpoint (perhaps damaged) can be unit ``index``'s, of
    ``sizes[index]`` runs: the arrays :func:`_encode` writes (``trajectories`` among them or not),
    floats of the shapes the engine gives, and executions as text that decodes. The engine's
    shapes come from a one-run learner built at the first kept unit (a fresh run has none)."""

    @functools.cache
    def engine_shapes() -> tuple[tuple[int, ...], tuple[int, ...]]:
        """The engine's cells and algorithms, without the runs axis."""
        learner = settings.make_learner(machine, 1)
        return learner.snapshot().shape[:-1], learner.learned()[0].shape[:-1]

    def usable(index: int, record: Record) -> bool:
        runs = sizes[index]
        cells, algorithms = engine_shapes()
        shapes = {
            "moments": (settings.iterations, 2, *cells),
            "final": (*cells, runs),
            "reliability": (*algorithms, runs),
            "observations": (*algorithms, runs),
            **({"trajectories": (settings.iterations, *cells, runs)} if trajectories else {}),
        }
        arrays = {key: (shape, "f") for key, shape in shapes.items()}
        if not holds_arrays(record, {**arrays, "executions": ((), "U")}):
            return False
        try:
            _decode(record)
        except (ValueError, TypeError):
            return False
        return True

    return usable


def _plain(value: object) -> object:
    """JSON for numpy values inside an outcome's details."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot keep {type(value).__name__} in a checkpoint")

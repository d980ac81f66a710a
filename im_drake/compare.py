"""Schemes side by side: every scheme on the same environment random numbers, against J*.

For each scheme, ``runs`` independent learners follow the same schedule; every iteration records,
per run, three things measured against the off-line optimum ``J*`` of the state in force (from the
*truth* table: the machine file's reliabilities, or another machine's such as the Drake Monte
Carlo's conditional table):

- whether the run's **recommended design** (the task of least estimated J and, per automaton, the
  algorithm of least estimated J, through the same propagation the machine learns with; point
  estimates: the recursive mean for probability schemes, the posterior mean for posterior
  schemes) is within ``tolerance`` (0.01) of ``J*``, by its true J;
- the true expected J of the design the policy **executed** at that iteration minus ``J*``: an
  unbiased sample of the policy's expected J minus ``J*``;
- the cumulative sum of the latter, the run's (pseudo-)regret in J.

Against the table environment all schemes see the same uniforms: a run's outcome at (iteration,
position) is ``u < R`` with ``u`` from one environment stream per chunk of runs, shared by the
schemes. Against another environment (Drake) each run's episodes are drawn from its own seeded
generator, the same for every scheme.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import stats
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from im_drake.checkpoint import run_units
from im_drake.design import Design, conditional_reliabilities, design_label, optimal_design
from im_drake.environment import Environment, environment_name
from im_drake.execution import (
    Backend,
    Record,
    default_backend,
    generator,
    resource,
    spawn_seeds,
    tick,
)
from im_drake.experiment import LearningSettings
from im_drake.hierarchy import KEYINGS, Hierarchy, Keying
from im_drake.learner import Learner
from im_drake.machine import Machine, MachineError
from im_drake.schemes import Scheme, parse_scheme

TOLERANCE = 0.01
"""A recommended design within this much of J* counts as at the optimum."""

CHUNK_RUNS = 2500
"""Table runs are advanced in chunks of at most this many, each with its own streams."""

RECORD_BYTES = 32
"""Memory a comparison takes per (scheme, run, iteration): the at-the-optimum flag and the gap it
records (9 bytes), and the regret and curves computed from them, with room."""


@dataclass(frozen=True)
class Competitor:
    """One scheme of a comparison, parsed once: ``label`` as written
    (``NAME[:PARAM=VALUE,...][@KEYING]``), the scheme and the keying it runs with."""

    label: str
    scheme: Scheme
    keying: Keying


def competitor(entry: str, default: Keying) -> Competitor:
    """Parse ``SCHEME[@KEYING]``; raises :class:`ValueError` for an unknown scheme or keying."""
    spec, _, keying = entry.partition("@")
    keying = keying.strip() or default
    if keying not in KEYINGS:
        raise ValueError(
            f"{entry!r}: unknown keying {keying!r} after '@' (keyings: {', '.join(KEYINGS)})"
        )
    return Competitor(entry, parse_scheme(spec), keying)  # type: ignore[arg-type]


@dataclass(frozen=True)
class CompareSettings(LearningSettings):
    """What determines a comparison's numbers, besides the machines and environment: the
    settings every learner shares (:class:`~im_drake.experiment.LearningSettings`), the schemes
    compared and the tolerance of "at the optimum"."""

    runs: int = 500
    iterations: int = 400
    schemes: tuple[str, ...] = ()
    """Each ``NAME[:PARAM=VALUE,...][@KEYING]``: a scheme, and optionally its own keying (parsed
    once into :attr:`competitors`)."""
    tolerance: float = TOLERANCE

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "schemes", tuple(self.schemes))
        object.__setattr__(
            self, "competitors", tuple(competitor(e, self.coordination) for e in self.schemes)
        )

    competitors: tuple[Competitor, ...] = field(init=False, repr=False, compare=False)

    def record_bytes(self) -> int:
        """Memory (bytes) that the per-iteration records of every scheme and run take."""
        return RECORD_BYTES * len(self.schemes) * self.runs * self.iterations

    def as_dict(self) -> dict:
        return {
            "schemes": list(self.schemes),
            "runs": self.runs,
            "iterations": self.iterations,
            "schedule": [list(c) for c in self.schedule.changes],
            "observed": self.observed,
            "keying": self.coordination,
            "forgetting": self.forgetting,
            "seed": self.seed,
            "tolerance": self.tolerance,
            "prior": self.prior is not None,
        }


@dataclass
class SchemeCurves:
    """One scheme's per-run records ``[iteration, run]``, and the design each run recommends
    after the last iteration (paper-style label, e.g. ``e3(M0) e4 e1(PI) e2(MSD4) e4 e1(PI)``)."""

    scheme: str
    within: np.ndarray
    gap: np.ndarray
    seconds: float
    final_designs: tuple[str, ...]

    @property
    def regret(self) -> np.ndarray:
        return np.cumsum(self.gap, axis=0)

    def final_counts(self, missed: bool = False) -> dict[str, int]:
        """How many runs end recommending each design, most frequent first; with ``missed``, only
        the runs whose design is not within the tolerance of J* then."""
        counts: dict[str, int] = {}
        for label, at_optimum in zip(self.final_designs, self.within[-1], strict=True):
            if not (missed and at_optimum):
                counts[label] = counts.get(label, 0) + 1
        return dict(sorted(counts.items(), key=lambda item: (-item[1], item[0])))


@dataclass
class CompareResult:
    machine: Machine
    truth: Machine
    settings: CompareSettings
    environment: str
    optimum: dict[int, Design]
    curves: list[SchemeCurves]

    def rows(self) -> list[dict]:
        """One row per (iteration, scheme): the three measures with their uncertainty."""
        states = self.settings.states()
        rows = []
        for curves in self.curves:
            within = curves.within.sum(axis=1)
            n = curves.within.shape[1]
            low, high = wilson(within, n)
            gap_mean, gap_se = _mean_se(curves.gap)
            regret_mean, regret_se = _mean_se(curves.regret)
            for t in range(len(states)):
                rows.append(
                    {
                        "iteration": t + 1,
                        "scheme": curves.scheme,
                        "state": self.truth.states[states[t]],
                        "within": within[t] / n,
                        "within_low": low[t],
                        "within_high": high[t],
                        "gap": gap_mean[t],
                        "gap_se": gap_se[t],
                        "regret": regret_mean[t],
                        "regret_se": regret_se[t],
                    }
                )
        return rows


def wilson(successes: np.ndarray, n: int, confidence: float = 0.95) -> tuple[np.ndarray, ...]:
    """Wilson score interval of ``successes`` out of ``n`` (scipy.stats), elementwise."""
    low = np.empty(len(successes))
    high = np.empty(len(successes))
    for i, k in enumerate(np.asarray(successes, dtype=int)):
        interval = stats.binomtest(int(k), n).proportion_ci(confidence, method="wilson")
        low[i], high[i] = interval.low, interval.high
    return low, high


def _mean_se(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = values.shape[1]
    mean = values.mean(axis=1)
    se = values.std(axis=1, ddof=1) / np.sqrt(n) if n > 1 else np.full_like(mean, np.nan)
    return mean, se


def check_truth(machine: Machine, truth: Machine) -> None:
    """The truth machine must have the same states, events and algorithms, and reliabilities."""
    if not truth.has_reliabilities:
        raise MachineError(
            f"{truth.name}: J* needs a reliability for every algorithm (and context value); "
            f"missing at {truth.missing_reliabilities_listed()}: give --truth a machine file "
            f"with a table (e.g. grab-strut-drake-table for grab-strut-drake)"
        )
    if truth.states != machine.states:
        raise MachineError(
            f"the truth machine {truth.name!r} has states {list(truth.states)}, the machine "
            f"{machine.name!r} {list(machine.states)}: they must be the same"
        )
    mine = [(e.id, tuple(a.name for a in e.algorithms), e.context) for e in machine.events]
    theirs = [(e.id, tuple(a.name for a in e.algorithms), e.context) for e in truth.events]
    if mine != theirs or truth.grammar != machine.grammar:
        raise MachineError(
            f"the truth machine {truth.name!r} must have the same events, algorithms, contexts "
            f"and grammar as {machine.name!r}"
        )


def truth_tables(truth: Machine, hierarchy: Hierarchy) -> np.ndarray:
    """``[state, event, context value, slot]`` true reliabilities."""
    return np.stack(
        [hierarchy.truth(conditional_reliabilities(truth, s)) for s in range(len(truth.states))]
    )


def compare(
    machine: Machine,
    settings: CompareSettings,
    truth: Machine | None = None,
    environment: Callable | None = None,
    *,
    workers: int = 1,
    backend: Backend | None = None,
    progress: Callable[[int], None] | None = None,
) -> CompareResult:
    """Run every scheme of ``settings`` (table environment from ``truth`` when ``environment`` is
    None, else the environment factory, e.g. Drake's, its runs on ``backend``: default
    ``workers`` local processes) and record the three measures."""
    truth = machine if truth is None else truth
    check_truth(machine, truth)
    for _, state in settings.schedule.changes:
        machine.state_index(state)
    states = settings.states()
    optimum = {s: optimal_design(truth, s) for s in sorted(set(states.tolist()))}
    curves = []
    for index, spec in enumerate(settings.schemes):
        start = time.perf_counter()
        if environment is None:
            within, gap, final = _table_scheme(machine, truth, settings, index, progress)
        else:
            within, gap, final = _episode_scheme(
                machine,
                truth,
                settings,
                index,
                environment,
                backend or default_backend(workers),
                progress,
            )
        curves.append(SchemeCurves(spec, within, gap, time.perf_counter() - start, final))
    return CompareResult(machine, truth, settings, environment_name(environment), optimum, curves)


def _chunks(runs: int) -> list[int]:
    chunks = -(-runs // CHUNK_RUNS)
    return [len(part) for part in np.array_split(np.arange(runs), chunks)]


def make_learner(
    machine: Machine, runs: int, settings: CompareSettings, scheme_index: int
) -> Learner:
    entry = settings.competitors[scheme_index]
    return settings.learner(machine, runs, entry.scheme, entry.keying)


def optimum_costs(truth: Machine, states: np.ndarray) -> np.ndarray:
    """J* of the state at each iteration."""
    values = {s: optimal_design(truth, s).objective for s in set(states.tolist())}
    return np.array([values[s] for s in states])


def measure(
    learner: Learner,
    table: np.ndarray,
    state: int,
    tasks: np.ndarray,
    slots: np.ndarray,
    j_star: float,
    tolerance: float,
) -> tuple[np.ndarray, np.ndarray]:
    """After an iteration in ``state``: per run, whether the recommended design is within
    ``tolerance`` of ``j_star``, and the executed design's true J minus ``j_star``."""
    h = learner.hierarchy
    gap = h.true_cost(table[state], tasks, slots)[1] - j_star
    recommended = learner.recommended(learner.state_set(state))
    within = h.true_cost(table[state], *recommended)[1] <= j_star + tolerance
    return within, gap


def recommended_labels(learner: Learner, state: int) -> tuple[str, ...]:
    """The paper-style label of the design each run recommends in ``state`` now."""
    machine, h = learner.machine, learner.hierarchy
    tasks, slots = learner.recommended(learner.state_set(state))
    labels = []
    for run, index in enumerate(tasks):
        task = h.tasks[int(index)]
        names = [
            machine.event(event).algorithms[int(slots[position, run])].name
            for position, event in enumerate(task.events)
        ]
        labels.append(design_label(machine, task, names))
    return tuple(labels)


def _table_scheme(
    machine: Machine,
    truth: Machine,
    settings: CompareSettings,
    scheme_index: int,
    progress: Callable[[int], None] | None,
) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    states = settings.states()
    j_star = optimum_costs(truth, states)
    sizes = _chunks(settings.runs)
    seeds = spawn_seeds(settings.seed, len(sizes))
    within_parts, gap_parts, final = [], [], []
    for size, seed in zip(sizes, seeds, strict=True):
        environment_seed, *scheme_seeds = spawn_seeds(seed, 1 + len(settings.schemes))
        environment_rng = generator(environment_seed)
        rng = generator(scheme_seeds[scheme_index])
        learner = make_learner(machine, size, settings, scheme_index)
        h = learner.hierarchy
        table = truth_tables(truth, h)
        within = np.zeros((settings.iterations, size), dtype=bool)
        gap = np.zeros((settings.iterations, size))
        with threadpool_limits(limits=1, user_api="blas"):
            for t in range(settings.iterations):
                state = int(states[t])
                uniforms = environment_rng.random((h.length, size))
                tasks, slots = learner.step_table(state, table[state], rng, uniforms)
                within[t], gap[t] = measure(
                    learner, table, state, tasks, slots, j_star[t], settings.tolerance
                )
                if progress is not None:
                    progress(1)
        within_parts.append(within)
        gap_parts.append(gap)
        final.extend(recommended_labels(learner, int(states[-1])))
    return np.concatenate(within_parts, axis=1), np.concatenate(gap_parts, axis=1), tuple(final)


def _episode_scheme(
    machine: Machine,
    truth: Machine,
    settings: CompareSettings,
    scheme_index: int,
    factory: Callable[[Machine], Environment],
    backend: Backend,
    progress: Callable[[int], None] | None,
) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """One scheme of a comparison against an environment (Drake): each run its own sequence of
    episodes from its own generator (the same for every scheme), one unit on ``backend``."""
    seeds = spawn_seeds(settings.seed, settings.runs)
    units = [
        (_episode_run, (machine, truth, settings, scheme_index, seeds[run], factory))
        for run in range(settings.runs)
    ]
    with tqdm(total=settings.iterations * len(units), disable=True) as bar:
        if progress is not None:
            bar.update = progress  # type: ignore[method-assign]
        records = run_units(
            backend, units, weights=[settings.iterations] * len(units), bar=bar, name="run"
        )
    within = np.stack([r["within"] for r in records], axis=1)
    gap = np.stack([r["gap"] for r in records], axis=1)
    return within, gap, tuple(str(r["final"]) for r in records)


def _episode_run(
    machine: Machine,
    truth: Machine,
    settings: CompareSettings,
    scheme_index: int,
    seed: np.random.SeedSequence,
    factory: Callable[[Machine], Environment],
) -> Record:
    """One run of :func:`_episode_scheme`, on this worker's environment (built once per
    process)."""
    environment = resource(factory, machine)
    rng = generator(seed)
    learner = make_learner(machine, 1, settings, scheme_index)
    table = truth_tables(truth, learner.hierarchy)
    states = settings.states()
    j_star = optimum_costs(truth, states)
    within = np.zeros(settings.iterations, dtype=bool)
    gap = np.zeros(settings.iterations)
    for t in range(settings.iterations):
        state = int(states[t])
        tasks, slots, _ = learner.step_environment(state, environment, [rng])
        within[t], gap[t] = (
            value[0]
            for value in measure(learner, table, state, tasks, slots, j_star[t], settings.tolerance)
        )
        tick(1)
    final = recommended_labels(learner, int(states[-1]))[0]
    return {"within": within, "gap": gap, "final": np.array(final)}


# -- outputs --------------------------------------------------------------------------------------

CSV_COLUMNS = (
    "iteration",
    "scheme",
    "state",
    "within",
    "within_low",
    "within_high",
    "gap",
    "gap_se",
    "regret",
    "regret_se",
)


def write_csv(result: CompareResult, path: Path) -> None:
    """``compare.csv``: one row per (iteration, scheme), :data:`CSV_COLUMNS`."""
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_COLUMNS)
        for row in result.rows():
            writer.writerow(
                [row[c] if isinstance(row[c], int | str) else f"{row[c]:.6g}" for c in CSV_COLUMNS]
            )


def table_at(result: CompareResult, iterations: Sequence[int]) -> list[dict]:
    """The rows at the chosen iterations, scheme by scheme."""
    wanted = set(iterations)
    return [row for row in result.rows() if row["iteration"] in wanted]


def format_table(result: CompareResult, iterations: Sequence[int]) -> str:
    """A plain-text table of the three measures at ``iterations``."""
    tolerance = result.settings.tolerance
    within = f"within {tolerance} of J*"
    header = (
        f"{'iteration':>9}  {'state':<12} {'scheme':<28} {within:>22}"
        f"  {'E[J]-J*':>14}  {'regret':>14}"
    )
    lines = [header]
    for row in sorted(table_at(result, iterations), key=lambda r: (r["iteration"], 0)):
        interval = f"{row['within']:.3f} [{row['within_low']:.2f}, {row['within_high']:.2f}]"
        gap = f"{row['gap']:.4f} ±{row['gap_se']:.4f}"
        regret = f"{row['regret']:.1f} ±{row['regret_se']:.1f}"
        lines.append(
            f"{row['iteration']:>9}  {row['state']:<12} {row['scheme']:<28} {interval:>22}"
            f"  {gap:>14}  {regret:>14}"
        )
    return "\n".join(lines)


def plot(result: CompareResult):
    """``compare.png``: the three measures against iterations, one line per scheme (95% bands)."""
    import matplotlib.pyplot as plt

    rows = result.rows()
    figure, axes = plt.subplots(1, 3, figsize=(15, 4.2), sharex=True)
    switches = [first - 1 for first, _ in result.settings.schedule.changes[1:]]
    for curves in result.curves:
        mine = [r for r in rows if r["scheme"] == curves.scheme]
        t = np.array([r["iteration"] for r in mine])
        for ax, key, low, high in (
            (axes[0], "within", "within_low", "within_high"),
            (axes[1], "gap", None, None),
            (axes[2], "regret", None, None),
        ):
            y = np.array([r[key] for r in mine])
            (line,) = ax.plot(t, y, lw=1.3, label=curves.scheme)
            if low is None:
                se = np.nan_to_num(np.array([r[key + "_se"] for r in mine]))
                lo, hi = y - 1.96 * se, y + 1.96 * se
            else:
                lo = np.array([r[low] for r in mine])
                hi = np.array([r[high] for r in mine])
            ax.fill_between(t, lo, hi, color=line.get_color(), alpha=0.15, lw=0)
    titles = (
        f"runs whose recommended design is within {result.settings.tolerance} of J*",
        "expected J of the policy minus J*",
        "cumulative regret in J",
    )
    for ax, title in zip(axes, titles, strict=True):
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("iterations")
        ax.grid(alpha=0.3)
        for switch in switches:
            ax.axvline(switch, color="0.5", ls="--", lw=0.8)
    axes[0].set_ylim(0.0, 1.02)
    axes[0].legend(fontsize=7, loc="best")
    figure.suptitle(
        f"{result.machine.name} ({result.environment}): {result.settings.runs} runs per scheme, "
        f"Coordination keyed by {result.settings.coordination}"
        + (", state observed" if result.settings.observed else ""),
        fontsize=10,
    )
    figure.tight_layout()
    return figure

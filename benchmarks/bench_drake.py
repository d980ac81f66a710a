"""Benchmark of the Drake Grab-Strut environment, measured side by side in one run.

Prints the wall time of every primitive (e0, e3 M0/M1, e4, e1 PD/PI, e2 MSD1..MSD4, e5) and of a
full task episode (all six events, with contact), the real-time factor (simulated time / wall
time, the simulated time being the station's ``MoveResult.simulated_time`` and
``GraspResult.simulated_time``), the learning rate in episodes per second of ``run_experiment``
against ``systems.grab_strut.environment.DrakeEnvironment`` with 1 and 2 workers, and the time a
Drake-in-the-loop learning run of 8 runs x 400 iterations would take on 2 workers.

Targets: a full episode at least 50x faster than real time on one core; Drake-in-the-loop
learning at least 11 episodes per second per worker; 8 x 400 on 2 cores in at most 15 minutes. The
projection uses the measured 2-worker rate; ``--full`` runs 8 x 400 itself.

The machine's cores may be shared with other jobs: the load average is printed, and the 1- and
2-worker learning rates are measured alternately (best of each) so that both see the same load.
Every one-core figure is given twice, from the wall time and from the process's CPU time (what one
core spent on it, which waiting for a shared core does not inflate); the targets are judged on
both.

``--against REV`` then measures the full episode of git revision ``REV``'s code beside this
worktree's: each code's own copy of this script runs in a child process (the revision's tree
extracted by ``git archive``), the two alternating ``--repeats`` times, and the best CPU time per
episode of each is printed with their ratio. A core's speed differs from machine to machine and
day to day; the ratio, measured under the same load, says whether the code kept its speed.

Run: ``python3 benchmarks/bench_drake.py`` (about 1-2 minutes; ``--full`` adds the 8 x 400 run;
``--against REV`` about 40 s more per repeat).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path

import numpy as np
from revisions import extract

from im_drake.design import design_label
from im_drake.experiment import ExperimentSettings, run_experiment
from im_drake.machine_file import load_machine
from systems.grab_strut.environment import DrakeEnvironment
from systems.grab_strut.planner import PlanResult
from systems.grab_strut.primitive_specs import LIGHTS_ON, SPEC_OF
from systems.grab_strut.primitives import PrimitiveCase
from systems.grab_strut.replay import resolve_design
from systems.grab_strut.scenario import GrabStrutScenario
from systems.grab_strut.scene import StrutPose
from systems.grab_strut.station import GrabStrutStation
from systems.grab_strut.station_parameters import (
    GraspParameters,
    GraspResult,
    MoveParameters,
    MoveResult,
    WorldState,
)

MACHINE = load_machine()
PRIMITIVE_CASES = (
    ("e0", "rough-prior"),
    ("e3", "M0"),
    ("e3", "M1"),
    ("e4", "Paul"),
    ("e1", "PD"),
    ("e1", "PI"),
    ("e2", "MSD1"),
    ("e2", "MSD2"),
    ("e2", "MSD3"),
    ("e2", "MSD4"),
    ("e5", "PI"),
)
EPISODE_DESIGN = {"e3": "M0", "e1": "PI", "e2": "MSD4"}
"""The full task timed: the lights-on design e3(M0) e4 e1(PI) e2(MSD4) e4 e1(PI)."""
EPISODE_TASK, EPISODE_ALGORITHMS = resolve_design(MACHINE, EPISODE_DESIGN)
LEARNING_RUNS, LEARNING_ITERATIONS = 4, 10
FULL_RUNS, FULL_ITERATIONS = 8, 400
RTF_TARGET = 50.0
"""A full episode at least this many times faster than real time, on one core."""
RATE_TARGET = 11.0
"""Drake-in-the-loop learning: at least this many episodes per second per worker."""
FULL_TARGET_SECONDS = 15 * 60.0
"""8 x 400 Drake-in-the-loop learning on 2 cores within this wall time (s)."""


DEFAULT_MOVE, DEFAULT_GRASP = MoveParameters(), GraspParameters()
"""The station's defaults (frozen)."""


class TimedStation(GrabStrutStation):
    """The station, adding up in ``simulated`` the simulated time (s) of its moves and grasps."""

    def __init__(self, scenario: GrabStrutScenario) -> None:
        super().__init__(scenario)
        self.simulated = 0.0

    def move(
        self,
        state: WorldState,
        plan: PlanResult,
        tracker: str,
        parameters: MoveParameters = DEFAULT_MOVE,
    ) -> MoveResult:
        result = super().move(state, plan, tracker, parameters)
        self.simulated += result.simulated_time
        return result

    def grasp(
        self,
        state: WorldState,
        strut_estimate: StrutPose,
        algorithm: str,
        parameters: GraspParameters = DEFAULT_GRASP,
    ) -> GraspResult:
        result = super().grasp(state, strut_estimate, algorithm, parameters)
        self.simulated += result.simulated_time
        return result


@dataclass
class Timing:
    """Wall and CPU times (s) of repeated executions and the simulated time (s) they added up to."""

    walls: list[float]
    cpus: list[float]
    simulated: float

    @property
    def mean(self) -> float:
        return statistics.fmean(self.walls)

    @property
    def cpu_mean(self) -> float:
        return statistics.fmean(self.cpus)

    @property
    def real_time_factor(self) -> float:
        """Simulated time / wall time (nan when nothing was simulated)."""
        return self.simulated / sum(self.walls) if self.simulated > 0 else float("nan")

    @property
    def cpu_real_time_factor(self) -> float:
        """Simulated time / CPU time (nan when nothing was simulated)."""
        return self.simulated / sum(self.cpus) if self.simulated > 0 else float("nan")


def make_environment() -> tuple[DrakeEnvironment, TimedStation]:
    scenario = GrabStrutScenario()
    station = TimedStation(scenario)
    return DrakeEnvironment(MACHINE, scenario, station), station


def setup_of(event: str, algorithm: str) -> tuple[tuple[str, str], ...]:
    """What runs before the timed primitive (untimed): its trial's set-up, a grasp after M1."""
    pose_source = "M1" if SPEC_OF[event].condition is not None else ""
    return PrimitiveCase(event, algorithm, LIGHTS_ON, pose_source).setup()


def time_primitive(
    environment: DrakeEnvironment, station: TimedStation, event: str, algorithm: str, trials: int
) -> Timing:
    """Wall time of ``trials`` executions of one primitive, each in a fresh episode (seed i)."""
    walls, cpus, simulated = [], [], 0.0
    for seed in range(trials):
        context = environment.start_episode(LIGHTS_ON, EPISODE_TASK, np.random.default_rng(seed))
        for setup_event, setup_algorithm in setup_of(event, algorithm):
            environment.execute(LIGHTS_ON, setup_event, setup_algorithm, context)
        before = station.simulated
        started, cpu_started = time.perf_counter(), time.process_time()
        environment.execute(LIGHTS_ON, event, algorithm, context)
        walls.append(time.perf_counter() - started)
        cpus.append(time.process_time() - cpu_started)
        simulated += station.simulated - before
    return Timing(walls, cpus, simulated)


def time_episodes(environment: DrakeEnvironment, station: TimedStation, episodes: int) -> Timing:
    """Wall time of ``episodes`` full tasks of ``EPISODE_DESIGN``, episode set-up included."""
    task = EPISODE_TASK
    walls, cpus, simulated = [], [], 0.0
    for seed in range(episodes):
        before = station.simulated
        started, cpu_started = time.perf_counter(), time.process_time()
        context = environment.start_episode(LIGHTS_ON, task, np.random.default_rng(seed))
        for event, algorithm in zip(task.events, EPISODE_ALGORITHMS, strict=True):
            environment.execute(LIGHTS_ON, event, algorithm, context)
        walls.append(time.perf_counter() - started)
        cpus.append(time.process_time() - cpu_started)
        simulated += station.simulated - before
    return Timing(walls, cpus, simulated)


def learning_settings(runs: int, iterations: int) -> ExperimentSettings:
    """The paper's protocol: lights on, then off after half the iterations."""
    return ExperimentSettings.paper(runs, iterations, seed=1)


def learning_seconds(runs: int, iterations: int, workers: int, progress: bool = False) -> float:
    """Wall time (s) of ``run_experiment`` against the Drake environment (worker start-up and
    each worker's station build included)."""
    return learning_times(runs, iterations, workers, progress)[0]


def learning_times(
    runs: int, iterations: int, workers: int, progress: bool = False
) -> tuple[float, float]:
    """(wall, CPU) time (s) of ``run_experiment`` against the Drake environment; the CPU time is
    this process's, the whole work's with one worker (which runs in this process)."""
    cpu_started = time.process_time()
    result = run_experiment(
        MACHINE,
        learning_settings(runs, iterations),
        DrakeEnvironment,
        workers=workers,
        progress=progress,
    )
    return result.learning_seconds, time.process_time() - cpu_started


def best_of_alternating(measures: dict[int, Callable[[], float]], repeats: int) -> dict[int, float]:
    """Best of ``repeats`` of each measure, run alternately so that all see the same load."""
    best = {key: float("inf") for key in measures}
    for _ in range(repeats):
        for key, measure in measures.items():
            best[key] = min(best[key], measure())
    return best


def verdict(met: bool) -> str:
    return "met" if met else "MISSED"


FULL_EPISODE_LINE = re.compile(
    r"wall (\d+) ms mean, (\d+) ms min, CPU (\d+) ms mean; simulated ([0-9.]+) s"
)
"""The full-episode line every revision of this script prints (its figures in ms, ms, ms, s)."""


def full_episode_in_child(tree: Path, episodes: int) -> tuple[float, float]:
    """(CPU ms per full episode, simulated s per episode) by the copy of this script in ``tree``,
    run in a child process importing ``tree``'s code (one trial per primitive)."""
    command = [sys.executable, str(tree / "benchmarks" / "bench_drake.py")]
    command += ["--trials", "1", "--episodes", str(episodes)]
    environment = {**os.environ, "PYTHONPATH": str(tree)}
    output = subprocess.run(
        command, env=environment, cwd=tree, capture_output=True, text=True, check=True
    ).stdout
    match = FULL_EPISODE_LINE.search(output)
    if match is None:
        raise RuntimeError(f"no full-episode line in the output of {tree}'s bench_drake.py")
    return float(match.group(3)), float(match.group(4))


def compare_with(revision: str, episodes: int, repeats: int) -> None:
    """The full episode of ``revision``'s code beside this worktree's, alternating, best of
    ``repeats`` each."""
    here = Path(__file__).resolve().parent.parent
    with tempfile.TemporaryDirectory() as scratch:
        before_tree = extract(revision, Path(scratch))
        best = {revision: math.inf, "this worktree": math.inf}
        simulated = {}
        for _ in range(repeats):
            for name, tree in ((revision, before_tree), ("this worktree", here)):
                cpu, simulated[name] = full_episode_in_child(tree, episodes)
                best[name] = min(best[name], cpu)
    print(
        f"\nfull episode, {revision} beside this worktree ({episodes} episodes a measurement, "
        f"best of {repeats}, alternating; load average {os.getloadavg()[0]:.2f} at the end):"
    )
    for name, cpu in best.items():
        factor = 1e3 * simulated[name] / cpu
        print(f"  {name:<16s} CPU {cpu:4.0f} ms per episode, real-time factor {factor:5.1f}x")
    ratio = best[revision] / best["this worktree"]
    print(f"  speed of this worktree relative to {revision}: {ratio:.2f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--full", action="store_true", help=f"also run {FULL_RUNS} x {FULL_ITERATIONS} (2 workers)"
    )
    parser.add_argument("--trials", type=int, default=8, help="episodes per primitive (8)")
    parser.add_argument("--episodes", type=int, default=20, help="full-task episodes (20)")
    parser.add_argument(
        "--against", metavar="REV", help="also time git revision REV's full episode beside this"
    )
    parser.add_argument(
        "--repeats", type=int, default=3, help="measurements per code with --against (3)"
    )
    arguments = parser.parse_args()

    load = os.getloadavg()[0]
    print(
        f"drake {version('drake')}, Python {platform.python_version()}, {os.cpu_count()} "
        f"cores, load average {load:.2f} at start (cores shared: numbers are noisy)"
    )
    environment, station = make_environment()
    time_episodes(environment, station, 1)  # warm-up: the simulators' first initialisations

    print(f"primitives, lights on, {arguments.trials} episodes each (one core):")
    print(
        f"  {'primitive':<16s} {'wall mean':>10s} {'wall min':>10s} {'cpu mean':>10s} "
        f"{'simulated':>10s} {'RTF wall':>9s} {'RTF cpu':>8s}"
    )
    for event, algorithm in PRIMITIVE_CASES:
        timing = time_primitive(environment, station, event, algorithm, arguments.trials)
        simulated = timing.simulated / arguments.trials
        rtf = (
            f"{timing.real_time_factor:8.1f}x {timing.cpu_real_time_factor:7.1f}x"
            if simulated > 0
            else "        -        -"
        )
        print(
            f"  {event + ' ' + algorithm:<16s} {1e3 * timing.mean:8.1f} ms "
            f"{1e3 * min(timing.walls):7.1f} ms {1e3 * timing.cpu_mean:7.1f} ms "
            f"{simulated:8.3f} s {rtf}"
        )

    episodes = time_episodes(environment, station, arguments.episodes)
    rtf, cpu_rtf = episodes.real_time_factor, episodes.cpu_real_time_factor
    label = design_label(MACHINE, EPISODE_TASK, EPISODE_ALGORITHMS)
    print(f"full episode {label} ({arguments.episodes} episodes, one core):")
    print(
        f"  wall {1e3 * episodes.mean:.0f} ms mean, {1e3 * min(episodes.walls):.0f} ms min, "
        f"CPU {1e3 * episodes.cpu_mean:.0f} ms mean; simulated "
        f"{episodes.simulated / arguments.episodes:.3f} s"
    )
    print(
        f"  real-time factor {rtf:.1f}x on the wall time, {cpu_rtf:.1f}x on the CPU time "
        f"(target >= {RTF_TARGET:.0f}x: wall {verdict(rtf >= RTF_TARGET)}, "
        f"CPU {verdict(cpu_rtf >= RTF_TARGET)})"
    )

    count = LEARNING_RUNS * LEARNING_ITERATIONS
    one_worker_cpu: list[float] = []

    def measure(workers: int) -> float:
        wall, cpu = learning_times(LEARNING_RUNS, LEARNING_ITERATIONS, workers)
        if workers == 1:
            one_worker_cpu.append(cpu)
        return wall

    seconds = best_of_alternating({w: lambda w=w: measure(w) for w in (1, 2)}, repeats=2)
    rates = {workers: count / value for workers, value in seconds.items()}
    print(
        f"learning, run_experiment vs DrakeEnvironment, {LEARNING_RUNS} runs x "
        f"{LEARNING_ITERATIONS} iterations = {count} episodes (best of 2, alternating):"
    )
    for workers, rate in rates.items():
        per_worker = rate / workers
        print(
            f"  {workers} worker{'s' if workers > 1 else ' '}: {seconds[workers]:6.2f} s, "
            f"{rate:5.2f} episodes/s ({1e3 / rate:.0f} ms per episode), {per_worker:5.2f} per "
            f"worker (target >= {RATE_TARGET:.0f}: {verdict(per_worker >= RATE_TARGET)})"
        )
    cpu_rate = count / min(one_worker_cpu)
    print(
        f"  1 worker on its CPU time: {cpu_rate:5.2f} episodes/s ({1e3 / cpu_rate:.0f} ms per "
        f"episode; target >= {RATE_TARGET:.0f}: {verdict(cpu_rate >= RATE_TARGET)})"
    )
    print(f"  speed-up with 2 workers: {rates[2] / rates[1]:.2f}x")
    full_episodes = FULL_RUNS * FULL_ITERATIONS
    projected = full_episodes / rates[2]
    print(
        f"  projected {FULL_RUNS} x {FULL_ITERATIONS} = {full_episodes} episodes on 2 workers: "
        f"{projected / 60:.1f} min (target <= {FULL_TARGET_SECONDS / 60:.0f} min: "
        f"{verdict(projected <= FULL_TARGET_SECONDS)})"
    )
    if arguments.full:
        measured = learning_seconds(FULL_RUNS, FULL_ITERATIONS, workers=2, progress=True)
        print(
            f"  measured {FULL_RUNS} x {FULL_ITERATIONS} on 2 workers: {measured / 60:.1f} min, "
            f"{full_episodes / measured:.2f} episodes/s (target <= "
            f"{FULL_TARGET_SECONDS / 60:.0f} min: {verdict(measured <= FULL_TARGET_SECONDS)})"
        )
    if arguments.against is not None:
        compare_with(arguments.against, arguments.episodes, arguments.repeats)


if __name__ == "__main__":
    main()

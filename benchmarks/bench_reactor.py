"""Benchmark of the reactor environment: one episode of each design's costliest variant, on one
core, side by side in one run.

For every task of ``reactor-drake`` the design with its costliest algorithms (the unscented
filter; MPC, or the relay and a tuned PI) runs ``--episodes`` episodes through
:class:`systems.reactor.environment.ReactorEnvironment`, after one warm-up episode (which builds
the station and compiles the MPC's QP). Printed per design: episodes per second from the wall
time and from the process's CPU time (what one core spent, which waiting for a shared core does
not inflate), and the slowest design's figure beside the target.

``--against REV`` measures the code of git revision ``REV`` beside this worktree's, design by
design, each in a child process of its own (the revision's tree extracted by ``git archive``),
and prints the ratio: the speed-up measured side by side under the same load.

On a shared machine a core's speed changes from second to second with the other processes (a
busy sibling hyperthread, the cache), so every figure is the best of ``--repeats`` measurements,
the two codes' repeats alternating.

Target: the slowest design at >= 20 episodes per second on one core (CPU time).

``--analyze N`` times instead ``im-drake analyze --machine reactor-drake --episodes N --workers
2`` (the report's size is N = 200) in a child process: its wall time and the CPU time of it and
its workers, against the target of 10 minutes (wall) on 2 cores.

Run: ``python3 benchmarks/bench_reactor.py`` (about a minute; twice that with ``--against``;
``--analyze 200`` takes several minutes).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
from revisions import extract

from im_drake.machine_file import load_machine
from systems.reactor.environment import ReactorEnvironment
from systems.reactor.primitive_specs import CLEAN

TARGET = 20.0
"""Episodes per second of the slowest design, one core."""
DESIGNS = {
    "sense(RTD) estimate(UKF) regulate(MPC)": (
        ("sense", "RTD"),
        ("estimate", "UKF"),
        ("regulate", "MPC"),
    ),
    "sense-both estimate(UKF) regulate(MPC)": (
        ("sense-both", "TC+RTD"),
        ("estimate", "UKF"),
        ("regulate", "MPC"),
    ),
    "sense-both estimate(UKF) tune regulate-tuned(PI-ZN)": (
        ("sense-both", "TC+RTD"),
        ("estimate", "UKF"),
        ("tune", "relay"),
        ("regulate-tuned", "PI-ZN"),
    ),
    "sense(TC) estimate(KF) regulate(LQR)": (
        ("sense", "TC"),
        ("estimate", "KF"),
        ("regulate", "LQR"),
    ),
}


def episodes_per_second(
    environment: ReactorEnvironment, design: tuple[tuple[str, str], ...], episodes: int
) -> tuple[float, float]:
    """(wall, CPU) episodes per second of ``design`` over ``episodes`` seeded episodes."""

    def episode(seed: int) -> None:
        context = environment.start_episode(CLEAN, None, np.random.default_rng(seed))
        for event, algorithm in design:  # a failure, even a fault, is an episode's outcome
            environment.execute(CLEAN, event, algorithm, context)

    episode(-1 % 2**32)  # warm-up: the station is built, the QP compiled
    wall, cpu = time.perf_counter(), time.process_time()
    for seed in range(episodes):
        episode(seed)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return episodes / wall, episodes / cpu


def measure(label: str, episodes: int) -> tuple[float, float]:
    """(wall, CPU) episodes per second of the design ``label`` with the code this process
    imports."""
    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
    environment = ReactorEnvironment(load_machine("reactor-drake"))
    return episodes_per_second(environment, DESIGNS[label], episodes)


def measure_in_child(tree: Path, label: str, episodes: int) -> tuple[float, float]:
    """:func:`measure` in a child process importing the code of ``tree``."""
    environment = {**os.environ, "PYTHONPATH": str(tree)}
    command = [sys.executable, __file__, "--child", label, "--episodes", str(episodes)]
    output = subprocess.run(command, env=environment, capture_output=True, text=True, check=True)
    wall, cpu = json.loads(output.stdout.splitlines()[-1])
    return wall, cpu


def verdict(rates: dict[str, float]) -> str:
    slowest = min(rates, key=rates.get)
    met = "meets" if rates[slowest] >= TARGET else "MISSES"
    return (
        f"slowest design: {slowest}: {rates[slowest]:.1f} episodes/s on one core (CPU time); "
        f"target >= {TARGET:.0f}: {met}"
    )


ANALYZE_TARGET_SECONDS = 600.0
"""``analyze`` for the reactor at the report's size: within 10 minutes on 2 cores (wall)."""


def time_analyze(episodes: int) -> None:
    """Run and time ``analyze --machine reactor-drake`` at ``episodes`` per case on 2 workers."""
    import resource
    import time

    with tempfile.TemporaryDirectory() as out:
        options = ["--episodes", str(episodes), "--workers", "2", "--no-progress", "--out", out]
        command = [sys.executable, "-m", "im_drake.cli", "analyze", "--machine", "reactor-drake"]
        command += options
        print(f"$ python3 {' '.join(command[1:-1])} OUT")
        print(f"load average {os.getloadavg()[0]:.2f} at the start")
        start = time.perf_counter()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - start
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = usage.ru_utime + usage.ru_stime
    met = "met" if wall <= ANALYZE_TARGET_SECONDS else "MISSED"
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    print(f"wall {wall / 60:.1f} min, CPU {cpu / 60:.1f} min (the command and its workers)")
    print(f"analyze at {episodes} episodes per case: {wall:.0f} s wall; target <= 600 s: {met}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=40, help="episodes per design")
    parser.add_argument(
        "--against", metavar="REV", help="measure git revision REV's code beside this one's"
    )
    parser.add_argument(
        "--repeats", type=int, default=3, help="measurements per figure, the best kept"
    )
    parser.add_argument(
        "--analyze", type=int, metavar="N", help="time analyze at N episodes per case instead"
    )
    parser.add_argument("--child", metavar="DESIGN", help=argparse.SUPPRESS)
    arguments = parser.parse_args()
    if arguments.analyze is not None:
        time_analyze(arguments.analyze)
        return
    if arguments.child is not None:
        print(json.dumps(measure(arguments.child, arguments.episodes)))
        return
    episodes, repeats = arguments.episodes, arguments.repeats
    print(
        f"load average {os.getloadavg()[0]:.2f}; {episodes} episodes per design, "
        f"the best of {repeats} measurements"
    )
    if arguments.against is None:
        print(f"{'design':<55}{'wall ep/s':>10}{'CPU ep/s':>10}")
        rates = {}
        for label in DESIGNS:
            runs = [measure(label, episodes) for _ in range(repeats)]
            wall, cpu = max(run[0] for run in runs), max(run[1] for run in runs)
            rates[label] = cpu
            print(f"{label:<55}{wall:>10.1f}{cpu:>10.1f}")
        print(f"\n{verdict(rates)}")
        return
    here = Path(__file__).resolve().parent.parent
    with tempfile.TemporaryDirectory() as scratch:
        before_tree = extract(arguments.against, Path(scratch))
        print(f"CPU episodes/s, {arguments.against} (before) and this worktree (after)")
        print(f"{'design':<55}{'before':>8}{'after':>8}{'ratio':>7}{'wall after':>12}")
        rates = {}
        for label in DESIGNS:
            before, after, wall = 0.0, 0.0, 0.0
            for _ in range(repeats):
                before = max(before, measure_in_child(before_tree, label, episodes)[1])
                run = measure_in_child(here, label, episodes)
                wall, after = max(wall, run[0]), max(after, run[1])
            rates[label] = after
            print(f"{label:<55}{before:>8.1f}{after:>8.1f}{after / before:>7.2f}{wall:>12.1f}")
    print(f"load average {os.getloadavg()[0]:.2f} at the end\n\n{verdict(rates)}")


if __name__ == "__main__":
    main()

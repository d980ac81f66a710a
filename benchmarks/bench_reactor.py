"""Benchmark of the reactor environment: one episode of each design's costliest variant, on one
core, side by side in one run.

For every task of ``reactor-drake`` the design with its costliest algorithms (the unscented
filter; MPC, or the relay and a tuned PI) runs ``--episodes`` episodes through
:class:`systems.reactor.environment.ReactorEnvironment` in this process, after one warm-up
episode (which builds the station and compiles the MPC's QP). Printed per design: episodes per
second from the wall time and from the process's CPU time (what one core spent, which waiting for
a shared core does not inflate), and the slowest design's figure beside the target.

Target: the slowest design at >= 20 episodes per second on one core (CPU time).

Run: ``python3 benchmarks/bench_reactor.py`` (about a minute).
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

import numpy as np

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=40, help="episodes per design")
    arguments = parser.parse_args()
    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
    environment = ReactorEnvironment(load_machine("reactor-drake"))
    print(f"load average {os.getloadavg()[0]:.2f}; {arguments.episodes} episodes per design")
    print(f"{'design':<55}{'wall ep/s':>10}{'CPU ep/s':>10}")
    rates = {}
    for label, design in DESIGNS.items():
        wall, cpu = episodes_per_second(environment, design, arguments.episodes)
        rates[label] = cpu
        print(f"{label:<55}{wall:>10.1f}{cpu:>10.1f}")
    slowest = min(rates, key=rates.get)
    verdict = "meets" if rates[slowest] >= TARGET else "MISSES"
    print(
        f"\nslowest design: {slowest}: {rates[slowest]:.1f} episodes/s on one core (CPU time); "
        f"target >= {TARGET:.0f}: {verdict}"
    )


if __name__ == "__main__":
    main()

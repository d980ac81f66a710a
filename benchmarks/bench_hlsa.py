"""Benchmark of the HLSA on the paper's experiment, measured side by side in one process.

Targets: the paper's experiment (50 runs x 800 iterations) in at most 0.1 s of learning
time and at least 200x faster than the per-step engine (the same algorithm one run and one event
at a time); 10,000 runs x 800 iterations in at most 5 s.

The learner runs Fu's table iteration as its compiled fast path when numba is installed (the
``fast`` extra); its numpy iteration, the path without numba, is measured beside it on the same
loop.

Two plain loops are measured, both one run at a time and one iteration at a time:
- "per-step engine": the library's own learner stepped with one run and one environment call per
  event (the path every simulated environment, such as Drake, takes);
- "scalar reference": ``tests/reference.py``, the same algorithm in scalar Python over dicts.

Run: ``python3 benchmarks/bench_hlsa.py`` (``--quick`` for a short smoke run).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from im_drake.accelerated import numba
from im_drake.design import conditional_reliabilities
from im_drake.environment import TableEnvironment
from im_drake.experiment import ExperimentSettings, run_experiment
from im_drake.learner import Learner
from im_drake.machine_file import load_machine
from im_drake.schemes import Fu

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the tests' scalar reference
from tests.reference import ReferenceHLSA  # noqa: E402

MACHINE = load_machine()


def paper_settings(runs: int, iterations: int = 800) -> ExperimentSettings:
    return ExperimentSettings.paper(runs, iterations, seed=1)


def vectorised(runs: int, repeats: int, workers: int = 1) -> float:
    """Best learning time of ``repeats`` runs of the experiment."""
    return min(
        run_experiment(MACHINE, paper_settings(runs), workers=workers).learning_seconds
        for _ in range(repeats)
    )


def iteration_loop(runs: int, compiled: bool, repeats: int) -> float:
    """Best time of ``repeats`` bare 800-iteration loops of ``Learner.step_table`` with Fu's
    scheme (no recording), compiled or on the numpy iteration."""
    settings = paper_settings(runs)
    states = settings.schedule.states(settings.iterations)
    best = float("inf")
    for _ in range(repeats):
        learner = Learner(
            MACHINE, runs, scheme=Fu(), forgetting=settings.forgetting, compiled=compiled
        )
        truth = np.stack(
            [learner.hierarchy.truth(conditional_reliabilities(MACHINE, s)) for s in range(2)]
        )
        rng = np.random.default_rng(1)
        start = time.perf_counter()
        for state in states:
            learner.step_table(int(state), truth[state], rng)
        best = min(best, time.perf_counter() - start)
    return best


def first_call_in_a_new_process() -> float:
    """Learning time of a fresh process's first 50 x 800 (loads the compiled kernel)."""
    code = (
        "from benchmarks.bench_hlsa import MACHINE, paper_settings;"
        "from im_drake.experiment import run_experiment;"
        "print(run_experiment(MACHINE, paper_settings(50)).learning_seconds)"
    )
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    output = subprocess.run(
        [sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=True
    )
    return float(output.stdout.split()[-1])


def per_step_engine(runs: int) -> float:
    return run_experiment(MACHINE, paper_settings(runs), TableEnvironment).learning_seconds


def scalar_reference(runs: int) -> float:
    settings = paper_settings(runs)
    start = time.perf_counter()
    for run in range(runs):
        machine = ReferenceHLSA(MACHINE, settings, seed=run)
        for t in range(1, settings.iterations + 1):
            machine.step(settings.schedule.state_at(t))
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (smoke test)")
    arguments = parser.parse_args()
    paper_runs, large_runs, plain_runs = (50, 10_000, 50) if not arguments.quick else (50, 500, 5)

    kernel = "numba " + numba.__version__ if numba is not None else "none (numba not installed)"
    print(f"machine: {MACHINE.name}; {os.cpu_count()} cores; 800 iterations per run")
    print(f"compiled kernel: {kernel}; load average {os.getloadavg()[0]:.2f} at start")
    first = first_call_in_a_new_process()
    paper = vectorised(paper_runs, repeats=5)
    loop_compiled = iteration_loop(paper_runs, compiled=True, repeats=5)
    loop_numpy = iteration_loop(paper_runs, compiled=False, repeats=5)
    engine = per_step_engine(plain_runs) * paper_runs / plain_runs
    reference = scalar_reference(plain_runs) * paper_runs / plain_runs
    large_one = vectorised(large_runs, repeats=1, workers=1)
    large_two = vectorised(large_runs, repeats=1, workers=2)

    def row(label: str, seconds: float, target: str = "") -> None:
        print(f"  {label:<52s} {seconds:8.3f} s  {target}")

    print(f"paper experiment, {paper_runs} runs x 800:")
    row("vectorised (best of 5)", paper, f"target <= 0.1 s: {'met' if paper <= 0.1 else 'MISSED'}")
    row("same, first call in a new process", first)
    row("bare iteration loop, compiled kernel (best of 5)", loop_compiled)
    row("bare iteration loop, numpy iteration (best of 5)", loop_numpy)
    row(f"per-step engine, one run at a time ({plain_runs} runs)", engine)
    row(f"scalar reference, one run at a time ({plain_runs} runs)", reference)
    speed_up = engine / paper
    print(
        f"  speed-up over the per-step engine:   {speed_up:7.1f}x (target >= 200x: "
        f"{'met' if speed_up >= 200 else 'MISSED'})"
    )
    print(f"  speed-up over the scalar reference:  {reference / paper:7.1f}x")
    print(f"  compiled kernel over numpy iteration: {loop_numpy / loop_compiled:6.1f}x")
    print(f"large experiment, {large_runs} runs x 800:")
    row("vectorised, 1 worker", large_one)
    verdict = "met" if large_two <= 5 else "MISSED"
    row("vectorised, 2 workers", large_two, f"target <= 5 s: {verdict}")


if __name__ == "__main__":
    main()

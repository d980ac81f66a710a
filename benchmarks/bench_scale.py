"""Benchmark of the execution backend, measured side by side in one run.

Prints each figure beside its target:

- a Drake Monte Carlo (``e2 MSD4``, lights on, pose from M0: one episode of e3, e4, e1 and e2 per
  trial) of 400 episodes on 1 worker, on a pool of 2 and on a local Dask cluster of 2 workers
  (started before the clock, as a user's cluster would be; its start-up is printed apart):
  speed-up of 2 workers >= 1.8x on two idle cores, Dask's wall time within 10% of the pool's, and
  the same counts everywhere;
- table runs, 10,000 runs x 800 iterations of the paper's protocol, on the pool of 2 and on the
  local Dask cluster of 2: Dask within 15% of the pool, the same curves;
- a posterior scheme's table runs (``klucb``, 5,000 runs x 800 iterations on the Drake machine's
  table, state observed) on 1 worker, on the pool of 2 and on the local Dask cluster of 2, whose
  workers its nannies start as ``dask worker`` does (distributed's
  ``distributed.nanny.pre-spawn-environ``, ``MALLOC_TRIM_THRESHOLD_`` among it): speed-up of 2
  workers >= 1.8x, Dask's wall time within 10% of the pool's, the same curves;
- resume: ``im-drake learn --env drake`` (4 runs, 2 workers) killed with SIGKILL once half its
  runs are checkpointed, then started again: the resumed part takes <= 60% of an uninterrupted
  run's wall time and writes the same files.

The cores may be shared with other jobs: the load average is printed before and after.
Run: ``python3 benchmarks/bench_scale.py`` (about 10 minutes); ``--quick`` for a smaller run of
every measurement (about 2 minutes; its figures are not the targets' sizes).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import distributed
import numpy as np

from analysis.monte_carlo import monte_carlo
from im_drake.execution import Backend
from im_drake.experiment import ExperimentSettings, run_experiment
from im_drake.machine_file import load_machine
from systems.grab_strut.primitives import PrimitiveCase, PrimitiveTrials

ROOT = Path(__file__).resolve().parent.parent
CASE = PrimitiveCase("e2", "MSD4", 0, "M0")
SPEED_UP_TARGET = 1.8
DASK_MC_TOLERANCE = 0.10
DASK_TABLE_TOLERANCE = 0.15
RESUME_TARGET = 0.60


def verdict(met: bool) -> str:
    return "met" if met else "MISSED"


def load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} cores"


def timed(function):
    start = time.perf_counter()
    value = function()
    return time.perf_counter() - start, value


def bench_monte_carlo(episodes: int, scheduler: str) -> None:
    backends = {
        "1 worker": Backend(),
        "pool, 2 workers": Backend(workers=2),
        "Dask, 2 workers": Backend(scheduler=scheduler),
    }
    seconds, counts = {}, {}
    for name, backend in backends.items():
        seconds[name], result = timed(
            lambda backend=backend: monte_carlo(PrimitiveTrials, [CASE], episodes, backend=backend)
        )
        counts[name] = result[CASE]
    print(f"Monte Carlo, {CASE.event} {CASE.algorithm} pose from M0, {episodes} Drake episodes:")
    for name, value in seconds.items():
        p = counts[name]
        print(f"  {name:<16s} {value:7.1f} s  ({p.successes}/{p.trials}, faults {p.faults})")
    pool = seconds["1 worker"] / seconds["pool, 2 workers"]
    dask = seconds["1 worker"] / seconds["Dask, 2 workers"]
    ratio = seconds["Dask, 2 workers"] / seconds["pool, 2 workers"]
    print(
        f"  speed-up, 2 workers: pool {pool:.2f}x, Dask {dask:.2f}x (target >= "
        f"{SPEED_UP_TARGET}x: {verdict(min(pool, dask) >= SPEED_UP_TARGET)})"
    )
    print(
        f"  Dask / pool wall time: {ratio:.3f} (target <= {1 + DASK_MC_TOLERANCE:.2f}: "
        f"{verdict(ratio <= 1 + DASK_MC_TOLERANCE)})"
    )
    same = len({(p.successes, p.trials, p.faults, p.mean_error) for p in counts.values()}) == 1
    print(f"  same counts and mean error on all three: {same}")


def bench_table(runs: int, iterations: int, scheduler: str) -> None:
    machine = load_machine()
    settings = ExperimentSettings.paper(runs, iterations, seed=3)
    pool_s, pool = timed(lambda: run_experiment(machine, settings, backend=Backend(workers=2)))
    dask_s, dask = timed(
        lambda: run_experiment(machine, settings, backend=Backend(scheduler=scheduler))
    )
    ratio = dask_s / pool_s
    same = np.array_equal(pool.mean, dask.mean) and np.array_equal(pool.final, dask.final)
    print(f"table runs, {runs} x {iterations} (paper protocol):")
    print(f"  pool, 2 workers  {pool_s:7.1f} s\n  Dask, 2 workers  {dask_s:7.1f} s")
    print(
        f"  Dask / pool wall time: {ratio:.3f} (target <= {1 + DASK_TABLE_TOLERANCE:.2f}: "
        f"{verdict(ratio <= 1 + DASK_TABLE_TOLERANCE)}); same curves: {same}"
    )


def bench_posterior(runs: int, iterations: int, scheduler: str) -> None:
    machine = load_machine("grab-strut-drake-table")
    settings = ExperimentSettings(
        runs=runs, iterations=iterations, observed=True, scheme="klucb", seed=3
    )
    backends = {
        "1 worker": Backend(),
        "pool, 2 workers": Backend(workers=2),
        "Dask, 2 workers": Backend(scheduler=scheduler),
    }
    seconds, results = {}, {}
    for name, backend in backends.items():
        seconds[name], results[name] = timed(
            lambda backend=backend: run_experiment(machine, settings, backend=backend)
        )
    print(f"posterior scheme (klucb) table runs, {runs} x {iterations}, {machine.name}, observed:")
    for name, value in seconds.items():
        print(f"  {name:<16s} {value:7.1f} s")
    speed_up = seconds["1 worker"] / seconds["pool, 2 workers"]
    ratio = seconds["Dask, 2 workers"] / seconds["pool, 2 workers"]
    print(
        f"  speed-up, pool of 2: {speed_up:.2f}x (target >= {SPEED_UP_TARGET}x: "
        f"{verdict(speed_up >= SPEED_UP_TARGET)})"
    )
    print(
        f"  Dask / pool wall time: {ratio:.3f} (target <= {1 + DASK_MC_TOLERANCE:.2f}: "
        f"{verdict(ratio <= 1 + DASK_MC_TOLERANCE)})"
    )
    first = results["1 worker"]
    same = all(
        np.array_equal(first.mean, r.mean) and np.array_equal(first.final, r.final)
        for r in results.values()
    )
    print(f"  same curves on all three: {same}")


def learn(out: Path, runs: int, iterations: int) -> subprocess.Popen:
    command = [sys.executable, "-m", "im_drake.cli", "learn", "grab-strut-drake", "--env"]
    command += ["drake", "--runs", str(runs), "--iterations", str(iterations), "--observed"]
    command += ["--switch-at", str(iterations // 2), "--workers", "2", "--no-progress"]
    return subprocess.Popen(
        [*command, "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        start_new_session=True,
    )


def outputs(out: Path) -> dict[str, object]:
    summary = json.loads((out / "summary.json").read_text())
    summary.pop("learning_seconds")
    return {"curves.csv": (out / "curves.csv").read_bytes(), "summary.json": summary}


def bench_resume(runs: int, iterations: int) -> None:
    with tempfile.TemporaryDirectory() as scratch:
        whole, resumed = Path(scratch) / "whole", Path(scratch) / "resumed"
        start = time.perf_counter()
        process = learn(whole, runs, iterations)
        _, error = process.communicate()
        full = time.perf_counter() - start
        if process.returncode != 0:
            raise SystemExit(error.decode())
        start = time.perf_counter()
        process = learn(resumed, runs, iterations)
        while len(list((resumed / ".checkpoint").glob("unit-*.npz"))) < runs // 2:
            if process.poll() is not None:
                raise SystemExit("the run ended before it could be killed")
            time.sleep(0.05)
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
        killed = time.perf_counter() - start
        start = time.perf_counter()
        process = learn(resumed, runs, iterations)
        _, error = process.communicate()
        resume = time.perf_counter() - start
        if process.returncode != 0:
            raise SystemExit(error.decode())
        same = outputs(whole) == outputs(resumed)
    ratio = resume / full
    print(f"resume, learn --env drake, {runs} runs x {iterations} iterations, 2 workers:")
    print(f"  uninterrupted      {full:7.1f} s")
    print(f"  killed at 50%      {killed:7.1f} s (SIGKILL once {runs // 2} runs were checkpointed)")
    print(f"  resumed            {resume:7.1f} s")
    print(
        f"  resumed / uninterrupted: {ratio:.3f} (target <= {RESUME_TARGET:.2f}: "
        f"{verdict(ratio <= RESUME_TARGET)}); same curves.csv and summary.json: {same}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (about 2 minutes)")
    parser.add_argument(
        "--posterior-only", action="store_true", help="only the posterior scheme's table runs"
    )
    arguments = parser.parse_args()
    episodes, table, posterior, resume = (
        (60, (5000, 200), (5000, 200), (4, 12))
        if arguments.quick
        else (400, (10_000, 800), (5000, 800), (4, 120))
    )
    print(f"Python {sys.version.split()[0]}, distributed {distributed.__version__}; {load()}")
    cluster_s, cluster = timed(
        lambda: distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
        )
    )
    print(f"local Dask cluster of 2 workers started in {cluster_s:.1f} s (not in the times below)")
    with cluster:
        if arguments.posterior_only:
            bench_posterior(*posterior, cluster.scheduler_address)
            return
        bench_monte_carlo(episodes, cluster.scheduler_address)
        bench_table(*table, cluster.scheduler_address)
        bench_posterior(*posterior, cluster.scheduler_address)
    bench_resume(*resume)
    print(f"at the end: {load()}")


if __name__ == "__main__":
    main()

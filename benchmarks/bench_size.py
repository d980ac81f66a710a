"""Benchmark of hostile sizes: machine files a user may write, learned through the CLI.

Each machine is generated into a temporary folder and learned as a user would run it, one process
per machine: ``python3 -m im_drake.cli learn MACHINE --runs 5 --iterations 50 --out DIR`` (load,
learn, write curves.csv, summary.json and the figures, print the optimum). Its wall time, CPU time
(user + system, of that process alone: ``os.wait4``) and peak resident memory (``ru_maxrss``) are
printed beside their targets:

- a grammar of 10^5 tasks (a chain of 17 binary choices: 2^17 = 131,072 tasks, each of 17 events),
  and one task of 20 events with 4 algorithms each (4^20 designs): <= 10 s and <= 1 GB each;
- one event with 10,000 algorithms: <= 5 s (and <= 1 GB);
- a chain grammar of 1,000 non-terminals (a task of 1,001 events): loads without a recursion
  limit and learns (exit status 0);
- one task of 20,000 events, each but the first with a context (its value set by the first
  event's algorithm), learned with ``--runs 2 --iterations 5`` (the size issue 24 timed; its
  context's learner is the uncompiled one, which takes seconds per iteration at this length):
  <= 10 s. Loading, the optimum and the outputs walk the task once (they re-walked its prefix
  per occurrence: 48 s at 1,200 events).

A first, untimed run of a small machine fills numba's on-disk cache, as any earlier run of the
installed package has. The cores may be shared with other jobs: the load average is printed
before and after (wall time includes waiting for a core; CPU time does not).

Run: ``python3 benchmarks/bench_size.py`` (about a minute on an idle machine).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from im_drake.synthetic import chain_of_choices, deep_chain, long_task, wide_task

ROOT = Path(__file__).resolve().parent.parent
RUNS, ITERATIONS = 5, 50
MEMORY_TARGET_MB = 1024


@dataclass(frozen=True)
class Case:
    label: str
    text: str
    seconds: float | None  # the wall-time target, None: only that it works
    runs: int = RUNS
    iterations: int = ITERATIONS


CASES = (
    Case("10^5 tasks (chain of 17 binary choices, 131,072 tasks)", chain_of_choices(17), 10.0),
    Case("one task of 20 events x 4 algorithms (4^20 designs)", wide_task(20, 4), 10.0),
    Case("one event with 10,000 algorithms", wide_task(1, 10_000), 5.0),
    Case("a chain grammar of 1,000 non-terminals", deep_chain(1000), None),
    Case(
        "one task of 20,000 events with a context, --runs 2 --iterations 5",
        long_task(20_000),
        10.0,
        runs=2,
        iterations=5,
    ),
)


@dataclass(frozen=True)
class Measured:
    status: int
    wall: float
    cpu: float
    peak_mb: float
    optimum: str


def learn(machine: Path, out: Path, runs: int = RUNS, iterations: int = ITERATIONS) -> Measured:
    """Run ``im-drake learn`` on ``machine`` in a child process and measure that process."""
    command = [sys.executable, "-m", "im_drake.cli", "learn", str(machine), "--runs", str(runs),
               "--iterations", str(iterations), "--no-progress", "--out", str(out)]  # fmt: skip
    environment = {**os.environ, "PYTHONPATH": str(ROOT)}
    with tempfile.TemporaryFile("w+") as stdout:
        start = time.perf_counter()
        child = subprocess.Popen(command, stdout=stdout, stderr=subprocess.STDOUT, env=environment)
        _, status, usage = os.wait4(child.pid, 0)
        wall = time.perf_counter() - start
        child.returncode = os.waitstatus_to_exitcode(status)
        stdout.seek(0)
        text = stdout.read()
    optimum = next((line.strip() for line in text.splitlines() if "optimum  J=" in line), "")
    if child.returncode != 0:
        optimum = text.strip().splitlines()[-1] if text.strip() else "(no output)"
    return Measured(
        status=child.returncode,
        wall=wall,
        cpu=usage.ru_utime + usage.ru_stime,
        peak_mb=usage.ru_maxrss / 1024,  # kilobytes on Linux
        optimum=optimum,
    )


def verdict(met: bool) -> str:
    return "met" if met else "MISSED"


def load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} cores"


def main() -> None:
    print(
        f"im-drake learn --runs {RUNS} --iterations {ITERATIONS} (unless a case says otherwise), "
        "one process per machine"
    )
    print(f"start: {load()}")
    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder)
        warm = root / "warm.toml"
        warm.write_text(chain_of_choices(2))
        learn(warm, root / "warm")  # fills numba's on-disk cache, untimed
        for n, case in enumerate(CASES):
            machine = root / f"machine-{n}.toml"
            machine.write_text(case.text)
            size = machine.stat().st_size / 1024
            result = learn(machine, root / f"out-{n}", case.runs, case.iterations)
            print()
            print(f"{case.label} ({size:.0f} KB file)")
            print(f"  exit status {result.status}  ({verdict(result.status == 0)})")
            if case.seconds is not None:
                met = result.wall <= case.seconds
                print(
                    f"  wall time  {result.wall:6.2f} s   (<= {case.seconds:g} s: {verdict(met)})"
                )
            else:
                print(f"  wall time  {result.wall:6.2f} s")
            if case.seconds is not None:
                met = result.cpu <= case.seconds
                print(
                    f"  CPU time   {result.cpu:6.2f} s   (user + system; <= {case.seconds:g} s: "
                    f"{verdict(met)}, not counting the waits for a core)"
                )
            else:
                print(f"  CPU time   {result.cpu:6.2f} s   (user + system)")
            met = result.peak_mb <= MEMORY_TARGET_MB
            print(
                f"  peak RSS   {result.peak_mb:6.0f} MB  (<= {MEMORY_TARGET_MB} MB: {verdict(met)})"
            )
            shown = result.optimum if len(result.optimum) <= 90 else result.optimum[:87] + "..."
            print(f"  printed: {shown}")
    print()
    print(f"end: {load()}")


if __name__ == "__main__":
    main()

"""Workloads the execution, checkpoint and interrupt tests share: a Bernoulli Monte Carlo trial
factory, a learn command whose table runs come in small chunks (many short units), ``im-drake``
run in a subprocess, and the comparison of two results or output folders."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from im_drake.environment import Outcome

ROOT = Path(__file__).resolve().parents[2]


def bernoulli_trials():
    """Trial factory (importable by Dask workers): success with probability 0.3 or 0.8, a fault
    one time in ten."""

    def trial(case, rng):
        u = rng.random()
        if u > 0.9:
            raise RuntimeError("simulated fault")
        return Outcome(success=bool(u < (0.3 if case == "low" else 0.8)), error=u)

    return trial


def same_result(a, b) -> None:
    """The two experiment results hold the same numbers."""
    assert np.array_equal(a.mean, b.mean) and np.array_equal(a.se, b.se, equal_nan=True)
    assert np.array_equal(a.final, b.final)
    assert np.array_equal(a.reliability, b.reliability)
    assert np.array_equal(a.observations, b.observations)


SMALL_CHUNKS = (
    "import sys, im_drake.experiment as e; e.TABLE_CHUNK_RUNS = 20; "
    "from im_drake.cli import main; sys.exit(main(sys.argv[1:]))"
)
"""A learn command whose table runs come in chunks of 20: 40 units, each a fraction of a s."""

LEARN = ["learn", "grab-strut", "--runs", "800", "--iterations", "300", "--observed"]
LEARN += ["--switch-at", "150", "--keep-runs", "--no-progress"]


def run_cli(argv: list[str], environment=None, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "im_drake.cli", *argv],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=environment or {**os.environ, "PYTHONPATH": str(ROOT)},
    )


def start(argv: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", SMALL_CHUNKS, *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        start_new_session=True,
    )


def finish(argv: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", SMALL_CHUNKS, *argv],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )


def wait_for_units(folder: Path, count: int, process: subprocess.Popen) -> None:
    deadline = time.monotonic() + 120
    while len(list(folder.glob("unit-*.npz"))) < count:
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.01)


def output_files(out: Path) -> dict[str, object]:
    files: dict[str, object] = {}
    for path in sorted(out.iterdir()):
        if path.name == "summary.json":
            summary = json.loads(path.read_text())
            summary.pop("learning_seconds")
            files[path.name] = summary
        elif path.name == "runs.npz":
            with np.load(path) as data:
                files[path.name] = {k: data[k].tobytes() for k in data.files}
        elif path.is_file():
            files[path.name] = path.read_bytes()
    return files


def square(i: int) -> dict[str, np.ndarray]:
    """A unit (importable by worker processes): the record ``{"x": [i * i]}``."""
    return {"x": np.array([float(i * i)])}

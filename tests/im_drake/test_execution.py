"""The execution backend: the same numbers serial, on the pool and on a real Dask cluster; a Dask
worker killed mid-job; an unreachable scheduler; worker start-up errors; workers that die;
unit seeds; records handed over in files."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from analysis.monte_carlo import monte_carlo
from im_drake.cli import main
from im_drake.execution import Backend, ExecutionError, resource, spawn_seeds
from im_drake.experiment import ExperimentSettings, run_experiment
from im_drake.machine import MachineError
from im_drake.machine_file import load_machine
from tests.im_drake.workloads import (
    ROOT,
    bernoulli_trials,
    run_cli,
    same_result,
    square,
)

distributed = pytest.importorskip("distributed")

MACHINE = load_machine()


@pytest.fixture(scope="module")
def cluster():
    """A real local Dask cluster: 2 worker processes of one thread."""
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
    ) as local:
        yield local


# -- the same numbers on every backend -----------------------------------------------------------


def test_table_runs_are_identical_serial_on_pools_and_on_dask(cluster, monkeypatch) -> None:
    monkeypatch.setattr("im_drake.experiment.TABLE_CHUNK_RUNS", 7)
    settings = ExperimentSettings.paper(runs=30, iterations=40, seed=5)
    serial = run_experiment(MACHINE, settings)
    for backend in (
        Backend(workers=2),
        Backend(workers=3),
        Backend(scheduler=cluster.scheduler_address),
    ):
        same_result(serial, run_experiment(MACHINE, settings, backend=backend))


def test_monte_carlo_counts_are_identical_serial_on_a_pool_and_on_dask(cluster) -> None:
    cases = ["low", "high"]
    serial = monte_carlo(bernoulli_trials, cases, trials=90, seed=2)
    pool = monte_carlo(bernoulli_trials, cases, trials=90, seed=2, workers=2, chunk=13)
    dask = monte_carlo(
        bernoulli_trials,
        cases,
        trials=90,
        seed=2,
        chunk=7,
        backend=Backend(scheduler=cluster.scheduler_address),
    )
    assert serial == pool == dask
    assert all(p.faults > 0 for p in serial.values())


@pytest.mark.drake
def test_drake_monte_carlo_counts_and_errors_are_identical_serial_and_on_a_pool() -> None:
    from systems.grab_strut.primitives import PrimitiveCase, PrimitiveTrials

    case = PrimitiveCase("e2", "MSD4", 0, "M0")
    serial = monte_carlo(PrimitiveTrials, [case], trials=6, seed=1, chunk=3)
    pool = monte_carlo(PrimitiveTrials, [case], trials=6, seed=1, chunk=2, workers=2)
    assert serial == pool  # the error too: no integrator remembers an earlier episode


def test_the_scheduler_variable_chooses_dask(cluster, monkeypatch) -> None:
    monkeypatch.setenv("IM_DRAKE_SCHEDULER", cluster.scheduler_address)
    assert Backend.choose(2).scheduler == cluster.scheduler_address
    assert Backend.choose(2, cluster="local:3").cluster == 3
    with pytest.raises(ExecutionError, match="local or local:N"):
        Backend.choose(2, cluster="remote")


def test_a_cli_run_gives_the_same_files_on_every_backend(tmp_path: Path, capsys) -> None:
    base = ["learn", "grab-strut", "--runs", "6", "--iterations", "30", "--no-progress"]
    base += ["--observed", "--switch-at", "15"]
    outputs = {}
    for name, extra in (
        ("serial", []),
        ("pool", ["--workers", "2"]),
        ("dask", ["--cluster", "local:2"]),
    ):
        out = tmp_path / name
        assert main([*base, "--out", str(out), *extra]) == 0
        summary = json.loads((out / "summary.json").read_text())
        summary.pop("learning_seconds")
        outputs[name] = ((out / "curves.csv").read_bytes(), summary)
    capsys.readouterr()
    assert outputs["serial"] == outputs["pool"] == outputs["dask"]


# -- faults of the engine ------------------------------------------------------------------------


def test_a_dask_worker_killed_mid_job_has_its_job_rerun_with_the_same_result(cluster) -> None:
    settings = ExperimentSettings.paper(runs=5000, iterations=160, seed=8)
    client = distributed.Client(cluster)
    pids = client.run(os.getpid)
    result: dict = {}

    def run() -> None:
        result["dask"] = run_experiment(
            MACHINE, settings, backend=Backend(scheduler=cluster.scheduler_address)
        )

    thread = threading.Thread(target=run)
    thread.start()
    killed = None
    deadline = time.monotonic() + 60
    while killed is None and time.monotonic() < deadline:
        busy = [address for address, keys in client.processing().items() if keys]
        if len(busy) == 2:
            time.sleep(0.5)  # both chunks under way
            if all(client.processing()[address] for address in busy):
                killed = busy[0]
                os.kill(pids[killed], signal.SIGKILL)
        time.sleep(0.05)
    thread.join(timeout=120)
    client.close()
    assert killed is not None, "no worker was ever busy"
    assert "dask" in result, "the run did not finish after a worker was killed"
    same_result(run_experiment(MACHINE, settings), result["dask"])


def test_an_unreachable_scheduler_is_one_error_line_after_a_timeout(tmp_path: Path) -> None:
    out = tmp_path / "out"
    environment = {**os.environ, "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"}
    start = time.monotonic()
    done = run_cli(
        ["learn", "grab-strut", "--scheduler", "tcp://127.0.0.1:9", "--out", str(out)]
        + ["--runs", "100000", "--iterations", "100000"],
        environment,
    )
    assert time.monotonic() - start < 60
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "cannot reach the Dask scheduler" in done.stderr
    assert "within 2 s" in done.stderr and not out.exists()


def failing_factory() -> object:
    raise MachineError("[events.e2.algorithms.MSD5] has no Drake primitive")


def _unit_using_a_failing_resource(index: int) -> dict:
    resource(failing_factory)
    return {"index": np.array(index)}


@pytest.mark.parametrize("workers", [1, 2])
def test_a_worker_start_up_error_stops_the_call_with_that_error(workers: int) -> None:
    units = [(_unit_using_a_failing_resource, (i,)) for i in range(6)]
    start = time.monotonic()
    with pytest.raises(MachineError, match="MSD5"):
        Backend(workers=workers).map(units)
    assert time.monotonic() - start < 30


def _unit_whose_worker_dies(index: int) -> dict:
    if index == 2:
        os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(0.2)
    return {"index": np.array(index)}


def test_a_pool_worker_that_dies_stops_the_call_instead_of_hanging() -> None:
    units = [(_unit_whose_worker_dies, (i,)) for i in range(6)]
    with pytest.raises(ExecutionError, match="a worker process died"):
        Backend(workers=2).map(units)


@pytest.mark.drake
def test_an_unknown_drake_algorithm_with_two_workers_stops(tmp_path: Path) -> None:
    text = (ROOT / "im_drake" / "data" / "grab_strut_drake.toml").read_text()
    machine = tmp_path / "bad.toml"
    machine.write_text(text.replace("MSD4", "MSD5"))
    out = tmp_path / "out"
    done = run_cli(
        ["learn", str(machine), "--env", "drake", "--workers", "2", "--runs", "2"]
        + ["--iterations", "2", "--out", str(out), "--no-progress"],
        timeout=120,
    )
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "MSD5" in done.stderr
    assert "Traceback" not in done.stderr and not out.exists()


def test_unit_seeds_are_the_children_of_the_seed() -> None:
    def states(seeds: list[np.random.SeedSequence]) -> list[list[int]]:
        return [seed.generate_state(2).tolist() for seed in seeds]

    expected = states(np.random.SeedSequence(11).spawn(3))
    assert states(spawn_seeds(11, 3)) == expected
    assert states(spawn_seeds(np.random.SeedSequence(11), 3)) == expected


INTERRUPTED_POOLS = """
import sys
import numpy as np
from im_drake.execution import Backend

def unit(i):
    return {"x": np.ones(2_000_000)}  # 16 MB: more than a pipe holds

def done(index, record):
    raise KeyboardInterrupt

for _ in range(10):
    try:
        Backend(workers=2).map([(unit, (i,)) for i in range(12)], done=done)
    except KeyboardInterrupt:
        pass
print("stopped 10 times")
"""


def test_an_interrupt_stops_the_pool_while_workers_hand_over_large_records() -> None:
    # Stopping a multiprocessing pool waits for the result pipe's lock; a worker that was writing
    # a large record into the pipe when the pool stopped reading held it for ever (a hang about
    # one interrupt in five). The records now travel in files: ten interrupts in a row stop.
    process = subprocess.run(
        [sys.executable, "-c", INTERRUPTED_POOLS],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert process.returncode == 0, process.stderr
    assert process.stdout.strip() == "stopped 10 times"


def test_pool_records_travel_in_files_that_are_removed() -> None:
    before = set(Path(tempfile.gettempdir()).glob("im-drake-units-*"))
    records = Backend(workers=2).map([(square, (i,)) for i in range(6)])
    assert [float(r["x"][0]) for r in records] == [i * i for i in range(6)]
    assert set(Path(tempfile.gettempdir()).glob("im-drake-units-*")) == before

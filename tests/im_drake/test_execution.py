"""The execution backend: the same numbers serial, on the pool and on a real Dask cluster; a Dask
worker killed mid-job; an unreachable scheduler; worker start-up errors; checkpoints and resume
after SIGKILL; stale and damaged checkpoints; interrupts; output folders and paths."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from analysis.monte_carlo import _usable, monte_carlo
from im_drake.checkpoint import Checkpoint, CheckpointError, run_units
from im_drake.cli import check_keep_runs, main
from im_drake.environment import Outcome
from im_drake.execution import Backend, ExecutionError, Interrupted, resource, spawn_seeds
from im_drake.experiment import ExperimentSettings, run_experiment
from im_drake.machine import MachineError, load_machine

distributed = pytest.importorskip("distributed")

MACHINE = load_machine()
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def cluster():
    """A real local Dask cluster: 2 worker processes of one thread."""
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
    ) as local:
        yield local


def _same(a, b) -> None:
    assert np.array_equal(a.mean, b.mean) and np.array_equal(a.se, b.se, equal_nan=True)
    assert np.array_equal(a.final, b.final)
    assert np.array_equal(a.reliability, b.reliability)
    assert np.array_equal(a.observations, b.observations)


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
        _same(serial, run_experiment(MACHINE, settings, backend=backend))


def bernoulli_trials():
    """Trial factory (importable by Dask workers): success with probability 0.3 or 0.8, a fault
    one time in ten."""

    def trial(case, rng):
        u = rng.random()
        if u > 0.9:
            raise RuntimeError("simulated fault")
        return Outcome(success=bool(u < (0.3 if case == "low" else 0.8)), error=u)

    return trial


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
    _same(run_experiment(MACHINE, settings), result["dask"])


def test_an_unreachable_scheduler_is_one_error_line_after_a_timeout(tmp_path: Path) -> None:
    out = tmp_path / "out"
    environment = {**os.environ, "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"}
    start = time.monotonic()
    done = _cli(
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
    done = _cli(
        ["learn", str(machine), "--env", "drake", "--workers", "2", "--runs", "2"]
        + ["--iterations", "2", "--out", str(out), "--no-progress"],
        timeout=120,
    )
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "MSD5" in done.stderr
    assert "Traceback" not in done.stderr and not out.exists()


# -- checkpoints -----------------------------------------------------------------------------------


def test_a_checkpoint_keeps_data_and_refuses_another_run(tmp_path: Path) -> None:
    folder = tmp_path / ".checkpoint"
    kept = Checkpoint(folder)
    assert kept.open({"seed": 1}, 4) == {}
    assert not folder.exists()  # nothing written before the first unit
    kept.save(3, {"x": np.arange(4.0), "text": np.array("é", dtype=np.str_)})
    assert sorted(p.name for p in folder.iterdir()) == ["fingerprint.json", "unit-000003.npz"]
    with np.load(folder / "unit-000003.npz", allow_pickle=False) as data:
        assert data["text"][()] == "é"
    units = Checkpoint(folder).open({"seed": 1}, 4)
    assert list(units) == [3] and np.array_equal(units[3]["x"], np.arange(4.0))
    with pytest.raises(CheckpointError, match="differs in seed.*--restart"):
        Checkpoint(folder).open({"seed": 2}, 4)
    assert Checkpoint(folder, discard_stale=True).open({"seed": 2}, 4) == {}
    kept = Checkpoint(folder)
    kept.open({"seed": 1}, 4)
    kept.save(0, {"x": np.zeros(1)})
    assert Checkpoint(folder, restart=True).open({"seed": 1}, 4) == {}


@pytest.mark.parametrize("restart", [[], ["--restart"]])
def test_a_checkpoint_path_that_is_a_file_is_one_error_line(
    tmp_path: Path, capsys, restart: list[str]
) -> None:
    (tmp_path / ".checkpoint").write_text("x")
    learn = ["learn", "grab-strut", "--runs", "4", "--iterations", "5", "--no-progress"]
    assert main([*learn, "--out", str(tmp_path), *restart]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "exists and is not a checkpoint folder; remove it" in error
    assert f"{tmp_path / '.checkpoint'}:" in error
    assert sorted(p.name for p in tmp_path.iterdir()) == [".checkpoint"]


def test_a_fingerprint_that_is_a_folder_is_refused_unless_restart(tmp_path: Path, capsys) -> None:
    folder = tmp_path / ".checkpoint"
    (folder / "fingerprint.json").mkdir(parents=True)
    learn = ["learn", "grab-strut", "--runs", "4", "--iterations", "5", "--no-progress"]
    assert main([*learn, "--out", str(tmp_path)]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "another run" not in error
    assert (
        f"{folder / 'fingerprint.json'}: is a folder, not the file the checkpoint writes; remove "
        "it (or add --restart to discard the checkpoint), or give another --out"
    ) in error
    assert sorted(p.name for p in tmp_path.iterdir()) == [".checkpoint"]
    assert [p.name for p in folder.iterdir()] == ["fingerprint.json"]
    assert Checkpoint(folder, discard_stale=True).open({"seed": 1}, 4) == {}  # a cache's: discarded
    (folder / "fingerprint.json").mkdir(parents=True)
    assert Checkpoint(folder, restart=True).open({"seed": 1}, 4) == {}


def _must_not_run(index: int) -> dict[str, np.ndarray]:
    raise AssertionError(f"unit {index} ran")


def test_an_output_path_that_is_a_file_is_refused_before_any_unit_runs(tmp_path: Path) -> None:
    folder = tmp_path / ".checkpoint"
    folder.mkdir()
    (folder / "output").write_text("x")
    with pytest.raises(CheckpointError, match=r"/output: is a file.*--restart.*remove the file"):
        run_units(Backend(), [(_must_not_run, (0,))], checkpoint=Checkpoint(folder), fingerprint={})
    units = [(_stop_at_two, (0,))]
    assert run_units(Backend(), units, checkpoint=Checkpoint(folder, restart=True), fingerprint={})
    assert sorted(p.name for p in folder.iterdir()) == ["fingerprint.json", "unit-000000.npz"]


def _stop_at_two(index: int) -> dict[str, np.ndarray]:
    if index == 2:
        raise KeyboardInterrupt
    return {"index": np.array(index)}


def test_run_units_keeps_the_finished_units_and_says_so_when_interrupted(tmp_path: Path) -> None:
    units = [(_stop_at_two, (i,)) for i in range(4)]
    kept = Checkpoint(tmp_path / ".checkpoint")
    with pytest.raises(Interrupted, match=r"^interrupted; 2 of 4 units are kept in .*resume$"):
        run_units(Backend(), units, checkpoint=kept, fingerprint={"run": 1})
    assert sorted(Checkpoint(tmp_path / ".checkpoint").open({"run": 1}, 4)) == [0, 1]
    with pytest.raises(Interrupted, match=r"^interrupted; nothing was written$"):
        run_units(Backend(), units)
    with pytest.raises(ValueError, match="fingerprint"):
        run_units(Backend(), units[:1], checkpoint=Checkpoint(tmp_path / "other"))
    assert not (tmp_path / "other").exists()


def test_unusable_unit_files_are_removed_and_their_units_run_again(tmp_path: Path) -> None:
    folder = tmp_path / ".checkpoint"
    units = [(_square, (i,)) for i in range(4)]
    run_units(Backend(), units, checkpoint=Checkpoint(folder), fingerprint={"run": 1})
    (folder / "unit-000000.npz").unlink()
    (folder / "unit-000000.npz").mkdir()  # a folder under a unit's name
    np.save(folder / "unit-000001.npy", np.zeros(1))  # a .npy file, not an .npz
    (folder / "unit-000001.npy").replace(folder / "unit-000001.npz")
    with zipfile.ZipFile(folder / "unit-000002.npz", "w") as archive:
        archive.writestr("x.npy", b"not an array")
    for name in ["unit-000007.npz", "unit-abc.npz", "unit-3.npz"]:  # no unit of the run's
        (folder / name).write_bytes((folder / "unit-000003.npz").read_bytes())
    again = Checkpoint(folder)
    records = run_units(Backend(), units, checkpoint=again, fingerprint={"run": 1})
    assert [float(r["x"][0]) for r in records] == [0, 1, 4, 9] and again.resumed == 1
    names = ["fingerprint.json", *(f"unit-00000{i}.npz" for i in range(4))]
    assert sorted(p.name for p in folder.iterdir()) == names


@pytest.mark.parametrize("case", ["unit file", "unit folder", "restart"])
def test_a_checkpoint_part_that_cannot_be_removed_is_one_error_line(
    tmp_path: Path, monkeypatch, capsys, case: str
) -> None:
    learn = ["learn", "grab-strut", "--runs", "4", "--iterations", "5", "--no-progress"]
    with monkeypatch.context() as keep:
        keep.setattr(Checkpoint, "remove", lambda self: None)
        assert main([*learn, "--out", str(tmp_path)]) == 0
    folder = tmp_path / ".checkpoint"
    unit = folder / "unit-000000.npz"
    if case == "unit folder":  # a folder under a unit's name, not empty
        unit.unlink()
        (unit / "inside").mkdir(parents=True)
    elif case == "unit file":
        unit.write_bytes(b"damaged")
    before = {path: path.read_bytes() for path in tmp_path.rglob("*") if path.is_file()}

    def refuse(path: Path, *arguments: object, **keywords: object) -> None:
        raise PermissionError(errno.EACCES, "Permission denied", str(path))

    monkeypatch.setattr("im_drake.checkpoint.shutil.rmtree", refuse)
    monkeypatch.setattr(Path, "unlink", refuse)
    capsys.readouterr()
    restart = ["--restart"] if case == "restart" else []
    assert main([*learn, "--out", str(tmp_path), *restart]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "Traceback" not in error
    what = (
        f"{folder}: the checkpoint to discard (--restart)"
        if case == "restart"
        else f"{unit}: an unusable unit file of the checkpoint"
    )
    assert (
        f"{what}, and it cannot be removed (Permission denied); remove it by hand, or give "
        "another --out"
    ) in error
    assert {path: path.read_bytes() for path in tmp_path.rglob("*") if path.is_file()} == before
    if case == "restart":
        stale = Checkpoint(folder, discard_stale=True)  # a cache's, after its inputs changed
        with pytest.raises(CheckpointError, match="the checkpoint of another run, to discard, and"):
            stale.open({"command": "another"}, units=1)


def test_kept_experiment_units_of_other_arrays_are_run_again(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr("im_drake.experiment.TABLE_CHUNK_RUNS", 2)
    settings = ExperimentSettings.paper(runs=10, iterations=6, seed=3)
    whole = run_experiment(MACHINE, settings)
    folder = tmp_path / ".checkpoint"
    run_experiment(MACHINE, settings, checkpoint=Checkpoint(folder))
    with np.load(folder / "unit-000000.npz") as data:
        good = dict(data)
    damaged = [
        {name: array for name, array in good.items() if name != "executions"},
        {**good, "final": good["final"][..., :1]},  # one run where the unit has two
        {**good, "moments": good["moments"].astype(np.int64)},
        {**good, "executions": np.array("[[1]]")},  # not executions
    ]
    for index, record in enumerate(damaged):
        np.savez(folder / f"unit-{index:06d}.npz", **record)
    again = Checkpoint(folder)
    _same(whole, run_experiment(MACHINE, settings, checkpoint=again))
    assert again.resumed == 1


def test_unit_seeds_are_the_children_of_the_seed() -> None:
    def states(seeds: list[np.random.SeedSequence]) -> list[list[int]]:
        return [seed.generate_state(2).tolist() for seed in seeds]

    expected = states(np.random.SeedSequence(11).spawn(3))
    assert states(spawn_seeds(11, 3)) == expected
    assert states(spawn_seeds(np.random.SeedSequence(11), 3)) == expected


def test_a_monte_carlo_resumes_from_its_checkpoint(tmp_path: Path) -> None:
    cases = ["low", "high"]
    whole = monte_carlo(bernoulli_trials, cases, trials=60, seed=4, chunk=10)
    folder = tmp_path / ".checkpoint"
    kept = Checkpoint(folder)
    monte_carlo(bernoulli_trials, cases, trials=60, seed=4, chunk=10, checkpoint=kept)
    for path in sorted(folder.glob("unit-*.npz"))[::2]:
        path.unlink()  # as if killed with half the batches done
    again = Checkpoint(folder)
    assert monte_carlo(bernoulli_trials, cases, 60, 4, chunk=10, checkpoint=again) == whole
    assert again.resumed == 6
    with pytest.raises(CheckpointError):
        monte_carlo(bernoulli_trials, cases, 60, 5, chunk=10, checkpoint=Checkpoint(folder))


def test_kept_monte_carlo_batches_of_other_arrays_are_run_again(tmp_path: Path) -> None:
    # analyze and primitive keep their Drake episodes as these batches
    cases = ["low", "high"]
    whole = monte_carlo(bernoulli_trials, cases, trials=30, seed=4, chunk=10)
    folder = tmp_path / ".checkpoint"
    monte_carlo(bernoulli_trials, cases, trials=30, seed=4, chunk=10, checkpoint=Checkpoint(folder))
    with np.load(folder / "unit-000000.npz") as data:
        good = dict(data)
    damaged = [
        {name: array for name, array in good.items() if name != "fault"},
        {name: array[:5] for name, array in good.items()},  # 5 trials where the batch has 10
        {**good, "error": good["error"][:, None]},
        {**good, "success": good["success"].astype(float)},
        {**good, "fault": np.zeros(10)},
        {**good, "extra": np.zeros(10)},
    ]
    for index, record in enumerate(damaged):
        np.savez(folder / f"unit-{index:06d}.npz", **record)
    again = Checkpoint(folder)
    assert monte_carlo(bernoulli_trials, cases, 30, 4, chunk=10, checkpoint=again) == whole
    assert again.resumed == 0
    usable = _usable([10, 3])
    assert usable(0, good) and not usable(1, good)


SMALL_CHUNKS = (
    "import sys, im_drake.experiment as e; e.TABLE_CHUNK_RUNS = 20; "
    "from im_drake.cli import main; sys.exit(main(sys.argv[1:]))"
)
"""A learn command whose table runs come in chunks of 20: 40 units, each a fraction of a s."""

LEARN = ["learn", "grab-strut", "--runs", "800", "--iterations", "300", "--observed"]
LEARN += ["--switch-at", "150", "--keep-runs", "--no-progress"]


def _cli(argv: list[str], environment=None, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "im_drake.cli", *argv],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=environment or {**os.environ, "PYTHONPATH": str(ROOT)},
    )


def _start(argv: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", SMALL_CHUNKS, *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        start_new_session=True,
    )


def _finish(argv: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", SMALL_CHUNKS, *argv],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )


def _wait_for_units(folder: Path, count: int, process: subprocess.Popen) -> None:
    deadline = time.monotonic() + 120
    while len(list(folder.glob("unit-*.npz"))) < count:
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.01)


def _files(out: Path) -> dict[str, object]:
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


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> dict[str, object]:
    out = tmp_path_factory.mktemp("whole") / "out"
    done = _finish([*LEARN, "--workers", "2", "--out", str(out)])
    assert done.returncode == 0, done.stderr
    return _files(out)


@pytest.mark.parametrize("moment", ["boundary", "middle"])
def test_learn_killed_with_sigkill_resumes_to_the_same_files(
    tmp_path: Path, uninterrupted, moment: str
) -> None:
    out = tmp_path / "out"
    process = _start([*LEARN, "--workers", "2", "--out", str(out)])
    _wait_for_units(out / ".checkpoint", 3, process)
    if moment == "middle":
        time.sleep(0.02)  # a unit takes about 0.05 s on a worker
    process.kill()
    process.communicate()
    # What kill -9 leaves is never taken for a finished run: no summary.json, nothing beside.
    assert [p.name for p in tmp_path.iterdir()] == ["out"]
    assert [p.name for p in out.iterdir()] == [".checkpoint"]
    kept = len(list((out / ".checkpoint").glob("unit-*.npz")))
    assert 3 <= kept < 40
    done = _finish([*LEARN, "--workers", "2", "--out", str(out)])
    assert done.returncode == 0, done.stderr
    assert f"resumed: {kept} finished unit(s)" in done.stdout
    assert _files(out) == uninterrupted
    assert not (out / ".checkpoint").exists()


def test_a_stale_checkpoint_is_refused_and_restart_starts_afresh(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    process = _start([*LEARN, "--out", str(out)])
    _wait_for_units(out / ".checkpoint", 1, process)
    process.kill()
    process.communicate()
    other = ["learn", "grab-strut", "--runs", "4", "--iterations", "20", "--no-progress"]
    assert main([*other, "--out", str(out)]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "holds the checkpoint of another run" in error
    assert "settings" in error and "--restart" in error
    assert main([*other, "--out", str(out), "--restart"]) == 0
    assert "resumed" not in capsys.readouterr().out
    assert main([*other, "--out", str(tmp_path / "fresh")]) == 0
    assert _files(out) == _files(tmp_path / "fresh")


@pytest.mark.parametrize(
    ("sent", "where"),
    [
        (signal.SIGINT, ["--workers", "2"]),
        (signal.SIGTERM, ["--workers", "2"]),
        (signal.SIGINT, ["--cluster", "local:2"]),
    ],
)
def test_interrupts_print_one_line_saying_how_to_resume(
    tmp_path: Path, sent: signal.Signals, where: list[str]
) -> None:
    out = tmp_path / "out"
    process = _start([*LEARN, *where, "--out", str(out)])
    _wait_for_units(out / ".checkpoint", 2, process)
    if sent == signal.SIGINT:
        os.killpg(process.pid, sent)  # Ctrl-C reaches the whole process group
    else:
        process.send_signal(sent)  # SIGTERM to the command only, as `kill` sends it
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130
    word = "interrupted" if sent == signal.SIGINT else "terminated"
    assert stderr.count("\n") == 1, stderr
    assert stderr.startswith(f"im-drake: {word}; ") and "run the same command again" in stderr
    assert [p.name for p in tmp_path.iterdir()] == ["out"]
    assert [p.name for p in out.iterdir()] == [".checkpoint"]


INTERRUPTED_IN_ZIPFILE = (
    "import sys, zipfile, im_drake.experiment as e; e.TABLE_CHUNK_RUNS = 20\n"
    "original, calls = zipfile.ZipFile.__init__, []\n"
    "def stopped(self, file, *args, **kwargs):\n"
    "    calls.extend([file] if kwargs.get('mode') == 'w' else [])  # numpy writing an .npz\n"
    "    if len(calls) == 3:  # the third unit: Ctrl-C arrives once the file is open\n"
    "        self.fp = file\n"
    "        raise KeyboardInterrupt\n"
    "    original(self, file, *args, **kwargs)\n"
    "zipfile.ZipFile.__init__ = stopped\n"
    "from im_drake.cli import main; sys.exit(main(sys.argv[1:]))"
)
"""A learn command that Ctrl-C stops inside ``zipfile.ZipFile.__init__`` while numpy writes its
third unit, as a signal can: the half-built ZipFile fails in ``__del__`` when it is freed."""


def test_an_interrupt_inside_a_unit_write_is_still_one_line(tmp_path: Path) -> None:
    out = tmp_path / "out"
    stopped = subprocess.run(
        [sys.executable, "-c", INTERRUPTED_IN_ZIPFILE, *LEARN, "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert stopped.returncode == 130
    assert stopped.stderr.count("\n") == 1, stopped.stderr
    assert stopped.stderr.startswith("im-drake: interrupted; 2 of 40 units are kept")
    assert sorted(p.name for p in (out / ".checkpoint").glob("unit-*")) == [
        "unit-000000.npz",
        "unit-000001.npz",
    ]
    resumed = _finish([*LEARN, "--out", str(out)])
    assert resumed.returncode == 0, resumed.stderr
    assert "resumed: 2 finished unit(s)" in resumed.stdout


@pytest.mark.drake
def test_ctrl_c_during_primitive_with_two_workers_is_one_line() -> None:
    process = subprocess.Popen(
        [sys.executable, "-m", "im_drake.cli", "primitive", "e2", "MSD4", "--episodes", "600"]
        + ["--workers", "2", "--no-progress"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        start_new_session=True,
    )
    time.sleep(8)  # the workers build their diagrams and simulate
    assert process.poll() is None
    os.killpg(process.pid, signal.SIGINT)  # Ctrl-C reaches the whole process group
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130
    assert stderr == "im-drake: interrupted; nothing was written\n"


# -- output folders ----------------------------------------------------------------------------


@pytest.mark.parametrize("case", ["file", "below-a-file", "unwritable"])
def test_learn_out_is_checked_before_any_work(tmp_path: Path, capsys, case: str) -> None:
    a_file = tmp_path / "file"
    a_file.write_text("x")
    out = {"file": a_file, "below-a-file": a_file / "out", "unwritable": Path("/proc/im-drake")}
    huge = ["--runs", "100000", "--iterations", "100000"]  # hours of work, were any done
    start = time.monotonic()
    code = main(["learn", "grab-strut", *huge, "--out", str(out[case]), "--no-progress"])
    assert time.monotonic() - start < 10
    error = capsys.readouterr().err
    assert code == 2 and error.count("\n") == 1 and f"--out {out[case]}" in error
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


@pytest.mark.parametrize(
    "argv",
    [
        ["reproduce", "--out", ""],
        ["learn", "", "--out", "run"],
        *(
            ["learn", "grab-strut", "--out", "run", option, ""]
            for option in ("--prior", "--scenario", "--out")
        ),
        ["compare", "", "--out", "run"],
        *(
            ["compare", "grab-strut", "--schemes", "fu", "--out", "run", option, ""]
            for option in ("--truth", "--prior", "--out")
        ),
        *(["analyze", option, ""] for option in ("--out", "--learned", "--cache")),
        *(["primitive", "e1", "PI", option, ""] for option in ("--scenario", "--out")),
        *(["report", option, ""] for option in ("--out", "--notebooks")),
        ["verify", ""],
        *(["verify", "grab-strut", option, ""] for option in ("--learned", "--out")),
        *(["replay", option, ""] for option in ("--out", "--scenario")),
    ],
)
def test_an_empty_path_is_an_error_not_the_current_folder(
    tmp_path: Path, capsys, monkeypatch, argv: list[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    code = main(argv)
    error = capsys.readouterr().err
    assert code == 2 and error.count("\n") == 1
    assert "the path is empty; give a file or folder path ('.' for the current folder)" in error
    assert list(tmp_path.iterdir()) == []


@pytest.mark.drake
def test_replay_out_is_checked_before_any_work(tmp_path: Path, capsys) -> None:
    code = main(["replay", "--out", str(tmp_path)])
    error = capsys.readouterr().err
    assert (
        code == 2 and error == f"im-drake: error: --out {tmp_path}: is a folder; give a file path\n"
    )


def test_a_run_replaces_exactly_its_own_files(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    small = ["--runs", "4", "--iterations", "20", "--no-progress", "--out", str(out)]
    assert main(["learn", "grab-strut", *small, "--observed", "--keep-runs"]) == 0
    assert {"runs.npz", "curves-lights-on.png", "curves-lights-off.png"} <= {
        p.name for p in out.iterdir()
    }
    (out / "notes.txt").write_text("mine")
    assert main(["learn", "grab-strut", *small]) == 0
    capsys.readouterr()
    assert sorted(p.name for p in out.iterdir()) == [
        "curves-shared.png",
        "curves.csv",
        "notes.txt",
        "summary.json",
    ]
    assert not json.loads((out / "summary.json").read_text())["settings"]["observed"]


def test_keep_runs_at_a_huge_size_is_sized_before_work(tmp_path: Path, capsys) -> None:
    check_keep_runs(MACHINE, ExperimentSettings(runs=10_000, iterations=800))
    warning = capsys.readouterr().err
    assert warning.startswith("im-drake: warning: --keep-runs: the trajectories of 10000 runs")
    assert "2.2 GB" in warning and "4.4 GB of memory" in warning and warning.count("\n") == 1
    out = tmp_path / "out"
    argv = ["learn", "grab-strut", "--runs", "10000000", "--iterations", "800", "--keep-runs"]
    assert main([*argv, "--out", str(out), "--no-progress"]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "of memory and" in error and "is available" in error
    assert not out.exists()
    check_keep_runs(MACHINE, ExperimentSettings(runs=50, iterations=800))
    assert capsys.readouterr().err == ""


@pytest.mark.drake
def test_primitive_killed_with_sigkill_resumes_to_the_same_result(tmp_path: Path) -> None:
    argv = ["primitive", "e2", "MSD4", "--episodes", "150", "--no-progress"]
    whole = _cli([*argv, "--out", str(tmp_path / "whole")], timeout=300)
    assert whole.returncode == 0, whole.stderr
    out = tmp_path / "out"
    process = subprocess.Popen(
        [sys.executable, "-m", "im_drake.cli", *argv, "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        start_new_session=True,
    )
    _wait_for_units(out / ".checkpoint", 2, process)
    os.killpg(process.pid, signal.SIGKILL)
    process.communicate(timeout=60)
    assert not (out / "primitive.json").exists()  # what kill -9 leaves is not a result
    stale = _cli([*argv[:4], "100", "--no-progress", "--out", str(out)], timeout=300)
    assert stale.returncode == 2 and stale.stderr.count("\n") == 1, stale.stderr
    assert "checkpoint" in stale.stderr
    resumed = _cli([*argv, "--out", str(out)], timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert "resumed: " in resumed.stdout
    assert (out / "primitive.json").read_bytes() == (tmp_path / "whole/primitive.json").read_bytes()
    assert not (out / ".checkpoint").exists()


@pytest.mark.drake
def test_primitive_runs_a_kept_batch_of_other_arrays_again(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    argv = ["primitive", "e2", "MSD4", "--episodes", "30", "--no-progress"]
    assert main([*argv, "--out", str(tmp_path / "whole")]) == 0
    out = tmp_path / "out"
    with monkeypatch.context() as keep:
        keep.setattr(Checkpoint, "remove", lambda self: None)
        assert main([*argv, "--out", str(out)]) == 0
    (out / "primitive.json").unlink()
    unit = out / ".checkpoint/unit-000000.npz"
    with np.load(unit) as data:
        np.savez(unit, **{name: data[name] for name in data.files if name != "fault"})
    capsys.readouterr()
    assert main([*argv, "--out", str(out)]) == 0
    assert "resumed: 1 finished unit(s)" in capsys.readouterr().out  # the damaged one ran again
    assert (out / "primitive.json").read_bytes() == (tmp_path / "whole/primitive.json").read_bytes()
    assert not (out / ".checkpoint").exists()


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
    records = Backend(workers=2).map([(_square, (i,)) for i in range(6)])
    assert [float(r["x"][0]) for r in records] == [i * i for i in range(6)]
    assert set(Path(tempfile.gettempdir()).glob("im-drake-units-*")) == before


def _square(i: int) -> dict[str, np.ndarray]:
    return {"x": np.array([float(i * i)])}

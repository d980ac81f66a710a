"""Checkpoints (im_drake.checkpoint): the folder on its own (what its fingerprint holds, how a
stored one is compared, which kept units are re-used, the line an interrupt prints), and through
the commands (finished units kept and resumed, another run refused, damaged or stale parts, resume
after SIGKILL of learn and primitive to the same files)."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from analysis.monte_carlo import _usable, monte_carlo
from im_drake.checkpoint import (
    FORMAT,
    Checkpoint,
    CheckpointError,
    canonical,
    holds_arrays,
    interrupted_message,
    run_units,
)
from im_drake.cli import main
from im_drake.execution import Backend, Interrupted, Terminated, tick
from im_drake.experiment import ExperimentSettings, run_experiment
from im_drake.machine_file import load_machine, parse_machine
from tests.im_drake.commands import assert_one_line_error, learn, run
from tests.im_drake.workloads import (
    LEARN,
    ROOT,
    bernoulli_trials,
    finish,
    output_files,
    run_cli,
    same_result,
    square,
    start,
    wait_for_units,
)


def test_canonical_values_are_plain_json_data() -> None:
    assert canonical({"b": (1, 2), "a": [np.float64(0.5)], "c": Path("x")}) == {
        "a": [0.5],
        "b": [1, 2],
        "c": repr(Path("x")),
    }
    assert canonical((1, (2, 3))) == [1, [2, 3]]
    assert list(canonical({"z": 1, "a": 2})) == ["a", "z"]


def test_the_fingerprint_holds_the_format_the_context_and_the_run(tmp_path: Path) -> None:
    folder = tmp_path / ".checkpoint"
    kept = Checkpoint(folder, context={"scenario": "dark"})
    assert kept.open({"seed": 3, "sizes": (2, 4)}, 2) == {}
    kept.save(1, {"x": np.ones(2)})
    stored = json.loads((folder / "fingerprint.json").read_text(encoding="utf-8"))
    assert stored == {"format": FORMAT, "scenario": "dark", "seed": 3, "sizes": [2, 4]}
    assert stored == kept.fingerprint
    assert len(kept) == 1 and len(Checkpoint(tmp_path / "none")) == 0
    again = Checkpoint(folder, context={"scenario": "dark"})
    assert list(again.open({"seed": 3, "sizes": (2, 4)}, 2)) == [1] and again.resumed == 1
    with pytest.raises(CheckpointError, match=r"it differs in scenario\)"):
        Checkpoint(folder, context={"scenario": "lit"}).open({"seed": 3, "sizes": (2, 4)}, 2)
    with pytest.raises(CheckpointError, match=r"it differs in seed, sizes\)"):
        Checkpoint(folder, context={"scenario": "dark"}).open({"seed": 4, "sizes": (2, 5)}, 2)
    with pytest.raises(CheckpointError, match=r"it differs in scenario, seed\)"):
        Checkpoint(folder).open({"seed": 5, "sizes": (2, 4)}, 2)  # a key missing differs too


def test_an_unreadable_fingerprint_is_another_run(tmp_path: Path) -> None:
    folder = tmp_path / ".checkpoint"
    folder.mkdir()
    (folder / "fingerprint.json").write_text("{not json")
    with pytest.raises(CheckpointError, match=r"differs in an unreadable fingerprint\.json\)"):
        Checkpoint(folder).open({"seed": 1}, 1)
    (folder / "fingerprint.json").write_text('["a list"]')
    with pytest.raises(CheckpointError, match=r"differs in an unreadable fingerprint\.json\)"):
        Checkpoint(folder).open({"seed": 1}, 1)
    assert folder.exists()
    assert Checkpoint(folder, discard_stale=True).open({"seed": 1}, 1) == {}
    assert not folder.exists()  # a cache's stale checkpoint is removed


def test_the_fingerprint_is_read_as_utf8_whatever_the_locale(tmp_path: Path) -> None:
    """A fingerprint.json in UTF-8 with a non-ASCII text (as another writer than json's default
    may leave it) is the same run under an ASCII locale too: it is resumed, not refused."""
    folder = tmp_path / ".checkpoint"
    kept = Checkpoint(folder)
    kept.open({"place": "café"}, 1)
    kept.save(0, {"x": np.zeros(1)})
    text = json.dumps(kept.fingerprint, ensure_ascii=False)
    (folder / "fingerprint.json").write_bytes(text.encode("utf-8"))
    resume = (
        "import sys; from im_drake.checkpoint import Checkpoint; kept = Checkpoint(sys.argv[1]); "
        "print(sorted(kept.open({'place': 'caf\\u00e9'}, 1)), kept.resumed)"
    )
    ascii_locale = {"LC_ALL": "C", "PYTHONUTF8": "0", "PYTHONCOERCECLOCALE": "0"}
    done = subprocess.run(
        [sys.executable, "-c", resume, str(folder)],
        env={**os.environ, "PYTHONPATH": str(ROOT), **ascii_locale},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert (done.returncode, done.stdout) == (0, "[0] 1\n"), done.stderr


def test_the_fingerprint_is_read_with_utf8_named(tmp_path: Path, monkeypatch) -> None:
    """In this process too: the stored fingerprint is read as UTF-8 by name, not by the locale's
    default (the child above shows what the locale would do; a mutation-testing run cannot pass
    its mutant's non-ASCII name to a child under an ASCII locale)."""
    folder = tmp_path / ".checkpoint"
    kept = Checkpoint(folder)
    kept.open({"place": "café"}, 1)
    kept.save(0, {"x": np.zeros(1)})
    encodings = []
    read_text = Path.read_text

    def spy(self: Path, *args, **kwargs) -> str:
        if self.name == "fingerprint.json":
            encodings.append(kwargs.get("encoding", args[0] if args else None))
        return read_text(self, *args, **kwargs)

    monkeypatch.setattr(Path, "read_text", spy)
    resumed = Checkpoint(folder)
    assert sorted(resumed.open({"place": "café"}, 1)) == [0]
    assert encodings == ["utf-8"]


def test_kept_units_beyond_the_run_or_refused_by_usable_run_again(tmp_path: Path) -> None:
    folder = tmp_path / ".checkpoint"
    kept = Checkpoint(folder)
    kept.open({"run": 1}, 5)
    for index in range(5):
        kept.save(index, {"x": np.full(2, float(index))})
    shorter = Checkpoint(folder)
    units = shorter.open({"run": 1}, 3, usable=lambda index, record: index != 1)
    assert sorted(units) == [0, 2] and shorter.resumed == 2
    assert units[2]["x"].tolist() == [2.0, 2.0]
    names = sorted(p.name for p in folder.iterdir())
    assert names == ["fingerprint.json", "unit-000000.npz", "unit-000002.npz"]


def test_restart_discards_every_kept_unit(tmp_path: Path) -> None:
    folder = tmp_path / ".checkpoint"
    kept = Checkpoint(folder)
    kept.open({"run": 1}, 2)
    kept.save(0, {"x": np.zeros(1)})
    fresh = Checkpoint(folder, restart=True)
    assert fresh.open({"run": 1}, 2) == {} and fresh.resumed == 0 and not folder.exists()
    kept.remove()
    assert not folder.exists()


def test_holds_arrays_checks_names_shapes_and_kinds() -> None:
    record = {"x": np.zeros((2, 3)), "ok": np.ones(2, dtype=bool)}
    assert holds_arrays(record, {"x": ((2, 3), "f"), "ok": ((2,), "b")})
    assert not holds_arrays(record, {"x": ((2, 3), "f")})  # an array more
    assert not holds_arrays(record, {"x": ((2, 3), "f"), "ok": ((2,), "b"), "y": ((1,), "f")})
    assert not holds_arrays(record, {"x": ((3, 2), "f"), "ok": ((2,), "b")})
    assert not holds_arrays(record, {"x": ((2, 3), "i"), "ok": ((2,), "b")})


def _unit(index: int) -> dict[str, np.ndarray]:
    return {"x": np.array([index * 10.0])}


def test_run_units_resumes_from_the_kept_units_in_unit_order(tmp_path: Path) -> None:
    folder = tmp_path / ".checkpoint"
    units = [(_unit, (i,)) for i in range(4)]
    first = run_units(Backend(), units, checkpoint=Checkpoint(folder), fingerprint={"n": 4})
    assert [float(r["x"][0]) for r in first] == [0.0, 10.0, 20.0, 30.0]
    (folder / "unit-000002.npz").unlink()
    resumed = Checkpoint(folder)
    again = run_units(Backend(), units, checkpoint=resumed, fingerprint={"n": 4})
    assert [float(r["x"][0]) for r in again] == [0.0, 10.0, 20.0, 30.0] and resumed.resumed == 3
    assert len(resumed) == 4
    assert [float(r["x"][0]) for r in run_units(Backend(), units)] == [0.0, 10.0, 20.0, 30.0]


def test_the_interrupt_line_says_what_is_kept(tmp_path: Path) -> None:
    folder = tmp_path / ".checkpoint"
    kept = Checkpoint(folder)
    assert interrupted_message(KeyboardInterrupt(), None, 4) == "interrupted; nothing was written"
    assert interrupted_message(Terminated(), kept, 4) == "terminated; nothing was written"
    kept.open({"run": 1}, 4)
    kept.save(0, {"x": np.zeros(1)})
    kept.save(2, {"x": np.zeros(1)})
    assert interrupted_message(Terminated(), kept, 4) == (
        f"terminated; 2 of 4 units are kept in {folder}: run the same command again to resume"
    )


def test_a_part_that_cannot_be_removed_is_named_with_the_fix(tmp_path: Path, monkeypatch) -> None:
    folder = tmp_path / ".checkpoint"
    kept = Checkpoint(folder)
    kept.open({"run": 1}, 2)
    kept.save(0, {"x": np.zeros(1)})
    (folder / "unit-000005.npz").write_bytes(b"")  # not a unit of the run: removed on open

    def refuse(path, *args, **kwargs):
        raise OSError(errno.EBUSY, "Device or resource busy")

    monkeypatch.setattr("im_drake.checkpoint.shutil.rmtree", refuse)
    with pytest.raises(CheckpointError) as refused:
        Checkpoint(folder, restart=True).open({"run": 1}, 2)
    assert str(refused.value) == (
        f"{folder}: the checkpoint to discard (--restart), and it cannot be removed (Device or "
        "resource busy); remove it by hand, or give another --out"
    )
    monkeypatch.setattr(Path, "unlink", refuse)
    with pytest.raises(CheckpointError) as refused:
        Checkpoint(folder).open({"run": 1}, 2)
    assert str(refused.value) == (
        f"{folder / 'unit-000005.npz'}: an unusable unit file of the checkpoint, and it cannot be "
        "removed (Device or resource busy); remove it by hand, or give another --out"
    )


class _Bar:
    """A progress bar that adds up what it is advanced by."""

    def __init__(self) -> None:
        self.n = 0

    def update(self, count: int) -> None:
        self.n += count


def _ticking(index: int) -> dict[str, np.ndarray]:
    tick(index + 1)
    return {"x": np.array([index * 10.0])}


def test_run_units_advances_the_bar_by_the_kept_units_weights_and_the_ticks(tmp_path: Path) -> None:
    folder = tmp_path / ".checkpoint"
    units = [(_ticking, (i,)) for i in range(3)]
    kept = Checkpoint(folder)
    kept.open({"n": 3}, 3)
    kept.save(1, {"x": np.array([10.0])})
    bar = _Bar()
    records = run_units(
        Backend(),
        units,
        checkpoint=Checkpoint(folder),
        fingerprint={"n": 3},
        weights=[2, 5, 7],
        bar=bar,
    )
    assert [float(r["x"][0]) for r in records] == [0.0, 10.0, 20.0]
    assert bar.n == 5 + 1 + 3  # unit 1 kept (its weight), units 0 and 2 ticked


class _NamingBackend(Backend):
    """A serial backend that keeps the name each ``map`` was given for its units."""

    def map(self, units, **options):
        self.names = [*getattr(self, "names", []), options["name"]]
        return super().map(units, **options)


def test_run_units_hands_the_units_name_to_the_backend(tmp_path: Path) -> None:
    """The backend names the units by it (Dask's keys, the line of a unit lost with its workers):
    ``unit`` unless the caller names them (``run``, ``chunk``, ``trials``)."""
    backend = _NamingBackend()
    units = [(_unit, (i,)) for i in range(2)]
    run_units(backend, units)
    run_units(backend, units, name="trials")
    run_units(backend, units, checkpoint=Checkpoint(tmp_path / "c"), fingerprint={}, name="run")
    assert backend.names == ["unit", "trials", "run"]


def _stop_at_one(index: int) -> dict[str, np.ndarray]:
    if index == 1:
        raise KeyboardInterrupt
    return {"x": np.array([float(index)])}


def test_run_units_interrupted_says_what_is_kept_and_needs_a_fingerprint(tmp_path: Path) -> None:
    folder = tmp_path / ".checkpoint"
    units = [(_stop_at_one, (i,)) for i in range(3)]
    with pytest.raises(Interrupted) as stopped:
        run_units(Backend(), units, checkpoint=Checkpoint(folder), fingerprint={"n": 3})
    assert str(stopped.value) == (
        f"interrupted; 1 of 3 units are kept in {folder}: run the same command again to resume"
    )
    with pytest.raises(ValueError) as refused:
        run_units(Backend(), units, checkpoint=Checkpoint(tmp_path / "other"))
    assert str(refused.value) == "run_units: a checkpoint needs the run's fingerprint"


def test_a_unit_file_holding_a_pickle_is_not_loaded(tmp_path: Path) -> None:
    """Kept units are arrays only: an object array (a pickle inside the .npz) is refused and its
    unit runs again."""
    folder = tmp_path / ".checkpoint"
    kept = Checkpoint(folder)
    kept.open({"n": 2}, 2)
    kept.save(0, {"x": np.zeros(1)})
    np.savez(folder / "unit-000001.npz", x=np.array([{"a": 1}], dtype=object))
    again = Checkpoint(folder)
    assert list(again.open({"n": 2}, 2)) == [0]
    assert not (folder / "unit-000001.npz").exists()


def test_save_makes_the_folder_with_its_parents_or_uses_it_and_needs_open(tmp_path: Path) -> None:
    nested = Checkpoint(tmp_path / "a" / "b" / ".checkpoint")
    with pytest.raises(AssertionError, match=r"^open\(\) the checkpoint before saving to it$"):
        nested.save(0, {"x": np.zeros(1)})
    nested.open({"n": 1}, 1)
    nested.save(0, {"x": np.zeros(1)})
    assert len(nested) == 1
    existing = tmp_path / "existing"
    (existing / "output").mkdir(parents=True)  # a command's outputs, written first
    kept = Checkpoint(existing)
    kept.open({"n": 1}, 1)
    kept.save(0, {"x": np.zeros(1)})
    assert sorted(p.name for p in existing.iterdir()) == [
        "fingerprint.json",
        "output",
        "unit-000000.npz",
    ]


def test_folders_and_files_in_the_wrong_place_are_refused_with_the_fix(
    tmp_path: Path, monkeypatch
) -> None:
    folder = tmp_path / ".checkpoint"
    folder.mkdir()
    (folder / "output").write_text("x")
    with pytest.raises(CheckpointError) as refused:
        Checkpoint(folder).open({"n": 1}, 1)
    assert str(refused.value) == (
        f"{folder / 'output'}: is a file where the checkpoint's output folder belongs; add "
        "--restart to discard the checkpoint, or remove the file"
    )
    (folder / "output").unlink()
    (folder / "fingerprint.json").mkdir()
    with pytest.raises(CheckpointError) as refused:
        Checkpoint(folder).open({"n": 1}, 1)
    assert str(refused.value) == (
        f"{folder / 'fingerprint.json'}: is a folder, not the file the checkpoint writes; remove "
        "it (or add --restart to discard the checkpoint), or give another --out"
    )
    (folder / "fingerprint.json").rmdir()
    (folder / "fingerprint.json").write_text('{"n": 2}')

    def refuse(path, *args, **kwargs):
        raise OSError(errno.EBUSY, "Device or resource busy")

    monkeypatch.setattr("im_drake.checkpoint.shutil.rmtree", refuse)
    with pytest.raises(CheckpointError) as refused:
        Checkpoint(folder, discard_stale=True).open({"n": 1}, 1)
    assert str(refused.value) == (
        f"{folder}: the checkpoint of another run, to discard, and it cannot be removed (Device "
        "or resource busy); remove it by hand, or give another --out"
    )


MACHINE = load_machine()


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
    units = [(square, (i,)) for i in range(4)]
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
    same_result(whole, run_experiment(MACHINE, settings, checkpoint=again))
    assert again.resumed == 1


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


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> dict[str, object]:
    out = tmp_path_factory.mktemp("whole") / "out"
    done = finish([*LEARN, "--workers", "2", "--out", str(out)])
    assert done.returncode == 0, done.stderr
    return output_files(out)


@pytest.mark.parametrize("moment", ["boundary", "middle"])
def test_learn_killed_with_sigkill_resumes_to_the_same_files(
    tmp_path: Path, uninterrupted, moment: str
) -> None:
    out = tmp_path / "out"
    process = start([*LEARN, "--workers", "2", "--out", str(out)])
    wait_for_units(out / ".checkpoint", 3, process)
    if moment == "middle":
        time.sleep(0.02)  # a unit takes about 0.05 s on a worker
    process.kill()
    process.communicate()
    # What kill -9 leaves is never taken for a finished run: no summary.json, nothing beside.
    assert [p.name for p in tmp_path.iterdir()] == ["out"]
    assert [p.name for p in out.iterdir()] == [".checkpoint"]
    kept = len(list((out / ".checkpoint").glob("unit-*.npz")))
    assert 3 <= kept < 40
    done = finish([*LEARN, "--workers", "2", "--out", str(out)])
    assert done.returncode == 0, done.stderr
    assert f"resumed: {kept} finished unit(s)" in done.stdout
    assert output_files(out) == uninterrupted
    assert not (out / ".checkpoint").exists()


def test_a_stale_checkpoint_is_refused_and_restart_starts_afresh(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    process = start([*LEARN, "--out", str(out)])
    wait_for_units(out / ".checkpoint", 1, process)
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
    assert output_files(out) == output_files(tmp_path / "fresh")


@pytest.mark.drake
def test_primitive_killed_with_sigkill_resumes_to_the_same_result(tmp_path: Path) -> None:
    argv = ["primitive", "e2", "MSD4", "--episodes", "150", "--no-progress"]
    whole = run_cli([*argv, "--out", str(tmp_path / "whole")], timeout=300)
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
    wait_for_units(out / ".checkpoint", 2, process)
    os.killpg(process.pid, signal.SIGKILL)
    process.communicate(timeout=60)
    assert not (out / "primitive.json").exists()  # what kill -9 leaves is not a result
    stale = run_cli([*argv[:4], "100", "--no-progress", "--out", str(out)], timeout=300)
    assert stale.returncode == 2 and stale.stderr.count("\n") == 1, stale.stderr
    assert "checkpoint" in stale.stderr
    resumed = run_cli([*argv, "--out", str(out)], timeout=300)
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


DATA = Path(__file__).parent / "data"


def test_a_checkpoint_of_another_context_is_refused(tmp_path: Path, capsys, monkeypatch) -> None:
    """The same machine but for its context (pooled, or its values swapped) is another run: its
    kept units are not resumed."""
    text = (DATA / "toy-context.toml").read_text()
    variants = {
        "declared": text,
        "pooled": text.replace(
            'values = { after-a = ["a"], after-b = ["b"] }',
            'values = { after-a = ["a"], after-b = ["b"] }\n'
            'learn = { both = ["after-a", "after-b"] }',
        ),
        "swapped": text.replace(
            'values = { after-a = ["a"], after-b = ["b"] }',
            'values = { after-a = ["b"], after-b = ["a"] }',
        ),
    }
    machines = {name: parse_machine(variant) for name, variant in variants.items()}
    assert machines["declared"].events[2].context != machines["pooled"].events[2].context
    out = tmp_path / "out"
    path = tmp_path / "m.toml"
    path.write_text(variants["declared"])
    with monkeypatch.context() as keep:
        keep.setattr(Checkpoint, "remove", lambda self: None)
        code, _, stderr = run(learn(path, out), capsys)
        assert code == 0, stderr
    for name in ("pooled", "swapped"):
        path.write_text(variants[name])
        code, _, stderr = run(learn(path, out), capsys)
        assert_one_line_error(code, stderr, "holds the checkpoint of another run", "machine")
    path.write_text(variants["declared"])
    code, stdout, stderr = run(learn(path, out), capsys)
    assert code == 0 and "resumed: 1 finished unit(s)" in stdout, stderr

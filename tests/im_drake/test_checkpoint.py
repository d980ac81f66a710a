"""The checkpoint folder (im_drake.checkpoint) on its own: what its fingerprint holds, how a stored
one is compared, which kept units are re-used, the line an interrupt prints. The commands'
checkpoints (resume after SIGKILL, damaged files, folders where files belong) are tested in
test_execution.py."""

from __future__ import annotations

import errno
import json
from pathlib import Path

import numpy as np
import pytest

from im_drake.checkpoint import (
    FORMAT,
    Checkpoint,
    CheckpointError,
    canonical,
    holds_arrays,
    interrupted_message,
    run_units,
)
from im_drake.execution import Backend, Interrupted, Terminated, tick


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

"""Checkpoints: the finished units of a long command, kept so that a killed run resumes.

A checkpoint is a folder (``--out/.checkpoint``) holding ``fingerprint.json`` (everything that
determines the numbers: the command, machine, settings, environment, sizes) and one
``unit-NNNNNN.npz`` per finished unit (a :data:`~im_drake.execution.Record`: numpy arrays, never
pickles). Every file is written under a temporary name, flushed to disk and renamed, so SIGKILL at
any moment leaves only whole files. A command started again with the same arguments re-uses the
finished units and runs the others (and those whose file cannot be used, which it removes); the
results are the same as an uninterrupted run's because every unit draws from its own seeded
generator. With different arguments the checkpoint is refused (:class:`CheckpointError`, naming
what differs) unless ``restart`` discards it; so is, before any work, a folder that cannot be a
checkpoint (a file where a folder belongs, or the other way round). A command writes its outputs
into the checkpoint's folder :data:`OUTPUT` first; the checkpoint is removed when they are in place.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from im_drake.execution import Backend, Interrupted, Record, Terminated, Unit
from im_drake.publish import write_file

FORMAT = 1
"""Version of the checkpoint layout; part of the fingerprint."""

OUTPUT = "output"
"""The folder in a checkpoint where a command writes its outputs before renaming them in."""


class CheckpointError(ValueError):
    """A checkpoint belongs to another run (different arguments or settings) or is damaged."""


def canonical(value: Any) -> Any:
    """``value`` as plain JSON data (tuples as lists, unknown objects by their ``repr``)."""
    return json.loads(json.dumps(value, default=repr, sort_keys=True))


class Checkpoint:
    """The checkpoint folder ``folder`` of one command.

    ``context`` is added to the fingerprint the command computes (e.g. the scenario of a Drake
    Monte Carlo). ``restart`` discards whatever the folder holds (start fresh); ``discard_stale``
    discards a checkpoint of another run instead of refusing it (for caches, which follow their
    inputs), while one of the same run is still resumed.
    """

    def __init__(
        self,
        folder: Path,
        *,
        restart: bool = False,
        discard_stale: bool = False,
        context: Mapping[str, Any] | None = None,
    ) -> None:
        self.folder = Path(folder)
        self.restart = restart
        self.discard_stale = discard_stale
        self.context = dict(context or {})
        self.fingerprint: dict[str, Any] | None = None
        self.resumed = 0  # units re-used by the last open()

    def open(
        self,
        fingerprint: Mapping[str, Any],
        units: int,
        usable: Callable[[int, Record], bool] | None = None,
    ) -> dict[int, Record]:
        """Check the folder against ``fingerprint`` and return the finished units (of the run's
        ``units``) by index.

        Raises :class:`CheckpointError` when the folder holds another run's checkpoint, a folder
        where ``fingerprint.json`` belongs or a file where :data:`OUTPUT` belongs (unless
        ``restart``), or is a file itself. A unit file that cannot be used (unreadable, not named
        after one of the ``units``, or a record that ``usable(index, record)`` refuses) is
        removed: that unit runs again (one that cannot be removed is a :class:`CheckpointError`).
        Nothing else is written until the first :meth:`save`.
        """
        self.fingerprint = canonical({"format": FORMAT, **self.context, **fingerprint})
        self.resumed = 0
        stored_path = self.folder / "fingerprint.json"
        if self.folder.exists() and not self.folder.is_dir():
            raise CheckpointError(
                f"{self.folder}: exists and is not a checkpoint folder; remove it"
            )
        if self.restart and self.folder.exists():
            _remove(self.folder, "the checkpoint to discard (--restart)")
        output = self.folder / OUTPUT
        if output.exists() and not output.is_dir():
            raise CheckpointError(
                f"{output}: is a file where the checkpoint's output folder belongs; add --restart "
                "to discard the checkpoint, or remove the file"
            )
        if not stored_path.exists():
            return {}
        if stored_path.is_dir() and not self.discard_stale:
            raise CheckpointError(
                f"{stored_path}: is a folder, not the file the checkpoint writes; remove it (or "
                "add --restart to discard the checkpoint), or give another --out"
            )
        try:
            stored = json.loads(stored_path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            stored = None
        if stored != self.fingerprint and self.discard_stale:
            _remove(self.folder, "the checkpoint of another run, to discard")
            return {}
        if stored != self.fingerprint:
            raise CheckpointError(
                f"{self.folder} holds the checkpoint of another run (it differs in "
                f"{_differences(stored, self.fingerprint)}): run the same command as before to "
                "resume it, or add --restart to discard it"
            )
        indices = {_unit_name(index): index for index in range(units)}
        finished = {}
        for path in sorted(self.folder.glob("unit-*.npz")):
            index = indices.get(path.name)
            record = _load(path) if index is not None else None
            if record is None or (usable is not None and not usable(index, record)):
                _remove(path, "an unusable unit file of the checkpoint")
            else:
                finished[index] = record
        self.resumed = len(finished)
        return finished

    def save(self, index: int, record: Record) -> None:
        """Keep finished unit ``index`` (atomically; the fingerprint first)."""
        assert self.fingerprint is not None, "open() the checkpoint before saving to it"
        stored_path = self.folder / "fingerprint.json"
        if not stored_path.is_file():
            self.folder.mkdir(parents=True, exist_ok=True)
            text = json.dumps(self.fingerprint, indent=1, sort_keys=True) + "\n"
            write_file(stored_path, text.encode("utf-8"))
        write_file(self.folder / _unit_name(index), lambda file: np.savez(file, **record))

    def remove(self) -> None:
        """Discard the checkpoint (the command's outputs are written)."""
        shutil.rmtree(self.folder, ignore_errors=True)

    def __len__(self) -> int:
        return len(list(self.folder.glob("unit-*.npz"))) if self.folder.is_dir() else 0


def holds_arrays(record: Record, arrays: Mapping[str, tuple[tuple[int, ...], str]]) -> bool:
    """Whether ``record`` holds exactly the ``arrays`` named, each of its (shape, dtype kind):
    numpy's one-letter ``dtype.kind``, e.g. ``"f"`` floats, ``"b"`` booleans, ``"U"`` text. The
    check of a kept unit's arrays, for a ``usable`` of :meth:`Checkpoint.open`."""
    return record.keys() == arrays.keys() and all(
        record[name].shape == shape and record[name].dtype.kind == kind
        for name, (shape, kind) in arrays.items()
    )


def _unit_name(index: int) -> str:
    return f"unit-{index:06d}.npz"


def _load(path: Path) -> Record | None:
    """A unit's record, or None when the file is not an .npz of arrays (it is then run again).

    Whatever numpy raises on a damaged file means the same (OSError for a folder, TypeError for a
    .npy file, ValueError, zipfile.BadZipFile, EOFError, tokenize errors in a garbled header...).
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            record = {name: data[name] for name in data.files}
    except Exception:
        return None
    return record if all(isinstance(array, np.ndarray) for array in record.values()) else None


def _remove(path: Path, what: str) -> None:
    """Remove ``path`` (a file, or a folder and all it holds), which is ``what`` (for the error:
    one that cannot be removed is a :class:`CheckpointError` naming it and the fix)."""
    try:
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()
    except OSError as error:
        raise CheckpointError(
            f"{path}: {what}, and it cannot be removed ({error.strerror or error}); remove it "
            "by hand, or give another --out"
        ) from None


def _differences(stored: Any, current: Mapping[str, Any]) -> str:
    if not isinstance(stored, dict):
        return "an unreadable fingerprint.json"
    keys = sorted(k for k in set(stored) | set(current) if stored.get(k) != current.get(k))
    return ", ".join(keys) if keys else "its fingerprint"


def interrupted_message(stop: KeyboardInterrupt, checkpoint: Checkpoint | None, units: int) -> str:
    """The one line a command prints when ``stop`` ended it: what is kept, how to resume."""
    how = "terminated" if isinstance(stop, Terminated) else "interrupted"
    if checkpoint is None or len(checkpoint) == 0:
        return f"{how}; nothing was written"
    return (
        f"{how}; {len(checkpoint)} of {units} units are kept in {checkpoint.folder}: run the same "
        "command again to resume"
    )


def run_units(
    backend: Backend,
    units: Sequence[Unit],
    *,
    checkpoint: Checkpoint | None = None,
    fingerprint: Mapping[str, Any] | None = None,
    usable: Callable[[int, Record], bool] | None = None,
    weights: Sequence[int] | None = None,
    bar: Any = None,
    name: str = "unit",
) -> list[Record]:
    """Every unit's record, in unit order, run on ``backend`` (:meth:`Backend.map
    <im_drake.execution.Backend.map>`): the one way im_drake, ``analysis`` and ``systems`` run
    parallel work.

    With ``checkpoint`` (and the run's ``fingerprint``, see :meth:`Checkpoint.open`) the units an
    earlier run of the same fingerprint finished are re-used (those ``usable`` accepts, when given)
    and each new one is kept as it finishes. Ctrl-C or SIGTERM stop the workers and raise
    :class:`~im_drake.execution.Interrupted` with :func:`interrupted_message`'s line.
    """
    finished: dict[int, Record] = {}
    if checkpoint is not None:
        if fingerprint is None:
            raise ValueError("run_units: a checkpoint needs the run's fingerprint")
        finished = checkpoint.open(fingerprint, len(units), usable)
    try:
        return backend.map(
            units,
            weights=weights,
            done=checkpoint.save if checkpoint is not None else None,
            skip=finished,
            bar=bar,
            name=name,
        )
    except KeyboardInterrupt as stop:
        raise Interrupted(interrupted_message(stop, checkpoint, len(units))) from None

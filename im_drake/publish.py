"""The one place where a command puts its output files into its ``--out`` folder.

Every command that writes a folder (``learn``, ``reproduce``, ``compare``, ``verify``, ``analyze``,
``primitive --out``, ``report``) runs inside a :class:`Publisher` on that folder:

- **A lock.** Entering takes an exclusive ``flock`` on the folder itself (no lock file): a second
  command on the same ``--out`` is refused in one line before any work. The kernel drops the lock
  when the holder exits, also after ``kill -9``.
- **Bookkeeping inside ``--out``.** The checkpoint, the scratch folder the outputs are written into
  and the pool's hand-over folder all live in ``--out/.checkpoint`` (:data:`BOOKKEEPING`), on the
  file system of ``--out``: a rename into ``--out`` never crosses a mount point, and a read-only
  parent does not matter. An ``--out`` inside another folder's bookkeeping is refused (a run there
  would be deleted with that folder's checkpoint).
- **Completion marked by the file written last.** :meth:`Publisher.publish` writes nothing into
  ``--out`` until every file is whole in the scratch folder; then it removes the previous run's
  mark (``summary.json``, ``compare.json``, ...) and the files of :data:`own` patterns the new run
  does not write, renames the new files in and the mark last. Killed at any moment, ``--out`` holds
  a finished run exactly when it holds the mark.
- **Nothing left behind.** Leaving removes the scratch folder and an empty bookkeeping folder (and
  an ``--out`` it created, if still empty); after ``kill -9`` only ``--out/.checkpoint`` is left,
  which the next command on that folder resumes from or clears.
- **One-line errors.** A full disk, a quota, a read-only file system or a permission refused while
  the command writes is a :class:`PublishError` naming the folder; Ctrl-C or SIGTERM after units
  were kept says what is kept (:class:`~im_drake.execution.Interrupted`).

:func:`write_file` is the one atomic write of a single file (checkpoints, caches).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO, Protocol

from im_drake.execution import HANDOVER_PREFIX, Interrupted, Terminated, handover_folder

BOOKKEEPING = ".checkpoint"
"""The folder inside ``--out`` holding a command's checkpoint, scratch and hand-over folders."""

SCRATCH = "output"
"""The folder in :data:`BOOKKEEPING` where the outputs are written before they are renamed in."""

WRITE_ERRORS = {
    errno.ENOSPC: "the disk is full",
    errno.EDQUOT: "the disk quota is exceeded",
    errno.EROFS: "the file system is read-only",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
    errno.EFBIG: "a file is too large for the file system",
    errno.EXDEV: "a rename crossed a mount point",
}
"""The write failures reported as one line naming the folder (a :class:`PublishError`)."""


SAFE_FILE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
"""Names that can be put in a file name as they are, on every file system."""


def file_stems(prefix: str, names: Sequence[str]) -> list[str]:
    """One file-name stem per name, distinct and at most 130 characters: ``<prefix>-<name>``
    when every name is safe (:data:`SAFE_FILE_NAME`) and they are distinct without regard to
    case, else ``<prefix>-<index>-<slug>`` for all of them (the slug keeps letters, digits,
    ``.``, ``_`` and ``-``, replaces the rest by ``_`` and is cut at 40 characters). An unsafe
    ``prefix`` (a machine name of 10^5 characters, say) is replaced by its slug."""
    if not SAFE_FILE_NAME.fullmatch(prefix):
        prefix = _slug(prefix, "machine")
    distinct = len({name.lower() for name in names}) == len(names)
    if distinct and all(SAFE_FILE_NAME.fullmatch(name) for name in names):
        return [f"{prefix}-{name}" for name in names]
    return [f"{prefix}-{index}-{_slug(name, 'state')}" for index, name in enumerate(names)]


def _slug(name: str, otherwise: str) -> str:
    slug = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._-")[:40].strip("._-")
    return slug or otherwise


class PublishError(ValueError):
    """An output folder cannot be written (locked, full, read-only, or inside bookkeeping); the
    message is one line naming the folder and the fix."""


class Kept(Protocol):
    """What a checkpoint tells the publisher: its folder and how many units it keeps."""

    folder: Path

    def __len__(self) -> int: ...


class Publisher:
    """The output folder ``out`` of one command (``option`` names it in errors); a context
    manager: ``with Publisher(out) as publisher: ... publisher.publish(files, last=...)``."""

    def __init__(self, out: Path, option: str = "--out") -> None:
        self.out = Path(out)
        self.option = option
        self.bookkeeping = self.out / BOOKKEEPING
        self.kept: Kept | None = None
        self._lock: int | None = None
        self._created: list[Path] = []
        self._handover: Any = None

    # -- entering and leaving -------------------------------------------------------------------

    def __enter__(self) -> Publisher:
        refuse_inside_bookkeeping(self.out, self.option)
        if self.bookkeeping.exists() and not self.bookkeeping.is_dir():
            raise PublishError(
                f"{self.bookkeeping}: exists and is not a checkpoint folder; remove it"
            )
        try:
            self._make_out()
            self._take_lock()
            self._clear_stale()
        except OSError as error:
            self._leave()
            raise self._write_error(error) from None
        except BaseException:
            self._leave()
            raise
        self._handover = handover_folder(self.bookkeeping)
        self._handover.__enter__()
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if self._handover is not None:
            self._handover.__exit__(None, None, None)
        kept = len(self.kept) if self.kept is not None and error is not None else 0
        self._leave()
        if isinstance(error, OSError) and error.errno in WRITE_ERRORS:
            raise self._write_error(error) from None
        if isinstance(error, KeyboardInterrupt) and kept:
            how = "terminated" if isinstance(error, Terminated) else "interrupted"
            raise Interrupted(
                f"{how}; {kept} unit(s) are kept in {self.kept.folder}: run the same command "
                "again to resume"
            ) from None

    def keep(self, kept: Kept) -> None:
        """The checkpoint of this command (its units are what an interrupt leaves)."""
        self.kept = kept

    def _make_out(self) -> None:
        missing = []
        folder = self.out.absolute()
        while not folder.exists():
            missing.append(folder)
            folder = folder.parent
        self.out.mkdir(parents=True, exist_ok=True)
        self._created = missing  # deepest first

    def _take_lock(self) -> None:
        descriptor = os.open(self.out, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(descriptor)
            raise PublishError(
                f"{self.option} {self.out}: another im-drake command is writing into this folder; "
                f"wait for it to end, or give another {self.option}"
            ) from None
        self._lock = descriptor

    def _clear_stale(self) -> None:
        """What a killed command left in the bookkeeping: its scratch and hand-over folders."""
        if not self.bookkeeping.is_dir():
            return
        scratch = self.bookkeeping / SCRATCH
        if scratch.is_dir():
            shutil.rmtree(scratch)
        for stale in self.bookkeeping.glob(f"{HANDOVER_PREFIX}*"):
            shutil.rmtree(stale, ignore_errors=True)

    def _leave(self) -> None:
        """Clear the scratch and an empty bookkeeping folder and release the lock (only when this
        command holds it: a refused command touches nothing), then remove the folders entering
        created, while they are empty. Cleaning up never hides the command's own error."""
        if self._lock is not None:
            with contextlib.suppress(OSError):
                if (self.bookkeeping / SCRATCH).is_dir():
                    shutil.rmtree(self.bookkeeping / SCRATCH, ignore_errors=True)
            with contextlib.suppress(OSError):
                self.bookkeeping.rmdir()  # only when empty
            os.close(self._lock)
            self._lock = None
        for folder in self._created:  # deepest first, while empty
            try:
                folder.rmdir()
            except OSError:
                break

    def _write_error(self, error: OSError) -> PublishError:
        what = WRITE_ERRORS.get(error.errno or 0) or error.strerror or str(error)
        where = Path(error.filename) if error.filename else self.out
        folder = self.out if _inside(where, self.out) else where.parent
        return PublishError(
            f"{self.option} {self.out}: cannot write in {folder}: {what} ({error.strerror}); "
            "free space or choose a writable folder and run the same command again (no output "
            "was marked finished)"
        )

    # -- publishing -----------------------------------------------------------------------------

    def scratch(self) -> Path:
        """A fresh, empty scratch folder inside ``--out`` to write the outputs into."""
        scratch = self.bookkeeping / SCRATCH
        shutil.rmtree(scratch, ignore_errors=True)
        scratch.mkdir(parents=True)
        return scratch

    def publish(self, files: Sequence[Path], last: str, own: Iterable[str] = ()) -> list[Path]:
        """Rename ``files`` (written whole in :meth:`scratch`; files or folders) into ``--out``,
        ``last`` (the name of the file marking a finished run) last, and return their paths there.

        First the previous ``last`` is removed, and the files matching the ``own`` glob patterns
        (what this command writes) that this run does not write: ``--out`` never mixes two runs.
        Other files in ``--out`` are left alone.
        """
        names = {path.name for path in files}
        if last not in names:
            raise ValueError(f"publish: the mark {last!r} is not among the files {sorted(names)}")
        (self.out / last).unlink(missing_ok=True)
        for pattern in own:
            for stale in self.out.glob(pattern):
                if stale.name not in names and stale.name != BOOKKEEPING:
                    _remove(stale)
        written = []
        for path in sorted(files, key=lambda path: path.name == last):
            target = self.out / path.name
            if target.is_dir() and not target.is_symlink():
                old = path.with_name(f".old-{path.name}")
                os.replace(target, old)
                os.replace(path, target)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(path, target)
            written.append(target)
        _sync_folder(self.out)
        return written

    def write(self, write: Callable[[Path], Sequence[Path]], last: str) -> list[Path]:
        """``write(scratch)`` (it returns the files it wrote there), then :meth:`publish`."""
        return self.publish(write(self.scratch()), last)


def refuse_inside_bookkeeping(out: Path, option: str = "--out") -> None:
    """A :class:`PublishError` when ``out`` is (inside) a folder's :data:`BOOKKEEPING`: that
    folder's next command would delete it with its checkpoint."""
    resolved = Path(os.path.realpath(out))
    for folder in (resolved, *resolved.parents):
        if folder.name == BOOKKEEPING:
            raise PublishError(
                f"{option} {out}: is inside {folder}, the bookkeeping folder of a run in "
                f"{folder.parent} (removed with its checkpoint): give a folder outside it"
            )


def write_file(path: Path, write: Callable[[BinaryIO], object] | bytes) -> None:
    """Write ``path`` atomically: into a new temporary file beside it (``write(file)``, or the
    bytes), flushed to disk, then renamed over it (creating the folder). A reader sees the old file
    or the whole new one; a failure or a kill leaves the old file and at most a hidden ``.NAME.*``
    temporary (removed on failure)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    descriptor, temporary = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(descriptor, "wb") as file:
            if isinstance(write, bytes):
                file.write(write)
            else:
                write(file)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink()


def _inside(path: Path, folder: Path) -> bool:
    try:
        path.absolute().relative_to(folder.absolute())
    except ValueError:
        return False
    return True


def _sync_folder(folder: Path) -> None:
    """Flush ``folder``'s entries (the renames) to disk, where the system allows it."""
    try:
        descriptor = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(descriptor)
    except OSError:
        pass
    finally:
        os.close(descriptor)

"""Writing the files the analysis keeps (caches of Drake runs) so that none is left half-written."""

from __future__ import annotations

from pathlib import Path

from im_drake.publish import write_file


def write_atomically(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file beside it, flushed and renamed over it
    (creating the folder; :func:`im_drake.publish.write_file`, the one atomic write): a reader sees
    the old file or the whole new one, never a part."""
    write_file(path, data)

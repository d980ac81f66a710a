"""Reading the files a command is given (machine, prior, truth, scenario, learned summaries).

An input is opened only when it is a regular file, and read up to :data:`MAX_INPUT_BYTES`: a FIFO
would block the command for ever, a device such as ``/dev/zero`` would fill the memory. The file
is opened without blocking and checked on the opened descriptor (``fstat``), so a path swapped
between a check and the open cannot slip a special file through.
"""

from __future__ import annotations

import difflib
import os
import stat
from collections.abc import Sequence
from pathlib import Path

MAX_INPUT_BYTES = 64 * 2**20
"""The largest input file a command reads (64 MiB); a larger one is refused, naming the limit."""

_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def read_input(
    path: str | Path,
    what: str,
    error: type[Exception] = ValueError,
    limit: int = MAX_INPUT_BYTES,
) -> bytes:
    """The bytes of the regular file ``path`` (the command's ``what``, e.g. "machine file").

    Raises ``error`` (one line naming the file and the fix) when ``path`` is not a regular file,
    is larger than ``limit`` bytes, or cannot be read; :class:`FileNotFoundError` is re-raised as
    it is, for the caller to say what it looked for.
    """
    path = Path(path)
    flags = os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0)
    try:
        descriptor = os.open(path, flags)
    except FileNotFoundError:
        raise
    except OSError as failure:
        raise error(f"{path}: cannot read the {what} ({failure.strerror})") from None
    try:
        mode = os.fstat(descriptor).st_mode
        if not stat.S_ISREG(mode):
            kind = next((name for test, name in _KINDS if test(mode)), "a special file")
            raise error(f"{path}: is {kind}, not a regular file: give the {what} as a file")
        os.set_blocking(descriptor, True)
        chunks = []
        size = 0
        while size <= limit:
            chunk = os.read(descriptor, min(2**20, limit + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as failure:
        raise error(f"{path}: cannot read the {what} ({failure.strerror})") from None
    finally:
        os.close(descriptor)
    if size > limit:
        raise error(
            f"{path}: the {what} is larger than the limit of {limit / 2**20:g} MiB "
            f"(im_drake.inputs.MAX_INPUT_BYTES): give a smaller file"
        )
    return b"".join(chunks)


def read_text_input(
    path: str | Path, what: str, error: type[Exception] = ValueError, limit: int = MAX_INPUT_BYTES
) -> str:
    """:func:`read_input` decoded as UTF-8 (a :class:`UnicodeDecodeError` is re-raised)."""
    return read_input(path, what, error, limit).decode("utf-8")


def did_you_mean(key: str, known: Sequence[str]) -> str:
    """``"did you mean 'x'? "`` naming the known key closest to the unknown ``key`` (a typo), or
    ``""`` when none is close or ``key`` is known (a right name in the wrong place)."""
    if key in known:
        return ""
    close = difflib.get_close_matches(key, known, n=1)
    return f"did you mean {close[0]!r}? " if close else ""

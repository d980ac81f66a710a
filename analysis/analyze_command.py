"""The shape every case study's ``analyze`` command shares: the case study's analysis runs into
the output folder's scratch space with a checkpoint, its files are published with
``optimum.json`` last (killed while the files move in, the folder holds no ``optimum.json``
beside the checkpoint that resumes it), and the resumed units are reported."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Protocol, TypeVar

from im_drake.checkpoint import Checkpoint
from im_drake.cli import print_resumed
from im_drake.options import checkpoint
from im_drake.publish import Publisher


class Analysis(Protocol):
    def write(self, folder: Path) -> list[str]:
        """Write the analysis's files into ``folder``; their names, ``optimum.json`` last."""
        ...


A = TypeVar("A", bound=Analysis)


def analyze_into_out(
    arguments: argparse.Namespace,
    run: Callable[[Path, Checkpoint], A],
    finish: Callable[[A], None] | None = None,
) -> tuple[A, list[str]]:
    """``run(scratch, checkpoint)`` into ``--out``'s scratch space, its files published, then
    ``finish(analysis)`` (e.g. a table written elsewhere) before the checkpoint goes; the
    analysis and the names of the files published."""
    with Publisher(arguments.out) as publisher:
        kept = checkpoint(arguments, arguments.out)
        publisher.keep(kept)
        scratch = publisher.scratch()
        analysis = run(scratch, kept)
        written = analysis.write(scratch)
        publisher.publish([scratch / name for name in written], last="optimum.json")
        if finish is not None:
            finish(analysis)
        kept.remove()
    print_resumed(kept)
    return analysis, written

"""Another git revision's code, for the benchmarks that time it beside this worktree's
(``--against REV`` of bench_drake.py and bench_reactor.py)."""

from __future__ import annotations

import subprocess
import tarfile
from pathlib import Path


def extract(revision: str, into: Path) -> Path:
    """The tree of git revision ``revision`` of this repository, extracted under ``into``."""
    repository = Path(__file__).resolve().parent.parent
    archive = into / "tree.tar"
    with archive.open("wb") as stream:
        subprocess.run(
            ["git", "-C", str(repository), "archive", revision], stdout=stream, check=True
        )
    tree = into / "tree"
    with tarfile.open(archive) as tar:
        tar.extractall(tree, filter="data")
    return tree

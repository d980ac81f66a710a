"""Writing files (analysis.files): cache files are written whole or not at all."""

from __future__ import annotations

import pytest

from analysis.files import write_atomically


def test_writes_the_bytes_creating_the_folder_and_leaves_no_partial_file(tmp_path) -> None:
    path = tmp_path / "a" / "b" / "cache.pkl"
    write_atomically(path, b"\x00\x01data")
    assert path.read_bytes() == b"\x00\x01data"
    assert sorted(p.name for p in path.parent.iterdir()) == ["cache.pkl"]


def test_replaces_an_existing_file(tmp_path) -> None:
    path = tmp_path / "cache.json"
    path.write_bytes(b"old")
    write_atomically(path, b"new and longer")
    assert path.read_bytes() == b"new and longer"


def test_a_write_that_fails_leaves_the_old_file_whole(tmp_path, monkeypatch) -> None:
    path = tmp_path / "cache.json"
    path.write_bytes(b"old")

    def interrupted(descriptor: int) -> None:
        """The bytes are written, then flushing them to disk fails (a full disk)."""
        raise OSError("disk full")

    monkeypatch.setattr("im_drake.publish.os.fsync", interrupted)
    with pytest.raises(OSError, match="disk full"):
        write_atomically(path, b"new content")
    monkeypatch.undo()
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache.json"]  # no temporary left

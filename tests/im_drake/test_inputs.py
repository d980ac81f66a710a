"""Input files (im_drake.inputs): only a regular UTF-8 file within the size limit is read; anything
else (a FIFO, a device, a folder, a binary or an oversized file) is refused at once, in one line
naming the file."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from im_drake.cli import main
from im_drake.inputs import MAX_INPUT_BYTES, did_you_mean
from tests.im_drake.commands import assert_one_line_error, deadline, learn, machine_text, run


def test_a_binary_machine_file_is_named(tmp_path: Path, capsys) -> None:
    path = tmp_path / "latin1.toml"
    path.write_bytes(machine_text().replace('"move"', '"d\xe9placer"').encode("latin-1"))
    code, _, stderr = run(learn(path, tmp_path / "out"), capsys)
    assert_one_line_error(code, stderr, f"{path}: not a UTF-8 text file (byte 0xe9")
    assert not (tmp_path / "out").exists()


@pytest.fixture
def fifo(tmp_path: Path) -> Path:
    path = tmp_path / "fifo.toml"
    os.mkfifo(path)
    return path


def test_a_fifo_as_the_machine_file_is_refused_at_once(tmp_path: Path, fifo: Path, capsys) -> None:
    with deadline(20):
        code, _, stderr = run(learn(fifo, tmp_path / "out"), capsys)
    assert_one_line_error(code, stderr, f"{fifo}: is a FIFO, not a regular file")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("option", ["--prior", "--truth"])
def test_a_fifo_as_prior_or_truth_is_refused_at_once(
    tmp_path: Path, fifo: Path, capsys, option: str
) -> None:
    path = tmp_path / "m.toml"
    path.write_text(machine_text())
    argv = ["compare", str(path), "--runs", "2", "--iterations", "3", "--no-progress",
            "--out", str(tmp_path / "out"), option, str(fifo)]  # fmt: skip
    with deadline(20):
        code, _, stderr = run(argv, capsys)
    assert_one_line_error(code, stderr, f"{fifo}: is a FIFO, not a regular file")
    assert not (tmp_path / "out").exists()


@pytest.mark.drake
def test_a_fifo_as_the_scenario_is_refused_at_once(tmp_path: Path, fifo: Path, capsys) -> None:
    pytest.importorskip("pydrake")
    argv = learn(Path("grab-strut-drake"), tmp_path / "out", "--env", "drake", "--scenario", fifo)
    with deadline(20):
        code, _, stderr = run([str(a) for a in argv], capsys)
    assert_one_line_error(code, stderr, f"{fifo}: is a FIFO, not a regular file")
    assert not (tmp_path / "out").exists()


def test_a_device_or_a_folder_as_the_machine_file_is_refused(tmp_path: Path, capsys) -> None:
    with deadline(20):
        code, _, stderr = run(learn(Path("/dev/zero"), tmp_path / "out"), capsys)
    assert_one_line_error(code, stderr, "/dev/zero: is a character device, not a regular file")
    code, _, stderr = run(learn(tmp_path, tmp_path / "out"), capsys)
    assert_one_line_error(code, stderr, f"{tmp_path}: is a folder, not a regular file")
    assert not (tmp_path / "out").exists()


def test_a_machine_file_beyond_the_size_limit_is_refused_naming_it(tmp_path: Path, capsys) -> None:
    path = tmp_path / "big.toml"
    with path.open("wb") as file:  # sparse: no disk space taken
        file.truncate(MAX_INPUT_BYTES + 1)
    code, _, stderr = run(learn(path, tmp_path / "out"), capsys)
    assert_one_line_error(code, stderr, f"{path}: ", "larger than the limit of 64 MiB")
    assert not (tmp_path / "out").exists()
    path.write_text(machine_text())
    assert main(learn(path, tmp_path / "out")) == 0


def test_a_typo_is_answered_with_the_closest_known_key() -> None:
    known = ["cost", "reliability", "description"]
    assert did_you_mean("relability", known) == "did you mean 'reliability'? "
    assert did_you_mean("cots", known) == "did you mean 'cost'? "
    assert did_you_mean("colour", known) == ""  # nothing close
    assert did_you_mean("cost", known) == ""  # a right name in the wrong place

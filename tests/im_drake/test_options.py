"""The options' validators (im_drake.options): output folders and paths checked before any
work, by every command."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from im_drake.cli import main
from im_drake.machine_file import load_machine
from tests.im_drake.commands import assert_one_line_error, machine_text, run

MACHINE = load_machine()


# -- output folders ----------------------------------------------------------------------------


@pytest.mark.parametrize("case", ["file", "below-a-file", "unwritable"])
def test_learn_out_is_checked_before_any_work(tmp_path: Path, capsys, case: str) -> None:
    a_file = tmp_path / "file"
    a_file.write_text("x")
    out = {"file": a_file, "below-a-file": a_file / "out", "unwritable": Path("/proc/im-drake")}
    huge = ["--runs", "100000", "--iterations", "100000"]  # hours of work, were any done
    start = time.monotonic()
    code = main(["learn", "grab-strut", *huge, "--out", str(out[case]), "--no-progress"])
    assert time.monotonic() - start < 10
    error = capsys.readouterr().err
    assert code == 2 and error.count("\n") == 1 and f"--out {out[case]}" in error
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


@pytest.mark.parametrize(
    "argv",
    [
        ["reproduce", "--out", ""],
        ["learn", "", "--out", "run"],
        *(
            ["learn", "grab-strut", "--out", "run", option, ""]
            for option in ("--prior", "--scenario", "--out")
        ),
        ["compare", "", "--out", "run"],
        *(
            ["compare", "grab-strut", "--schemes", "fu", "--out", "run", option, ""]
            for option in ("--truth", "--prior", "--out")
        ),
        *(["analyze", option, ""] for option in ("--out", "--learned", "--cache")),
        *(["primitive", "e1", "PI", option, ""] for option in ("--scenario", "--out")),
        *(["report", option, ""] for option in ("--out", "--notebooks")),
        ["verify", ""],
        *(["verify", "grab-strut", option, ""] for option in ("--learned", "--out")),
        *(["replay", option, ""] for option in ("--out", "--scenario")),
    ],
)
def test_an_empty_path_is_an_error_not_the_current_folder(
    tmp_path: Path, capsys, monkeypatch, argv: list[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    code = main(argv)
    error = capsys.readouterr().err
    assert code == 2 and error.count("\n") == 1
    assert "the path is empty; give a file or folder path ('.' for the current folder)" in error
    assert list(tmp_path.iterdir()) == []


@pytest.mark.drake
def test_replay_out_is_checked_before_any_work(tmp_path: Path, capsys) -> None:
    code = main(["replay", "--out", str(tmp_path)])
    error = capsys.readouterr().err
    assert (
        code == 2 and error == f"im-drake: error: --out {tmp_path}: is a folder; give a file path\n"
    )


@pytest.mark.parametrize("command", ["learn", "compare", "verify"])
@pytest.mark.parametrize("option", ["--state", "--switch-to"])
def test_a_digit_that_is_not_an_ascii_digit_names_the_option(
    tmp_path: Path, capsys, command: str, option: str
) -> None:
    if command == "verify":
        pytest.importorskip("stormpy")
        if option == "--switch-to":
            pytest.skip("verify has no --switch-to")
    path = tmp_path / "m.toml"
    path.write_text(machine_text())
    argv = [command, str(path), "--out", str(tmp_path / "out"), option, "²"]
    if option == "--switch-to":
        argv += ["--switch-at", "2", "--iterations", "4"]
    code, _, stderr = run(argv, capsys)
    assert_one_line_error(code, stderr, f"{option}: unknown environment state '²' (known: 0 (on)")
    assert not (tmp_path / "out").exists()

"""Publishing output (im_drake.publish): one helper for every command, a lock on --out,
scratch space inside --out, write failures in one line, the mark of a finished run written last,
and nothing left behind after kill -9 but what resumes."""

from __future__ import annotations

import errno
import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.im_drake.commands import assert_one_line_error, learn, machine_text, run

ROOT = Path(__file__).resolve().parents[2]


def compare(path: Path | str, out: Path, *options: str) -> list[str]:
    return ["compare", str(path), "--runs", "4", "--iterations", "6", "--no-progress",
            "--out", str(out), *options]  # fmt: skip


def listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.fixture
def toy(tmp_path: Path) -> Path:
    path = tmp_path / "m.toml"
    path.write_text(machine_text())
    return path


# -- rows 4 and 5: file names of verify ---------------------------------------------------------


def test_file_stems_are_capped_distinct_and_keep_safe_names() -> None:
    from im_drake.publish import file_stems

    assert file_stems("grab", ["lights-on", "lights-off"]) == ["grab-lights-on", "grab-lights-off"]
    assert file_stems("m", ["s 0", "s_0"]) == ["m-0-s_0", "m-1-s_0"]
    assert file_stems("m", ["A", "a"]) == ["m-0-A", "m-1-a"]
    long = file_stems("x" * 10**5, ["y" * 300, "..", "é"])
    assert len(set(long)) == 3 and all(len(stem) <= 130 for stem in long)
    assert long[1].endswith("-1-state") and long[2].endswith("-2-state")


def verify(path: Path, out: Path, *options: str) -> list[str]:
    return ["verify", str(path), "--out", str(out), *options]


@pytest.mark.parametrize(
    ("name", "states"),
    [
        ("toy", '["s 0", "s_0"]'),
        ("toy", f'["{"s" * 300}", "off"]'),
        ("m" * 10**5, '["on", "off"]'),
    ],
    ids=["s 0 and s_0", "a state of 300 characters", "a machine name of 10^5 characters"],
)
def test_verify_writes_one_file_per_state_with_capped_distinct_names(
    tmp_path: Path, capsys, name: str, states: str
) -> None:
    pytest.importorskip("stormpy")
    path = tmp_path / "m.toml"
    path.write_text(machine_text(states=states).replace('name = "toy"', f'name = "{name}"'))
    out = tmp_path / "out"
    code, _, stderr = run(verify(path, out), capsys)
    assert code == 0, stderr
    report = json.loads((out / "verify.json").read_text())
    models = [record["prism"] for record in report["states"].values()]
    assert len(models) == 2 and len(set(models)) == 2
    assert all(len(model) <= 255 and (out / model).is_file() for model in models)
    assert listing(out) == sorted([*models, "pareto.png", "verify.json"])


# -- row 6: scratch space inside --out ---------------------------------------------------------


def rename_within(boundary: Path):
    """``os.replace`` as across a mount point at ``boundary``: a rename into it from outside
    fails with EXDEV."""
    original = os.replace

    def replace(source, target) -> None:
        inside = [Path(p).absolute().is_relative_to(boundary) for p in (source, target)]
        if inside[0] != inside[1]:
            raise OSError(errno.EXDEV, "Invalid cross-device link", str(source))
        original(source, target)

    return replace


@pytest.mark.parametrize("command", ["compare", "verify", "learn"])
def test_outputs_are_written_inside_out_so_a_mount_point_works(
    tmp_path: Path, capsys, monkeypatch, toy: Path, command: str
) -> None:
    if command == "verify":
        pytest.importorskip("stormpy")
    out = tmp_path / "mount"
    out.mkdir()
    monkeypatch.setattr("os.replace", rename_within(out))
    argv = {"compare": compare(toy, out), "verify": verify(toy, out), "learn": learn(toy, out)}
    code, _, stderr = run(argv[command], capsys)
    assert code == 0, stderr
    assert listing(tmp_path) == ["m.toml", "mount"]
    assert not (out / ".checkpoint").exists()


def mounted_tmpfs(folder: Path, size: str) -> bool:
    folder.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
        capture_output=True,
    )
    return done.returncode == 0


@pytest.fixture
def small_disk(tmp_path: Path):
    """A 1 MB tmpfs (skipped where mounting is not allowed)."""
    folder = tmp_path / "disk"
    if os.geteuid() != 0 or not mounted_tmpfs(folder, "1m"):
        pytest.skip("cannot mount a tmpfs here")
    yield folder
    subprocess.run(["umount", "-l", str(folder)], check=False)


def test_a_real_mount_point_and_a_real_full_disk(tmp_path: Path, capsys, small_disk: Path) -> None:
    out = small_disk / "out"
    code, _, stderr = run(compare("grab-strut", out), capsys)
    assert code == 0, stderr
    assert listing(out) == ["compare.csv", "compare.json", "compare.png"]
    full = small_disk / "full"
    argv = ["learn", "grab-strut", "--runs", "50", "--iterations", "400", "--keep-runs",
            "--no-progress", "--out", str(full)]  # fmt: skip
    code, _, stderr = run(argv, capsys)
    assert_one_line_error(code, stderr, f"--out {full}: cannot write in {full}: the disk is full")
    assert "summary.json" not in listing(full) if full.exists() else True


@pytest.fixture
def writable_in_read_only(tmp_path: Path):
    """A writable tmpfs mounted inside a read-only one (skipped where mounting is not allowed)."""
    parent = tmp_path / "ro"
    if os.geteuid() != 0 or not mounted_tmpfs(parent, "4m"):
        pytest.skip("cannot mount a tmpfs here")
    out = parent / "out"
    try:
        if not mounted_tmpfs(out, "4m"):
            pytest.skip("cannot mount a tmpfs here")
        subprocess.run(["mount", "-o", "remount,ro", str(parent)], check=True)
        yield out
    finally:
        subprocess.run(["umount", "-l", str(out)], check=False)
        subprocess.run(["umount", "-l", str(parent)], check=False)


@pytest.mark.parametrize("command", ["compare", "verify"])
def test_an_out_writable_inside_a_read_only_parent(
    tmp_path: Path, capsys, writable_in_read_only: Path, toy: Path, command: str
) -> None:
    if command == "verify":
        pytest.importorskip("stormpy")
    out = writable_in_read_only
    with pytest.raises(OSError):
        (out.parent / "probe").write_text("x")  # the parent is read-only
    argv = compare(toy, out) if command == "compare" else verify(toy, out)
    code, _, stderr = run(argv, capsys)
    assert code == 0, stderr
    assert {"compare": "compare.json", "verify": "verify.json"}[command] in listing(out)
    assert ".checkpoint" not in listing(out)


# -- row 7: nothing left behind after kill -9 --------------------------------------------------

KILLED_WHILE_WRITING = (
    "import os, signal, sys, im_drake.compare as c\n"
    "original = c.write_csv\n"
    "def killed(result, path):\n"
    "    original(result, path)\n"
    "    os.kill(os.getpid(), signal.SIGKILL)  # half the outputs written\n"
    "c.write_csv = killed\n"
    "from im_drake.cli import main; sys.exit(main(sys.argv[1:]))"
)


def test_compare_killed_while_writing_leaves_nothing_beside_out(tmp_path: Path) -> None:
    out = tmp_path / "out"
    environment = {**os.environ, "PYTHONPATH": str(ROOT)}
    argv = [sys.executable, "-c", KILLED_WHILE_WRITING, *compare("grab-strut", out)]
    killed = subprocess.run(argv, capture_output=True, text=True, env=environment, timeout=120)
    assert killed.returncode == -signal.SIGKILL
    assert listing(tmp_path) == ["out"]
    assert listing(out) == [".checkpoint"]  # the scratch, cleared by the next command
    done = subprocess.run(
        [sys.executable, "-m", "im_drake.cli", *compare("grab-strut", out)],
        capture_output=True,
        text=True,
        env=environment,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert listing(out) == ["compare.csv", "compare.json", "compare.png"]


SMALL_CHUNKS = (
    "import sys, im_drake.experiment as e; e.TABLE_CHUNK_RUNS = 20; "
    "from im_drake.cli import main; sys.exit(main(sys.argv[1:]))"
)
LONG_LEARN = ["learn", "grab-strut", "--runs", "800", "--iterations", "300", "--no-progress"]


def test_learn_on_two_workers_killed_leaves_no_temporary_folder(tmp_path: Path) -> None:
    temporary = tmp_path / "tmp"
    temporary.mkdir()
    out = tmp_path / "out"
    environment = {**os.environ, "PYTHONPATH": str(ROOT), "TMPDIR": str(temporary)}
    argv = [sys.executable, "-c", SMALL_CHUNKS, *LONG_LEARN, "--workers", "2", "--out", str(out)]
    process = subprocess.Popen(argv, env=environment, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while len(list((out / ".checkpoint").glob("unit-*.npz"))) < 3:
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.01)
    process.kill()
    process.communicate()
    assert listing(temporary) == []
    assert listing(out) == [".checkpoint"]
    assert all(p.name.startswith(("unit-", "fingerprint", "handover-", ".")) for p in
               (out / ".checkpoint").iterdir())  # fmt: skip
    done = subprocess.run(argv, env=environment, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "resumed:" in done.stdout
    assert listing(temporary) == [] and ".checkpoint" not in listing(out)


# -- row 8: write failures ---------------------------------------------------------------------


def full_disk(*arguments: object, **keywords: object) -> None:
    raise OSError(errno.ENOSPC, "No space left on device")


@pytest.mark.parametrize(
    ("command", "target"),
    [
        ("compare", "im_drake.compare.write_csv"),
        ("learn", "im_drake.results.write_curves"),
        ("learn", "im_drake.checkpoint.np.savez"),
    ],
)
def test_a_full_disk_is_one_line_naming_the_folder_and_nothing_looks_finished(
    tmp_path: Path, capsys, monkeypatch, toy: Path, command: str, target: str
) -> None:
    out = tmp_path / "out"
    if command == "learn":  # a finished run is there before
        assert run(learn(toy, out), capsys)[0] == 0
    monkeypatch.setattr(target, full_disk)
    argv = compare(toy, out) if command == "compare" else learn(toy, out, "--seed", "1")
    code, _, stderr = run(argv, capsys)
    assert_one_line_error(code, stderr, f"--out {out}: cannot write in {out}: the disk is full")
    if command == "compare":
        assert not out.exists()
    else:
        assert "summary.json" in listing(out)  # the earlier run's, whole
        summary = json.loads((out / "summary.json").read_text())
        assert summary["settings"]["seed"] == 0


def test_a_folder_that_refuses_writing_is_one_line(
    tmp_path: Path, capsys, monkeypatch, toy: Path
) -> None:
    def refused(*arguments: object, **keywords: object) -> None:
        raise PermissionError(errno.EACCES, "Permission denied", str(tmp_path / "out" / "x"))

    monkeypatch.setattr("im_drake.compare.write_csv", refused)
    code, _, stderr = run(compare(toy, tmp_path / "out"), capsys)
    assert_one_line_error(code, stderr, "cannot write in", "permission denied")
    assert not (tmp_path / "out").exists()


# -- row 9: a lock on --out --------------------------------------------------------------------


@pytest.mark.parametrize("command", ["learn", "compare", "reproduce"])
def test_a_second_command_on_a_locked_out_is_refused_before_any_work(
    tmp_path: Path, capsys, monkeypatch, toy: Path, command: str
) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "theirs.txt").write_text("the other run's")
    holder = os.open(out, os.O_RDONLY)
    fcntl.flock(holder, fcntl.LOCK_EX | fcntl.LOCK_NB)
    worked = []
    monkeypatch.setattr("im_drake.jobs.run_experiment", lambda *a, **k: worked.append(1))
    monkeypatch.setattr("im_drake.compare.compare", lambda *a, **k: worked.append(1))
    argv = {
        "learn": learn(toy, out),
        "compare": compare(toy, out),
        "reproduce": ["reproduce", "--runs", "2", "--iterations", "4", "--out", str(out)],
    }[command]
    try:
        code, _, stderr = run(argv, capsys)
    finally:
        os.close(holder)
    assert_one_line_error(
        code, stderr, f"--out {out}: another im-drake command is writing into this folder"
    )
    assert worked == [] and listing(out) == ["theirs.txt"]
    monkeypatch.undo()
    code, _, stderr = run(argv, capsys)
    assert code == 0, stderr  # once the lock is released


def test_two_learn_runs_on_one_out_the_second_refused(tmp_path: Path, toy: Path) -> None:
    out = tmp_path / "out"
    environment = {**os.environ, "PYTHONPATH": str(ROOT)}
    base = [sys.executable, "-m", "im_drake.cli", "learn", "grab-strut", "--runs", "200",
            "--iterations", "400", "--no-progress", "--out", str(out)]  # fmt: skip
    first = subprocess.Popen([*base, "--seed", "0"], env=environment, stderr=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)  # fmt: skip
    deadline = time.monotonic() + 60
    while not (out / ".checkpoint").exists():  # the first holds the lock and works
        assert first.poll() is None, first.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.01)
    second = subprocess.run([*base, "--seed", "1"], env=environment, capture_output=True,
                            text=True, timeout=60)  # fmt: skip
    _, first_error = first.communicate(timeout=300)
    assert first.returncode == 0, first_error
    assert second.returncode == 2 and second.stderr.count("\n") == 1, second.stderr
    assert "another im-drake command is writing into this folder" in second.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["settings"]["seed"] == 0


# -- row 14: bookkeeping folders; what an interrupt kept ---------------------------------------


@pytest.mark.parametrize("inside", [".checkpoint", ".checkpoint/deeper", ".checkpoint/output"])
def test_an_out_inside_another_runs_bookkeeping_is_refused(
    tmp_path: Path, capsys, toy: Path, inside: str
) -> None:
    nest = tmp_path / "nest"
    out = nest / inside
    code, _, stderr = run(learn(toy, out), capsys)
    assert_one_line_error(
        code, stderr, f"--out {out}: is inside {nest / '.checkpoint'}, the bookkeeping folder"
    )
    assert not nest.exists()
    from im_drake.publish import Publisher, PublishError

    with pytest.raises(PublishError, match="the bookkeeping folder"):
        Publisher(out).__enter__()


def test_an_interrupt_after_the_units_says_what_was_kept(
    tmp_path: Path, capsys, monkeypatch, toy: Path
) -> None:
    def interrupted(*arguments: object, **keywords: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr("im_drake.results.write_curves", interrupted)
    out = tmp_path / "out"
    code, _, stderr = run(learn(toy, out), capsys)
    assert code == 130 and stderr.count("\n") == 1, stderr
    assert stderr.startswith(f"im-drake: interrupted; 1 unit(s) are kept in {out / '.checkpoint'}")
    assert "nothing was written" not in stderr
    monkeypatch.undo()
    code, stdout, stderr = run(learn(toy, out), capsys)
    assert code == 0 and "resumed: 1 finished unit(s)" in stdout, stderr


# -- the publisher itself ----------------------------------------------------------------------


def test_publish_removes_the_old_mark_first_and_writes_the_new_one_last(
    tmp_path: Path, monkeypatch
) -> None:
    from im_drake.publish import Publisher

    out = tmp_path / "out"
    out.mkdir()
    for name, text in (("summary.json", "old"), ("curves-a.png", "old"), ("mine.txt", "user's")):
        (out / name).write_text(text)
    (out / "figures").mkdir()
    (out / "figures" / "old.png").write_text("old")
    moved: list[str] = []
    original = os.replace

    def replace(source, target) -> None:
        moved.append(Path(target).name)
        assert (Path(target).name == "summary.json") == (moved.count("summary.json") == 1)
        if Path(target).name != "summary.json":
            assert not (out / "summary.json").exists()  # never an old mark beside new files
        original(source, target)

    with Publisher(out) as publisher:
        scratch = publisher.scratch()
        assert scratch.parent == out / ".checkpoint"
        (scratch / "summary.json").write_text("new")
        (scratch / "curves.csv").write_text("new")
        (scratch / "figures").mkdir()
        (scratch / "figures" / "new.png").write_text("new")
        monkeypatch.setattr("im_drake.publish.os.replace", replace)
        files = [scratch / "summary.json", scratch / "curves.csv", scratch / "figures"]
        written = publisher.publish(files, last="summary.json", own=["curves-*.png"])
        monkeypatch.undo()
    assert [p.name for p in written][-1] == "summary.json" and moved[-1] == "summary.json"
    assert listing(out) == ["curves.csv", "figures", "mine.txt", "summary.json"]
    assert listing(out / "figures") == ["new.png"]
    assert (out / "summary.json").read_text() == "new"


def test_a_failed_publish_leaves_no_mark(tmp_path: Path, monkeypatch) -> None:
    from im_drake.publish import Publisher, PublishError

    out = tmp_path / "out"
    original = os.replace

    def full(source, target) -> None:
        if Path(target).name == "b.txt":
            raise OSError(errno.ENOSPC, "No space left on device", str(target))
        original(source, target)

    with pytest.raises(PublishError, match="the disk is full"):
        with Publisher(out) as publisher:
            scratch = publisher.scratch()
            for name in ("a.txt", "b.txt", "mark.json"):
                (scratch / name).write_text(name)
            monkeypatch.setattr("im_drake.publish.os.replace", full)
            publisher.publish([scratch / n for n in ("a.txt", "b.txt", "mark.json")], "mark.json")
    assert "mark.json" not in listing(out) and ".checkpoint" not in listing(out)

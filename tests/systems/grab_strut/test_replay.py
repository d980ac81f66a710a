"""Replays (systems.grab_strut.replay): one task recorded from Drake into a self-contained Meshcat
HTML file."""

import base64
import math
import re
from pathlib import Path

import pytest

from im_drake.cli import main
from im_drake.environment import Outcome
from im_drake.machine_file import load_machine
from systems.grab_strut.replay import (
    CARRIED_STRUT_PATH,
    DEFAULT_DESIGN,
    parse_design,
    record_episode,
    resolve_design,
)
from tests.im_drake.commands import assert_one_line_error, run

pytestmark = pytest.mark.drake

FRAMES_PER_SECOND = 64
"""Meshcat's default recording rate, the one :func:`record_episode` records at."""


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("replay") / "episode.html"
    return path, record_episode(path, seed=3, lights_state=0, design=DEFAULT_DESIGN)


def _embedded_commands(html: str) -> list[bytes]:
    """The msgpack commands StaticHtml inlines as ``fetch("data:...;base64,...")``."""
    return [
        base64.b64decode(data)
        for data in re.findall(r'fetch\("data:[^;"]*;base64,([A-Za-z0-9+/=]*)"\)', html)
    ]


def _key_frames(animation: bytes) -> list[int]:
    """Frame numbers of the animation's key frames: msgpack maps ``{"time": <uint>, ...}``."""
    frames = []
    for match in re.finditer(rb"\xa4time(?:([\x00-\x7f])|\xcc(.)|\xcd(..))", animation, re.S):
        (encoded,) = [group for group in match.groups() if group is not None]
        frames.append(int.from_bytes(encoded, "big"))
    return frames


def test_the_html_file_is_self_contained(recorded):
    path, _ = recorded
    html = path.read_text(encoding="utf-8")
    assert html.lstrip().startswith("<") and html.rstrip().endswith("</html>")
    assert "MeshCat.Viewer" in html  # meshcat's JavaScript is inlined...
    tags = re.findall(r"<(?:script|link|img|iframe)\b[^>]*>", html, re.I)
    assert tags and not [tag for tag in tags if re.search(r"\b(?:src|href)\s*=", tag, re.I)]
    fetched = re.findall(r'fetch\(\s*["\']([^"\']*)', html)
    assert fetched and all(url.startswith("data:") for url in fetched)  # ...and so is the scene


def test_the_html_file_holds_one_continuous_recording_of_the_task(recorded):
    path, replay = recorded
    animations = [c for c in _embedded_commands(path.read_text()) if b"set_animation" in c]
    assert len(animations) == 1
    (animation,) = animations
    for link in ("link1", "link6", "tool", "finger_left"):
        assert f"/drake/visualizer/puma560/{link}".encode() in animation
    assert f"/drake/{CARRIED_STRUT_PATH}".encode() in animation
    for before, after in zip(replay, replay[1:], strict=False):
        assert after.start >= before.start + before.duration
    end = replay[-1].start + replay[-1].duration
    frames = _key_frames(animation)
    assert min(frames) == 0
    assert max(frames) == math.floor(end * FRAMES_PER_SECOND)
    longest = max(entry.duration for entry in replay)
    assert end > longest + 1.0  # the primitives lie end to end, not on top of each other


def test_one_outcome_per_event_of_the_task(recorded):
    _, replay = recorded
    machine = load_machine()
    task, algorithms = resolve_design(machine, parse_design(DEFAULT_DESIGN, machine))
    assert str(task) == "e3 e4 e1 e2 e4 e1"
    assert [(entry.event, entry.algorithm) for entry in replay] == list(
        zip(task.events, algorithms, strict=True)
    )
    assert all(isinstance(entry.outcome, Outcome) for entry in replay)
    assert all(entry.duration == 0.0 for entry in replay if entry.event in ("e3", "e4"))


def test_a_design_string_parses_into_one_algorithm_per_event():
    assert parse_design(DEFAULT_DESIGN) == {"e3": "M0", "e1": "PI", "e2": "MSD4"}
    assert parse_design("e0 e4:Paul e1:PD e5") == {
        "e0": "rough-prior",
        "e4": "Paul",
        "e1": "PD",
        "e5": "PI",
    }


@pytest.mark.parametrize(
    ("design", "problem"),
    [
        ("", "empty design"),
        ("e3:M0 e1:PI", "add e2 or e5"),
        ("e1:PI e2:MSD4", "add e0 or e3"),
        ("e3:M9 e1:PI e2:MSD4", "'e3:M9': event 'e3' has no algorithm 'M9' (known: M0, M1)"),
        ("e7:M0 e1:PI e2:MSD4", "'e7:M0': unknown event 'e7'"),
        ("e3:M0 e1:PI e2:MSD4 e3:M1", "event 'e3' is given twice"),
        ("e3:M0 e1 e2:MSD4", "'e1': event 'e1' needs an algorithm (e1:PD, e1:PI)"),
        ("e3:M0:M1 e1:PI e2:MSD4", "'e3:M0:M1' is not of the form event:algorithm"),
        ("e3:M0 e0 e1:PI e2:MSD4", "no task of the grammar has exactly the events e0, e1, e2, e3"),
    ],
)
def test_a_bad_design_string_is_a_value_error_naming_the_problem(tmp_path, design, problem):
    path = tmp_path / "never.html"
    with pytest.raises(ValueError, match=re.escape(problem)):
        record_episode(path, seed=0, lights_state=0, design=design)
    assert not path.exists()


def test_the_command_line_records_a_replay(tmp_path, capsys):
    path = tmp_path / "lights_off.html"
    code = main(
        [
            "replay",
            "--out",
            str(path),
            "--seed",
            "1",
            "--state",
            "lights-off",
            "--design",
            "e0 e1:PD e5",
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert path.stat().st_size > 0
    assert printed.startswith("e0 e4 e1(PD) e5 e4 e1(PD)\n")
    assert printed.count("\n  e") == 6


@pytest.mark.parametrize("design", ["", "   "])
def test_replay_refuses_an_empty_design(tmp_path: Path, capsys, design: str) -> None:
    out = tmp_path / "episode.html"
    code, _, stderr = run(["replay", "--design", design, "--out", str(out)], capsys)
    assert_one_line_error(code, stderr, f"empty design {design!r}")
    assert not out.exists()

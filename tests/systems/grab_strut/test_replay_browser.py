"""The replay (systems.grab_strut.replay) as a user sees it: the HTML file opened offline in
headless Chromium."""

from __future__ import annotations

import numpy as np
import pytest

from systems.grab_strut.replay import (
    DEFAULT_DESIGN,
    MESHCAT_FOV_Y_RAD,
    VIEW_ASPECT,
    frame_view,
    record_episode,
)

pytestmark = pytest.mark.drake

SCENE_LOADED = (
    "() => window.viewer !== undefined && viewer.animator !== undefined"
    " && viewer.animator.duration > 0"
)
"""Meshcat's viewer exists and has loaded the recording (the scene's objects come before it)."""


def _canvas(page, pixels, tmp_path, name: str) -> np.ndarray:
    path = tmp_path / f"{name}.png"
    png = page.locator("canvas").first.screenshot(path=str(path))
    return pixels(png)


def _coloured(image: np.ndarray) -> float:
    """Fraction of strongly coloured pixels: the wooden table and the red strut (the background,
    the floor and the arm are grey)."""
    return float(np.mean(image.max(axis=2) - image.min(axis=2) > 60.0))


def test_the_replay_plays_offline_in_a_browser(tmp_path, offline_page, pixels):
    page, blocked = offline_page
    html = tmp_path / "episode.html"
    replay = record_episode(html, seed=3, lights_state=0, design=DEFAULT_DESIGN)
    end = replay[-1].start + replay[-1].duration

    page.goto(html.as_uri())
    page.wait_for_function(SCENE_LOADED, timeout=60_000)
    duration = page.evaluate("viewer.animator.duration")
    assert duration == pytest.approx(end, abs=0.05)

    page.add_style_tag(content=".dg { display: none !important; }")  # the controls, over the canvas
    page.evaluate("viewer.animator.pause(); viewer.animator.seek(0); viewer.set_dirty()")
    page.wait_for_timeout(500)
    start = _canvas(page, pixels, tmp_path, "replay-start")
    assert start.std() > 10.0  # not a blank canvas
    assert _coloured(start) > 0.005  # the table and the strut are drawn, not only a background
    top = start[: start.shape[0] // 3]
    assert np.mean(top.max(axis=2) < 70.0) > 0.001  # the dark ceiling cameras, in the upper third

    page.evaluate("viewer.animator.reset(); viewer.animator.play()")
    page.wait_for_function("viewer.animator.time > 1.0", timeout=30_000)
    page.evaluate("viewer.animator.pause()")
    played = page.evaluate("viewer.animator.time")
    assert 1.0 < played <= duration + 1e-6

    page.evaluate(f"viewer.animator.seek({duration / 2}); viewer.set_dirty()")
    page.wait_for_timeout(500)
    middle = _canvas(page, pixels, tmp_path, "replay-middle")
    assert np.abs(middle - start).max(axis=2).mean() > 0.5  # the arm has moved
    page.screenshot(path=str(tmp_path / "replay-page.png"))
    assert not blocked


class _CameraPose:
    """Stands in for Meshcat: keeps what SetCameraPose is given."""

    def SetCameraPose(self, camera_in_world, target_in_world) -> None:  # noqa: N802
        self.camera, self.target = np.asarray(camera_in_world), np.asarray(target_in_world)


def _view_angles(points: np.ndarray, camera: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``(n, 2)`` tangents (horizontal, vertical) of each point's direction from the camera."""
    forward = (target - camera) / np.linalg.norm(target - camera)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    offsets = points - camera
    depth = offsets @ forward
    assert np.all(depth > 0)
    return np.column_stack([offsets @ right / depth, offsets @ up / depth])


def test_the_default_view_fits_the_points_tightly():
    rng = np.random.default_rng(0)
    points = rng.uniform([-0.3, -0.5, 0.0], [0.9, 0.2, 2.4], size=(40, 3))
    meshcat = _CameraPose()
    frame_view(meshcat, points, margin=0.9)
    tangents = np.abs(_view_angles(points, meshcat.camera, meshcat.target))
    half_height = np.tan(0.5 * MESHCAT_FOV_Y_RAD)
    limits = np.array([half_height * VIEW_ASPECT, half_height])
    assert np.all(tangents <= limits * 0.9 + 1e-9)  # everything inside the view
    assert np.max(tangents / limits) == pytest.approx(0.9, abs=1e-6)  # and no farther than needed

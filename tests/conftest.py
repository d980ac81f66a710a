"""Shared fixtures: a headless system Chromium driven by Playwright, offline.

The browser is Debian's ``chromium`` (``.ci/run`` installs it); Playwright is pointed at it with
``executable_path`` (``playwright install`` would download browsers). Tests that need it are
skipped when either is missing.
"""

from __future__ import annotations

import io
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGUMENTS = ["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]
"""Root in a container needs no sandbox; WebGL runs on the software rasteriser (no GPU)."""


@pytest.fixture(scope="session")
def chromium() -> Iterator[object]:
    """A headless Chromium (Playwright ``Browser``) for the session."""
    sync_api = pytest.importorskip("playwright.sync_api")
    executable = CHROMIUM if CHROMIUM.exists() else shutil.which("chromium")
    if executable is None:
        pytest.skip("no system chromium (apt-get install chromium)")
    with sync_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=str(executable), headless=True, args=CHROMIUM_ARGUMENTS
        )
        yield browser
        browser.close()


@pytest.fixture
def offline_page(chromium) -> Iterator[tuple[object, list[str]]]:
    """A fresh page that may load only ``file:``, ``data:`` and ``blob:`` addresses; the second
    item lists every other address the page tried (each aborted)."""
    context = chromium.new_context(viewport={"width": 1000, "height": 700})
    page = context.new_page()
    blocked: list[str] = []

    def route(request_route) -> None:
        url = request_route.request.url
        if url.startswith(("file:", "data:", "blob:")):
            request_route.continue_()
        else:
            blocked.append(url)
            request_route.abort()

    page.route("**/*", route)
    yield page, blocked
    context.close()


def _pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)


@pytest.fixture
def pixels() -> Callable[[bytes], np.ndarray]:
    """Decode a PNG screenshot into an ``(height, width, 3)`` float array of RGB in [0, 255]."""
    return _pixels

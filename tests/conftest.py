"""What every test folder shares: the shipped machines as fixtures, Drake tests left out once when
pydrake is absent, and a headless system Chromium driven by Playwright, offline.

A test file that needs Drake says so with a module-level ``pytestmark = pytest.mark.drake`` (all of
``tests/systems``, and the analysis tests of the Drake scenario). Without pydrake those files are
not collected (they import Drake code at module level) and the report header says so once; a
single test marked ``drake`` in another file is skipped.

The browser is Debian's ``chromium`` (``.ci/run`` installs it); Playwright is pointed at it with
``executable_path`` (``playwright install`` would download browsers). Tests that need it are
skipped when either is missing.
"""

from __future__ import annotations

import ast
import importlib.util
import io
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from im_drake.machine import Machine
from im_drake.machine_file import load_machine

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGUMENTS = ["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]
"""Root in a container needs no sandbox; WebGL runs on the software rasteriser (no GPU)."""


HAVE_DRAKE = importlib.util.find_spec("pydrake") is not None
_left_out: list[Path] = []


@pytest.fixture(scope="module")
def grab_strut() -> Machine:
    """The paper's Grab-Strut machine (Table 1)."""
    return load_machine()


@pytest.fixture(scope="module")
def drake_table() -> Machine:
    """Grab-Strut with contexts (e2 and e5 keyed by the pose source: the prior, or stereo M0/M1)
    and the Drake Monte Carlo's reliabilities per pose source."""
    return load_machine("grab-strut-drake-table")


def marked_drake(path: Path) -> bool:
    """True when the test file assigns ``pytestmark`` a ``drake`` mark at module level."""
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.Assign) and any(
            isinstance(target, ast.Name) and target.id == "pytestmark" for target in node.targets
        ):
            return any(
                isinstance(part, ast.Attribute) and part.attr == "drake"
                for part in ast.walk(node.value)
            )
    return False


def pytest_ignore_collect(collection_path: Path, config: pytest.Config) -> bool | None:
    if (
        HAVE_DRAKE
        or collection_path.suffix != ".py"
        or not collection_path.name.startswith("test_")
    ):
        return None
    if marked_drake(collection_path):
        _left_out.append(collection_path)
        return True
    return None


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Without pydrake, a test marked ``drake`` in a file that is not (a Drake test among table
    tests, e.g. in test_execution.py) is skipped, not failed."""
    if HAVE_DRAKE:
        return
    skip = pytest.mark.skip(reason="needs pydrake (marked drake), which is not installed")
    for item in items:
        if item.get_closest_marker("drake") is not None:
            item.add_marker(skip)


def pytest_report_header(config: pytest.Config) -> str | None:
    if HAVE_DRAKE:
        return None
    return "pydrake is not installed: the Drake test files (marked drake) are skipped"


def pytest_terminal_summary(terminalreporter) -> None:
    if _left_out:
        names = ", ".join(sorted(path.name for path in _left_out))
        terminalreporter.write_line(
            f"SKIPPED {len(_left_out)} Drake test files (no pydrake): {names}"
        )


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

"""The report notebooks' Drake runs in cache files: the Monte Carlo
(analysis.grab_strut.reliability) and the learning runs (analysis.grab_strut.drake_learning)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from analysis.grab_strut import drake_learning
from analysis.grab_strut import reliability as grab_strut
from systems.grab_strut.primitives import PrimitiveCase

pytestmark = pytest.mark.drake

CASES = [PrimitiveCase("e3", "M0", 0, ""), PrimitiveCase("e4", "Paul", 1, "")]


def test_cache_is_reused_only_for_the_same_measurement(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cache = tmp_path / "monte-carlo.json"
    measured = grab_strut.measured_reliabilities(CASES, 4, seed=3, cache=cache)
    assert json.loads(cache.read_text())["fingerprint"]["trials"] == 4

    calls = []
    real = grab_strut.monte_carlo

    def counting(*args, **kwargs):
        calls.append(args[2])
        return real(*args, **kwargs)

    monkeypatch.setattr(grab_strut, "monte_carlo", counting)
    assert grab_strut.measured_reliabilities(CASES, 4, seed=3, cache=cache) == measured
    assert calls == []  # read from the cache
    other = grab_strut.measured_reliabilities(CASES, 5, seed=3, cache=cache)
    assert calls == [5]  # another measurement: measured again, and kept
    assert all(p.trials == 5 for p in other.values())
    assert json.loads(cache.read_text())["fingerprint"]["trials"] == 5
    assert not list(tmp_path.glob("*.partial"))


def test_learning_run_is_reused_only_for_the_same_experiment(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cache = tmp_path / "drake-learning-event.npz"
    first = drake_learning.drake_learning("event", 1, 2, seed=5, cache=cache)
    assert first.trajectories is not None and cache.is_file()

    calls = []
    real = drake_learning.run_experiment

    def counting(machine, settings, *args, **kwargs):
        calls.append(settings.iterations)
        return real(machine, settings, *args, **kwargs)

    monkeypatch.setattr(drake_learning, "run_experiment", counting)
    again = drake_learning.drake_learning("event", 1, 2, seed=5, cache=cache)
    assert calls == []
    np.testing.assert_array_equal(again.trajectories, first.trajectories)
    drake_learning.drake_learning("event", 1, 3, seed=5, cache=cache)
    assert calls == [3]

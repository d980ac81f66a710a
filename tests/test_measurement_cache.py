"""The report notebooks share one Drake Monte Carlo through a cache file."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("pydrake")

from analysis import grab_strut  # noqa: E402
from systems.primitives import PrimitiveCase  # noqa: E402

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

"""The reactor's Monte Carlo (analysis.reactor.measure): its cache read back only for the same
measurement."""

from __future__ import annotations

import json

import pytest

from systems.reactor.primitives import all_cases

pytestmark = pytest.mark.drake


def test_the_monte_carlo_cache_is_read_back_only_for_the_same_measurement(tmp_path) -> None:
    from analysis.reactor.measure import measured_reliabilities

    cases = [c for c in all_cases() if c.event == "estimate" and c.condition == "TC"][:2]
    cache = tmp_path / "mc.json"
    first = measured_reliabilities(cases, 2, seed=4, cache=cache)
    stored = json.loads(cache.read_text())
    stored["proportions"][0]["successes"] = 7  # a changed file shows it was read
    cache.write_text(json.dumps(stored))
    again = measured_reliabilities(cases, 2, seed=4, cache=cache)
    assert again[next(iter(again))].successes == 7 and list(again) == list(first)
    other = measured_reliabilities(cases, 2, seed=5, cache=cache)  # another seed: measured
    assert other[next(iter(other))].successes <= 2
    cache.write_text("not json")
    with pytest.raises(ValueError, match="not a reactor Monte Carlo cache"):
        measured_reliabilities(cases, 2, seed=4, cache=cache)

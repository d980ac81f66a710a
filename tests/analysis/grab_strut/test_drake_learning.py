"""The reports' Drake learning runs (analysis.grab_strut.drake_learning): their settings, and a
cache used only for the same run."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest

import analysis.grab_strut.drake_learning as drake_learning_module
from analysis.grab_strut.drake_learning import MACHINE_NAME, drake_learning, learning_settings
from im_drake import load_machine, run_experiment
from systems.grab_strut.environment import DrakeEnvironment

pytestmark = pytest.mark.drake


def test_the_lights_are_on_for_the_first_half_and_the_state_is_observed() -> None:
    settings = learning_settings("task", runs=3, iterations=10, seed=4)
    assert (settings.runs, settings.iterations, settings.seed) == (3, 10, 4)
    assert settings.observed and settings.coordination == "task"
    assert list(settings.schedule.states(10)) == [0] * 5 + [1] * 5


class _Recorder:
    """Stands in for run_experiment: records its calls, returns a table run of the same
    settings (a real result, cheap)."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def __call__(self, machine, settings, environment, **options):
        self.calls.append((machine.name, settings, environment, options))
        return run_experiment(load_machine("grab-strut-drake-table"), settings)


def test_a_cache_is_written_and_read_back_only_for_the_same_experiment(tmp_path, monkeypatch):
    recorder = _Recorder()
    monkeypatch.setattr(drake_learning_module, "run_experiment", recorder)
    cache = tmp_path / "runs" / "learning.npz"

    first = drake_learning("event", 2, 8, seed=1, workers=2, cache=cache)
    (name, settings, environment, options) = recorder.calls[0]
    assert (name, environment) == (MACHINE_NAME, DrakeEnvironment)
    assert settings == learning_settings("event", 2, 8, 1)
    assert options["workers"] == 2 and options["keep_trajectories"] is True
    assert cache.read_bytes()[:2] == b"PK"  # an npz archive: data, not a pickle

    again = drake_learning("event", 2, 8, seed=1, cache=cache)  # read back
    np.testing.assert_array_equal(again.mean, first.mean)
    np.testing.assert_array_equal(again.final, first.final)
    assert len(recorder.calls) == 1
    for other in (("task", 2, 8, 1), ("event", 3, 8, 1), ("event", 2, 10, 1), ("event", 2, 8, 2)):
        drake_learning(*other[:3], seed=other[3], cache=cache)  # not this experiment: run
    assert len(recorder.calls) == 5

    drake_learning("event", 2, 8, seed=1)  # no cache: always run
    assert len(recorder.calls) == 6


def test_a_short_run_in_drake(tmp_path) -> None:
    result = drake_learning("event", runs=1, iterations=2, seed=0, cache=tmp_path / "c.npz")
    assert result.machine.name == MACHINE_NAME
    assert result.trajectories is not None and result.trajectories.shape[0] == 2
    assert result.observations.sum() > 0  # Drake primitives were executed and observed
    again = drake_learning("event", runs=1, iterations=2, seed=0, cache=tmp_path / "c.npz")
    np.testing.assert_array_equal(again.trajectories, result.trajectories)


class _Planted:
    """A pickle that, when loaded, writes a marker file: it must never be loaded."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.write_text, (self.marker, "code ran"))


def test_learning_caches_are_data_never_code(tmp_path: Path) -> None:
    marker = tmp_path / "marker"
    foreign = tmp_path / "drake-learning-event.npz"
    foreign.write_bytes(pickle.dumps({"fingerprint": {}, "result": _Planted(marker)}))
    with pytest.raises(ValueError, match="not a learning-run cache of im-drake") as raised:
        drake_learning("event", 1, 2, cache=foreign)
    assert str(foreign) in str(raised.value) and not marker.exists()
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(ValueError, match="corrupt.npz: not a learning-run cache"):
        drake_learning("event", 1, 2, cache=corrupt)

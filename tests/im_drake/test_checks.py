"""Tests that notice (issue 24, item 3, the parts outside the learner engine): checks whose deletion
no other test noticed, and statistics pinned to values computed by hand."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from im_drake.checkpoint import Checkpoint
from im_drake.compare import _mean_se, wilson
from im_drake.experiment import ExperimentSettings, run_experiment
from im_drake.machine import MachineError
from im_drake.machine_file import load_machine, parse_machine
from tests.im_drake.commands import assert_one_line_error, learn, machine_text, run

DATA = Path(__file__).parent / "data"

# -- validation checks, each refused by its own message ----------------------------------------


@pytest.mark.parametrize("states", ['["on", "on"]', '["a", "b", "a"]'])
def test_duplicate_state_names_are_refused(states: str) -> None:
    with pytest.raises(MachineError, match=r"\[machine.states\] state names must be distinct"):
        parse_machine(machine_text(states=states, reliability=_per_state(states)))


def _per_state(states: str) -> str:
    return "[" + ", ".join(["0.9"] * (states.count(",") + 1)) + "]"


@pytest.mark.parametrize("states", ['["", "off"]', '["on", "   "]', '["\\t"]'])
def test_blank_state_names_are_refused(states: str) -> None:
    with pytest.raises(MachineError, match=r"\[machine.states\] must be a non-empty list of state"):
        parse_machine(machine_text(states=states, reliability=_per_state(states)))


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ('name = "toy"', 'name = "   "', "[machine] 'name' must be a non-empty string"),
        ('name = "toy"', 'name = ""', "[machine] 'name' must be a non-empty string"),
        ('start = "S"', 'start = " "', "[grammar] 'start' must be a non-empty string"),
    ],
)
def test_blank_machine_and_start_names_are_refused(old: str, new: str, key: str) -> None:
    with pytest.raises(MachineError, match=re.escape(key)):
        parse_machine(machine_text().replace(old, new))


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        ({"rho": "nan"}, "[machine.rho] the value must be a finite number, got nan"),
        ({"cost": "nan"}, "[events.e1.algorithms.A.cost] the value must be a finite number"),
        ({"reliability": "[nan, 0.5]"}, "each reliability must be a finite number, got nan"),
        ({"reliability": "[0.5, inf]"}, "each reliability must be a finite number, got inf"),
    ],
)
def test_non_finite_numbers_are_refused_as_such(overrides: dict[str, str], key: str) -> None:
    """nan passes every comparison (``nan < 0`` and ``nan > 1e6`` are both false): only the
    finiteness check refuses a rho or a cost of nan."""
    with pytest.raises(MachineError, match=re.escape(key)):
        parse_machine(machine_text(**overrides))


def test_a_production_probability_of_nan_is_refused_as_such() -> None:
    text = machine_text().replace("p = 1.0", "p = nan")
    with pytest.raises(MachineError, match=r"production 0 \(S -> e1\): 'p' must be a finite"):
        parse_machine(text)


@pytest.mark.parametrize("state", [2, -1, 5, True, 1.0, "2"])
def test_the_state_index_is_bounded_and_whole(state: object) -> None:
    machine = parse_machine(machine_text())
    assert [machine.state_index(s) for s in (0, 1, "on", "off")] == [0, 1, 0, 1]
    with pytest.raises(MachineError, match=r"unknown environment state .* \(known: 0 \(on\)"):
        machine.state_index(state)  # type: ignore[arg-type]


def test_a_schedule_state_beyond_the_machine_is_refused_before_learning() -> None:
    from im_drake.experiment import Schedule

    machine = parse_machine(machine_text())
    settings = ExperimentSettings(runs=1, iterations=4, schedule=Schedule.switch(0, 2, at=2))
    with pytest.raises(MachineError, match="unknown environment state 2"):
        run_experiment(machine, settings)


# -- --prior-strength --------------------------------------------------------------------------


@pytest.mark.parametrize("strength", ["-1", "-0.5", "nan", "inf"])
def test_a_negative_or_non_finite_prior_strength_is_one_line(
    tmp_path: Path, capsys, strength: str
) -> None:
    path = tmp_path / "m.toml"
    path.write_text(machine_text())
    prior = tmp_path / "prior.toml"
    prior.write_text("[e1.A]\nreliability = [0.9, 0.8]\n")
    out = tmp_path / "out"
    argv = learn(path, out, "--prior", str(prior), "--prior-strength", strength)
    code, _, stderr = run(argv, capsys)
    assert_one_line_error(code, stderr, "--prior-strength must be a finite number >= 0, got")
    assert not out.exists()
    code, _, stderr = run(learn(path, out, "--prior", str(prior), "--prior-strength", "0"), capsys)
    assert code == 0, stderr  # zero pseudo-observations: the bound itself


# -- statistics pinned to known values ---------------------------------------------------------


def test_wilson_intervals_are_the_textbook_values() -> None:
    """Wilson score intervals at 95% (z = 1.959964), from the formula (p + z^2/2n -/+
    z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n): 7/10 -> (0.396778, 0.892209), 0/10 ->
    (0, 0.277533), 10/10 -> (0.722467, 1), 50/100 -> (0.403832, 0.596168)."""
    low, high = wilson(np.array([7, 0, 10]), 10)
    np.testing.assert_allclose(low, [0.396778, 0.0, 0.722467], atol=1e-6)
    np.testing.assert_allclose(high, [0.892209, 0.277533, 1.0], atol=1e-6)
    low, high = wilson(np.array([50]), 100)
    np.testing.assert_allclose([low[0], high[0]], [0.403832, 0.596168], atol=1e-6)
    low, high = wilson(np.array([7]), 10, confidence=0.5)
    z = 0.6744897501960817
    centre = (0.7 + z**2 / 20) / (1 + z**2 / 10)
    half = z * math.sqrt(0.7 * 0.3 / 10 + z**2 / 400) / (1 + z**2 / 10)
    np.testing.assert_allclose([low[0], high[0]], [centre - half, centre + half], atol=1e-9)


def test_monte_carlo_intervals_are_the_same_wilson_values() -> None:
    Proportion = pytest.importorskip("analysis.monte_carlo").Proportion

    assert Proportion(7, 10).interval() == pytest.approx((0.396778, 0.892209), abs=1e-6)
    assert Proportion(0, 10).interval() == pytest.approx((0.0, 0.277533), abs=1e-6)
    assert Proportion(0, 0).interval() == (0.0, 1.0)


def test_standard_errors_are_the_sample_deviation_over_root_n() -> None:
    mean, se = _mean_se(np.array([[1.0, 2.0, 3.0, 4.0], [5.0, 5.0, 5.0, 5.0]]))
    np.testing.assert_allclose(mean, [2.5, 5.0])
    np.testing.assert_allclose(se, [math.sqrt(5.0 / 3.0) / 2.0, 0.0])  # s = sqrt(5/3), n = 4
    _, single = _mean_se(np.array([[3.0]]))
    assert np.isnan(single).all()


def test_experiment_standard_errors_match_the_runs_they_summarise() -> None:
    """result.se, from sums and sums of squares over runs, equals the sample standard deviation
    (ddof 1) over root n of the kept trajectories; one run has none (nan)."""
    machine = load_machine()
    settings = ExperimentSettings(runs=7, iterations=5, seed=3)
    result = run_experiment(machine, settings, keep_trajectories=True)
    runs = result.trajectories
    np.testing.assert_allclose(result.mean, runs.mean(axis=-1), atol=1e-12)
    expected = runs.std(axis=-1, ddof=1) / math.sqrt(7)
    np.testing.assert_allclose(result.se, expected, atol=1e-9)
    assert result.se.max() > 0.0
    one = run_experiment(machine, ExperimentSettings(runs=1, iterations=2))
    assert np.isnan(one.se).all()


# -- the checkpoint fingerprint tells contexts apart -------------------------------------------


def test_a_checkpoint_of_another_context_is_refused(tmp_path: Path, capsys, monkeypatch) -> None:
    """The same machine but for its context (pooled, or its values swapped) is another run: its
    kept units are not resumed."""
    text = (DATA / "toy-context.toml").read_text()
    variants = {
        "declared": text,
        "pooled": text.replace(
            'values = { after-a = ["a"], after-b = ["b"] }',
            'values = { after-a = ["a"], after-b = ["b"] }\n'
            'learn = { both = ["after-a", "after-b"] }',
        ),
        "swapped": text.replace(
            'values = { after-a = ["a"], after-b = ["b"] }',
            'values = { after-a = ["b"], after-b = ["a"] }',
        ),
    }
    machines = {name: parse_machine(variant) for name, variant in variants.items()}
    assert machines["declared"].events[2].context != machines["pooled"].events[2].context
    out = tmp_path / "out"
    path = tmp_path / "m.toml"
    path.write_text(variants["declared"])
    with monkeypatch.context() as keep:
        keep.setattr(Checkpoint, "remove", lambda self: None)
        code, _, stderr = run(learn(path, out), capsys)
        assert code == 0, stderr
    for name in ("pooled", "swapped"):
        path.write_text(variants[name])
        code, _, stderr = run(learn(path, out), capsys)
        assert_one_line_error(code, stderr, "holds the checkpoint of another run", "machine")
    path.write_text(variants["declared"])
    code, stdout, stderr = run(learn(path, out), capsys)
    assert code == 0 and "resumed: 1 finished unit(s)" in stdout, stderr


def test_phase_reports_are_computed_once_per_result(monkeypatch) -> None:
    from im_drake import results

    machine = load_machine()
    result = run_experiment(machine, ExperimentSettings.paper(runs=2, iterations=4))
    calls = []
    original = results.learned_probabilities
    monkeypatch.setattr(
        results, "learned_probabilities", lambda *a: calls.append(1) or original(*a)
    )
    first = results.phase_reports(result)
    assert results.phase_reports(result) == first and len(calls) == 2  # two phases, once each
    other = run_experiment(machine, ExperimentSettings.paper(runs=2, iterations=4, seed=1))
    results.phase_reports(other)
    assert len(calls) == 4

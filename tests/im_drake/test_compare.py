"""`im-drake compare` end to end, the shared environment numbers, `learn --scheme/--prior`, and
model-informed priors (files, errors, and a robust prior that recovers from a wrong model)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from im_drake.cli import main
from im_drake.compare import CSV_COLUMNS, CompareSettings, _mean_se, compare, wilson
from im_drake.design import enumerate_designs
from im_drake.environment import TableEnvironment
from im_drake.machine import MachineError
from im_drake.machine_file import load_machine
from im_drake.priors import MAX_STRENGTH, MIN_STRENGTH, load_prior, strength_from_bound

TABLE = "grab-strut-drake-table"


def test_compare_writes_its_csv_figure_and_summary_and_prints_a_table(
    tmp_path: Path, capsys
) -> None:
    out = tmp_path / "cmp"
    code = main(
        [
            "compare", TABLE, "--schemes", "fu@event,thompson,pursuit:gain=0.1", "--runs", "20",
            "--iterations", "60", "--switch-at", "30", "--observed", "--at", "10",
            "--out", str(out), "--no-progress",
        ]
    )  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    assert "J* lights-on: 0.5698  e3(M0) e4 e1(PI) e2(MSD4) e4 e1(PI)" in printed
    assert "J* lights-off: 0.6100  e0 e4 e1(PI) e2(MSD1) e4 e1(PI)" in printed
    for iteration in ("10", "30", "60"):
        assert any(line.split()[:1] == [iteration] for line in printed.splitlines())
    with (out / "compare.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert len(rows) == 3 * 60
    assert {r["scheme"] for r in rows} == {"fu@event", "thompson", "pursuit:gain=0.1"}
    for scheme in ("fu@event", "thompson"):
        mine = [r for r in rows if r["scheme"] == scheme]
        assert [r["state"] for r in mine[29:31]] == ["lights-on", "lights-off"]
        assert all(0.0 <= float(r["within_low"]) <= float(r["within"]) <= 1.0 for r in mine)
        assert all(float(r["gap"]) >= -1e-9 for r in mine)  # J* is the optimum
        regret = [float(r["regret"]) for r in mine]
        assert regret == sorted(regret)
    summary = json.loads((out / "compare.json").read_text())
    assert summary["optimum"]["lights-on"]["J"] == pytest.approx(0.5698)
    assert all(sum(c.values()) == 20 for c in summary["final designs"].values())
    assert (out / "compare.png").stat().st_size > 10_000


def test_every_scheme_sees_the_same_environment_numbers() -> None:
    machine = load_machine(TABLE)
    alone = compare(machine, CompareSettings(schemes=("thompson",), runs=30, iterations=50, seed=2))
    pair = compare(
        machine, CompareSettings(schemes=("thompson", "fu"), runs=30, iterations=50, seed=2)
    )
    np.testing.assert_array_equal(alone.curves[0].gap, pair.curves[0].gap)
    np.testing.assert_array_equal(alone.curves[0].within, pair.curves[0].within)
    other_seed = compare(
        machine, CompareSettings(schemes=("thompson",), runs=30, iterations=50, seed=3)
    )
    assert not np.array_equal(alone.curves[0].gap, other_seed.curves[0].gap)


def test_compare_records_the_design_each_run_ends_at() -> None:
    machine = load_machine(TABLE)
    settings = CompareSettings(
        schemes=("thompson", "fu@event"),
        runs=40,
        iterations=120,
        schedule=((1, 0), (61, 1)),
        observed=True,
        seed=1,
    )
    result = compare(machine, settings)
    objective = {d.label: d.objective for d in enumerate_designs(machine, 1)}  # the last state
    j_star = result.optimum[1].objective
    for curves in result.curves:
        assert len(curves.final_designs) == 40
        assert sum(curves.final_counts().values()) == 40
        counts = list(curves.final_counts().values())
        assert counts == sorted(counts, reverse=True)
        missed = curves.final_counts(missed=True)
        assert sum(missed.values()) == int((~curves.within[-1]).sum())
        for label, at_optimum in zip(curves.final_designs, curves.within[-1], strict=True):
            assert (objective[label] <= j_star + 0.01) == at_optimum
    assert 0 < sum(result.curves[1].final_counts(missed=True).values()) < 40


def test_a_comparison_against_an_environment_gives_the_same_numbers_on_any_worker_count() -> None:
    machine = load_machine()
    settings = CompareSettings(schemes=("fu", "thompson"), runs=4, iterations=40, seed=5)

    def curves(workers: int) -> list[np.ndarray]:
        result = compare(machine, settings, environment=TableEnvironment, workers=workers)
        assert result.environment == "TableEnvironment"
        assert all(len(c.final_designs) == 4 for c in result.curves)
        return [part for c in result.curves for part in (c.within, c.gap, c.final_designs)]

    serial, pool = curves(1), curves(2)
    assert all(np.array_equal(a, b) for a, b in zip(serial, pool, strict=True))
    assert serial[0].shape == (40, 4)  # [iteration, run]
    other = compare(
        machine,
        CompareSettings(schemes=("fu",), runs=4, iterations=40, seed=6),
        environment=TableEnvironment,
    )
    assert not np.array_equal(other.curves[0].gap, serial[1])  # the seed drives the episodes
    # A scheme's runs do not depend on the other schemes compared (notebook 03 caches each alone).
    alone = compare(
        machine,
        CompareSettings(schemes=("thompson",), runs=4, iterations=40, seed=5),
        environment=TableEnvironment,
    )
    np.testing.assert_array_equal(alone.curves[0].gap, serial[4])
    assert alone.curves[0].final_designs == serial[5]


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["--schemes", "ts"], "--schemes: unknown scheme 'ts'"),
        (["--schemes", "thompson:speed=2"], "unknown parameter 'speed'"),
        (["--schemes", "thompson@tasks"], "unknown keying 'tasks'"),
        (["--schemes", "thompson,thompson"], "a scheme is named twice"),
        (["--schemes", "thompson:base=1,trust=1"], "separated by ';'"),
        (["--schemes", "thompson;base=2"], "write ':' after the scheme name (thompson:base=2)"),
        (["--schemes", "fu,escb:c=-1"], "--schemes: escb: c must be in [0, 10]"),
        (["--iterations", "10000000000"], "10000000000 iterations need about"),
        (["--switch-at", "50"], "--switch-at 50 must be below --iterations 50"),
        (["--truth", "grab-strut"], "must have the same events, algorithms, contexts and grammar"),
        (
            ["--truth", "grab-strut-drake"],
            "J* needs a reliability for every algorithm (and context value); missing at "
            "events.e0.algorithms.rough-prior, events.e1.algorithms.PD, events.e1.algorithms.PI "
            "and 8 more",
        ),
        (["--prior-strength", "5"], "--prior-strength needs --prior FILE"),
        (["--at", "x"], "--at: give iterations as T1,T2,..."),
    ],
)
def test_compare_refuses_bad_input_in_one_line_and_writes_nothing(
    tmp_path: Path, capsys, arguments: list[str], message: str
) -> None:
    out = tmp_path / "cmp"
    argv = ["compare", TABLE, "--runs", "5", "--iterations", "50", "--out", str(out)]
    assert main(argv + arguments + ["--no-progress"]) == 2
    error = capsys.readouterr().err
    assert message in error
    assert error.count("\n") == 1
    assert not out.exists()


def test_the_table_environment_names_the_first_algorithms_without_reliabilities() -> None:
    with pytest.raises(
        MachineError, match=r"missing at events\.e0\.algorithms\.rough-prior, .* and 8 more$"
    ):
        TableEnvironment(load_machine("grab-strut-drake"))


def test_learn_takes_a_scheme_and_a_prior_and_records_context_keyed_automata(
    tmp_path: Path, capsys
) -> None:
    prior = tmp_path / "prior.toml"
    prior.write_text(
        "strength = 30\n[e2.MSD4]\nreliability = { prior = [0.4, 0.4], M0 = [0.9, 0.9], "
        "M1 = [0.9, 0.9] }\n"
    )
    out = tmp_path / "run"
    argv = ["learn", TABLE, "--runs", "4", "--iterations", "20", "--observed"]
    argv += ["--scheme", "thompson", "--prior", str(prior), "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["settings"]["scheme"] == "thompson"
    assert summary["settings"]["coordination"] == "context"
    assert summary["settings"]["prior"] == str(prior)
    decisions = {row["decision"] for row in summary["final"]["lights-on"]}
    assert {"e2 [prior]", "e2 [stereo]", "e5 [stereo]", "S"} <= decisions
    learned = summary["learned_reliability"]["lights-on"]
    stereo = next(r for r in learned if r["key"] == "stereo" and r["algorithm"] == "MSD4")
    assert stereo["event"] == "e2"
    with (out / "curves.csv").open() as handle:
        assert any(row["decision"] == "e2 [stereo]" for row in csv.DictReader(handle))


def test_prior_files_are_read_from_an_agreement_table_or_toml(tmp_path: Path) -> None:
    machine = load_machine(TABLE)
    table = tmp_path / "agreement.csv"
    table.write_text(
        "event,algorithm,state,condition,model_point,model_bound,note\n"
        "e2,MSD4,lights-on,M0,0.9469,0.6459,x\n"
        "e1,PI,lights-off,,1.0,1.0,\n"
        "e3,M1,lights-on,,0.94,0.90,\n"
    )
    belief = load_prior(table, machine)
    assert belief.reliability[("e2", "MSD4", 0, "M0")] == pytest.approx(0.9469)
    assert belief.strength[("e2", "MSD4", 0, "M0")] == pytest.approx(
        strength_from_bound(0.9469, 0.6459)
    )
    assert belief.strength[("e1", "PI", 1, "")] == 20.0  # no gap: the default
    assert load_prior(table, machine, strength=7.0).strength[("e3", "M1", 0, "")] == 7.0
    toml = tmp_path / "prior.toml"
    toml.write_text("[e1.PD]\nreliability = [0.8, 0.9]\nstrength = 4\n")
    belief = load_prior(toml, machine)
    assert belief.reliability[("e1", "PD", 1, "")] == 0.9
    assert belief.strength[("e1", "PD", 0, "")] == 4.0


def test_strength_from_a_bound_is_clipped_and_shrinks_with_the_gap() -> None:
    assert strength_from_bound(0.9, 0.5) < strength_from_bound(0.9, 0.8)
    assert strength_from_bound(0.5, 0.0) == MIN_STRENGTH
    assert strength_from_bound(0.6, 0.5999) == MAX_STRENGTH
    # sigma = 0.05: n = 0.9 * 0.1 / 0.0025 - 2 = 34
    assert strength_from_bound(0.9, 0.8) == pytest.approx(34.0)


@pytest.mark.parametrize(
    ("text", "name", "message"),
    [
        ("event,algorithm\ne2,MSD4\n", "a.csv", "not an agreement table: missing column"),
        (
            "event,algorithm,state,condition,model_point\ne9,X,lights-on,,0.5\n",
            "a.csv",
            "line 2: unknown event 'e9'",
        ),
        (
            "event,algorithm,state,condition,model_point\ne2,MSD4,lights-on,M0,1.4\n",
            "a.csv",
            "reliability '1.4' is outside [0, 1]",
        ),
        (
            "event,algorithm,state,condition,model_point\ne2,MSD4,lights-on,M7,0.4\n",
            "a.csv",
            "e2 has no context value 'M7'",
        ),
        ("[e2.MSD9]\nreliability = [0.5, 0.5]\n", "p.toml", "has no algorithm 'MSD9'"),
        ("[e1.PD]\nreliability = [0.5]\n", "p.toml", "give a list of 2 reliabilities"),
        ("[e1.PD]\nreliability = [0.5, 0.5]\nweight = 2\n", "p.toml", "unknown key(s) weight"),
        (
            "[e1.PD]\nreliabilty = [0.5, 0.5]\n",
            "p.toml",
            "unknown key(s) reliabilty: did you mean 'reliability'?",
        ),
        (
            "[e1.PD]\nreliability = { prior = [0.5, 0.5] }\n",
            "p.toml",
            "e1 has no context in 'grab-strut-drake-table', so give its reliability as one list "
            "of 2 reliabilities",
        ),
        (
            "event,algorithm,state,condition,model_point\ne1,PI,lights-on,M0,0.9\n",
            "a.csv",
            "line 2: e1 has no context in 'grab-strut-drake-table', so its condition must be "
            "empty, got 'M0'",
        ),
        (
            "event,algorithm,state,condition,model_point\ne2,MSD4,lights-on,prio,0.4\n",
            "a.csv",
            "e2 has no context value 'prio': did you mean 'prior'?",
        ),
        ("[e22.PD]\nreliability = [0.5, 0.5]\n", "p.toml", "unknown event 'e22': did you mean"),
        (
            "[e2.MSD5]\nreliability = [0.5, 0.5]\n",
            "p.toml",
            "has no algorithm 'MSD5': did you mean 'MSD4'?",
        ),
        ("strenght = 4\n", "p.toml", "'strenght' is not a table: did you mean 'strength'?"),
        ("e1 = 0.5\n", "p.toml", "'e1' is not a table: (a prior file holds 'strength' and one"),
        ("strength = -1\n", "p.toml", "strength must be a number >= 0"),
        ("[e1.PD\n", "p.toml", "not valid TOML"),
    ],
)
def test_a_bad_prior_file_is_one_clear_error(
    tmp_path: Path, capsys, text: str, name: str, message: str
) -> None:
    path = tmp_path / name
    path.write_text(text)
    out = tmp_path / "run"
    argv = ["learn", TABLE, "--runs", "2", "--iterations", "3", "--prior", str(path)]
    assert main(argv + ["--out", str(out), "--no-progress"]) == 2
    error = capsys.readouterr().err
    assert message in error and str(path) in error
    assert not out.exists()


def test_a_robust_prior_recovers_from_a_wrong_model_and_a_blind_one_does_not(
    tmp_path: Path,
) -> None:
    """A model that reverses MSD4 and MSD1 after stereo, 200 pseudo-observations strong: with
    trust < 1 the outcomes move the weight to the uninformed prior part and the learner finds
    MSD4; trusting the model blindly (trust = 1), it does not within the same iterations."""
    machine = load_machine(TABLE)
    wrong = tmp_path / "wrong.toml"
    wrong.write_text(
        "[e2.MSD4]\nreliability = { prior = [0.36, 0.35], M0 = [0.66, 0.66], M1 = [0.66, 0.66] }\n"
        "[e2.MSD1]\nreliability = { prior = [0.52, 0.59], M0 = [0.94, 0.94], M1 = [0.94, 0.94] }\n"
    )
    prior = load_prior(wrong, machine, strength=200.0)
    results = {}
    for trust in ("0.7", "1.0"):
        spec = f"thompson:trust={trust}"
        settings = CompareSettings(
            schemes=(spec,), runs=100, iterations=600, observed=True, prior=prior
        )
        results[trust] = compare(machine, settings).curves[0].within[-1].mean()
    assert results["0.7"] >= 0.45
    assert results["1.0"] <= 0.05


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


def test_standard_errors_are_the_sample_deviation_over_root_n() -> None:
    mean, se = _mean_se(np.array([[1.0, 2.0, 3.0, 4.0], [5.0, 5.0, 5.0, 5.0]]))
    np.testing.assert_allclose(mean, [2.5, 5.0])
    np.testing.assert_allclose(se, [math.sqrt(5.0 / 3.0) / 2.0, 0.0])  # s = sqrt(5/3), n = 4
    _, single = _mean_se(np.array([[3.0]]))
    assert np.isnan(single).all()

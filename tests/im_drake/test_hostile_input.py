"""Hostile input and hostile size: malformed machine, prior and scenario files, bad options and
grammars of extreme size; each test runs the CLI in-process and checks the one-line error (exit 2,
nothing written) or that the command works."""

from __future__ import annotations

import csv
import json
import math
import pickle
import sys
from pathlib import Path

import numpy as np
import pytest

from im_drake.checkpoint import Checkpoint
from im_drake.design import ENUMERATION_LIMIT, design_count, enumerate_designs, optimal_design
from im_drake.figures import figure_file_names
from im_drake.machine_file import MAX_RHO, MAX_TASKS, load_machine, parse_machine
from im_drake.results import strict_json
from im_drake.synthetic import chain_of_choices, wide_task
from tests.im_drake.commands import assert_one_line_error, learn, machine_text, run


def strict_loads(text: str) -> object:
    def refuse(constant: str) -> None:
        raise AssertionError(f"not strict JSON: {constant}")

    return json.loads(text, parse_constant=refuse)


# -- deep grammars -----------------------------------------------------------------------------


def chain(levels: int, cyclic: bool = False) -> str:
    """A chain grammar N0 -> e1 N1 -> ... of ``levels`` non-terminals (closed into a cycle)."""
    productions = [f'{{ lhs = "N{i}", rhs = ["e1", "N{i + 1}"], p = 1.0 }}' for i in range(levels)]
    last = f'{{ lhs = "N{levels}", rhs = ["e1"], p = {0.5 if cyclic else 1.0} }}'
    productions.append(last)
    if cyclic:
        productions.append(f'{{ lhs = "N{levels}", rhs = ["e1", "N0"], p = 0.5 }}')
    return (
        '[machine]\nname = "chain"\nrho = 1.0\n'
        "[events.e1.algorithms.A]\ncost = 0.1\nreliability = [0.9]\n"
        "[events.e1.algorithms.B]\ncost = 0.1\nreliability = [0.8]\n"
        '[grammar]\nstart = "N0"\nproductions = [\n' + ",\n".join(productions) + "\n]\n"
    )


def test_deep_grammar_loads(tmp_path: Path, capsys) -> None:
    assert sys.getrecursionlimit() <= 1000 * 3  # so a recursive derivation would fail here
    machine = parse_machine(chain(3000))
    (task,) = machine.grammar.tasks()
    assert task.productions == tuple(range(3001)) and len(task.events) == 3001
    with pytest.raises(ValueError, match=r"the grammar is recursive \(N0 -> N1 -> .* -> N0\)"):
        parse_machine(chain(3000, cyclic=True))
    path = tmp_path / "chain.toml"
    path.write_text(chain(1000))
    code, stdout, _ = run(learn(path, tmp_path / "out"), capsys)
    assert code == 0 and (tmp_path / "out" / "summary.json").is_file()


# -- state names unsafe in file names ----------------------------------------------------------


def test_state_names_unsafe_in_file_names_give_distinct_safe_figures(
    tmp_path: Path, capsys
) -> None:
    assert figure_file_names(["lights-on", "lights-off"]) == [
        "curves-lights-on.png",
        "curves-lights-off.png",
    ]
    assert figure_file_names(["A", "a"]) == ["curves-0-A.png", "curves-1-a.png"]
    assert figure_file_names(["..", "ok"]) == ["curves-0-state.png", "curves-1-ok.png"]
    path = tmp_path / "slash.toml"
    path.write_text(machine_text(states='["a/b", "a_b", "../up"]', reliability="[0.9, 0.8, 0.7]"))
    out = tmp_path / "out"
    code, _, stderr = run(learn(path, out, "--observed"), capsys)
    assert code == 0, stderr
    assert sorted(p.name for p in out.glob("curves-*.png")) == [
        "curves-0-a_b.png",
        "curves-1-a_b.png",
        "curves-2-up.png",
    ]
    assert not list(tmp_path.glob("*.png")) and not (tmp_path / "up").exists()
    states = {row["state"] for row in csv.DictReader((out / "curves.csv").open())}
    assert states == {"a/b", "a_b", "../up"}

    path.write_text(machine_text(states='["on\\u0000", "off"]'))
    code, _, stderr = run(learn(path, tmp_path / "nul", "--observed"), capsys)
    assert_one_line_error(code, stderr, "[machine.states] state name 'on\\x00' holds a control")
    assert not (tmp_path / "nul").exists()


# -- reserved separators in names --------------------------------------------------------------


@pytest.mark.parametrize(
    ("overrides", "fragment"),
    [
        ({"event": '"e1 @ x"'}, "event id 'e1 @ x' contains '@'"),
        ({"event": '"e(1)"'}, "event id 'e(1)' contains '('"),
        ({"event": '"e1:x"'}, "event id 'e1:x' contains ':'"),
        ({"event": '"e->1"'}, "event id 'e->1' contains '->'"),
        ({"event": '"e 1"'}, "event id 'e 1' holds white space"),
        ({"algorithm": '"M(0)"'}, "algorithm name 'M(0)' contains '('"),
        ({"algorithm": '"M0:1"'}, "algorithm name 'M0:1' contains ':'"),
        ({"start": "S @ T"}, "non-terminal 'S @ T' contains '@'"),
        ({"start": "S\\tT"}, "non-terminal 'S\\tT' holds white space"),
    ],
)
def test_reserved_separators_in_names_are_refused_at_load(
    tmp_path: Path, capsys, overrides: dict[str, str], fragment: str
) -> None:
    path = tmp_path / "m.toml"
    text = machine_text(**overrides)
    if "event" in overrides:  # the rhs names the event by its bare id
        text = text.replace(f'["{overrides["event"]}"]', f"[{overrides['event']}]")
    path.write_text(text)
    out = tmp_path / "deep" / "out"
    code, _, stderr = run(learn(path, out, "--coordination", "task"), capsys)
    assert_one_line_error(code, stderr, str(path), fragment, "rename it")
    assert not (tmp_path / "deep").exists()


# -- malformed learning summaries --------------------------------------------------------------


@pytest.mark.drake
@pytest.mark.parametrize(
    ("summary", "fragment"),
    [
        ("{}", "no 'learned_reliability' table"),
        ("[1, 2]", "no 'learned_reliability' table"),
        ("{", "not a readable JSON file"),
        ('{"learned_reliability": {"moon": []}}', "automata set 'moon' is neither"),
        (
            '{"learned_reliability": {"shared": [{"event": "e1", "algorithm": "PD"}]}}',
            "learned_reliability['shared'][0] must hold",
        ),
    ],
)
def test_analyze_learned_with_a_malformed_summary_is_one_line(
    tmp_path: Path, capsys, summary: str, fragment: str
) -> None:
    pytest.importorskip("pydrake")
    learned = tmp_path / "run"
    learned.mkdir()
    (learned / "summary.json").write_text(summary)
    out = tmp_path / "analysis"
    code, _, stderr = run(["analyze", "--learned", str(learned), "--out", str(out)], capsys)
    assert_one_line_error(code, stderr, "--learned: ", "summary.json", fragment)
    assert not out.exists()


# -- numbers that overflow J; strict JSON ------------------------------------------------------


@pytest.mark.parametrize(
    ("overrides", "fragment"),
    [
        ({"rho": "1e308"}, "[machine.rho] must be <= 1e+06"),
        ({"rho": str(MAX_RHO * 1.5)}, "[machine.rho] must be <= 1e+06"),
        ({"cost": "1e300"}, "[events.e1.algorithms.A.cost] must be <= 1e+06"),
    ],
)
def test_numbers_that_overflow_J_are_refused_naming_the_limit(
    tmp_path: Path, capsys, overrides: dict[str, str], fragment: str
) -> None:
    path = tmp_path / "m.toml"
    path.write_text(machine_text(**overrides))
    code, _, stderr = run(learn(path, tmp_path / "out"), capsys)
    assert_one_line_error(code, stderr, fragment, "keeps J = 1 - R + rho C finite")
    assert not (tmp_path / "out").exists()


def test_json_outputs_are_strict(tmp_path: Path, capsys) -> None:
    document = {"a": math.nan, "b": [math.inf, -math.inf, 1.5], "c": {"d": 2, "e": True}}
    assert strict_loads(strict_json(document)) == {
        "a": None,
        "b": [None, None, 1.5],
        "c": {"d": 2, "e": True},
    }
    path = tmp_path / "m.toml"
    path.write_text(machine_text(rho=str(MAX_RHO), cost="1e6"))
    out = tmp_path / "out"
    # one run: every standard error is NaN; rho at its limit: J near 1e12
    code, _, stderr = run([*learn(path, out), "--runs", "1"], capsys)
    assert code == 0, stderr
    summary = strict_loads((out / "summary.json").read_text())
    assert summary["machine"]["rho"] == MAX_RHO
    assert all(row["cost_se"] is None for row in summary["final"]["shared"])


# -- binary files and argument errors ----------------------------------------------------------


def test_a_binary_machine_file_is_named(tmp_path: Path, capsys) -> None:
    path = tmp_path / "latin1.toml"
    path.write_bytes(machine_text().replace('"move"', '"d\xe9placer"').encode("latin-1"))
    code, _, stderr = run(learn(path, tmp_path / "out"), capsys)
    assert_one_line_error(code, stderr, f"{path}: not a UTF-8 text file (byte 0xe9")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["learn", "grab-strut", "--seed", "-1"], "argument --seed: a seed must be >= 0, got -1"),
        (
            ["reproduce", "--iterations", "1"],
            "argument --iterations: reproduce switches the lights",
        ),
        (["learn", "grab-strut"], "the following arguments are required: --out"),
        (["learn", "grab-strut", "--runs", "x"], "argument --runs: expected a whole number"),
        (["learn", "grab-strut", "--propagation", "x"], "argument --propagation: invalid choice"),
        (["moon"], "argument COMMAND: invalid choice: 'moon'"),
        ([], "the following arguments are required: COMMAND"),
        (["report", "--bogus"], "unrecognized arguments: --bogus"),
        (["analyze", "--seed", "-3"], "argument --seed: a seed must be >= 0"),
        (["primitive", "e1"], "the following arguments are required: algorithm"),
        (["replay", "--seed", "x"], "argument --seed: expected a whole number"),
    ],
)
def test_argument_errors_are_one_line_naming_the_option(
    capsys, argv: list[str], fragment: str
) -> None:
    code, stdout, stderr = run(argv, capsys)
    assert_one_line_error(code, stderr, fragment)
    assert "usage:" not in stderr and " learn: error" not in stderr and not stdout


# -- options, state names, unknown keys, designs -----------------------------------------------


def test_switch_at_beyond_iterations_is_an_error(tmp_path: Path, capsys) -> None:
    argv = learn(Path("grab-strut"), tmp_path / "out", "--switch-at", "4")
    code, _, stderr = run(argv, capsys)
    assert_one_line_error(code, stderr, "--switch-at 4 must be below --iterations 4")
    assert not (tmp_path / "out").exists()


def test_a_state_named_like_an_index_is_picked_by_name(tmp_path: Path, capsys) -> None:
    path = tmp_path / "m.toml"
    path.write_text(machine_text(states='["1", "0"]'))
    for state, expected in (("1", "1"), ("0", "0")):
        out = tmp_path / f"out{state}"
        code, _, stderr = run(learn(path, out, "--state", state, "--observed"), capsys)
        assert code == 0, stderr
        summary = json.loads((out / "summary.json").read_text())
        assert [phase["state"] for phase in summary["phases"]] == [expected]
    out = tmp_path / "index"
    path.write_text(machine_text(states='["x", "y"]'))
    assert run(learn(path, out, "--state", "1", "--observed"), capsys)[0] == 0
    assert json.loads((out / "summary.json").read_text())["phases"][0]["state"] == "y"


@pytest.mark.parametrize(
    ("extra", "fragment"),
    [
        (
            "relability = [0.5, 0.5]",
            "[events.e1.algorithms.B] unknown key 'relability': did you mean 'reliability'?",
        ),  # fmt: skip
        ("colour = 1", "[events.e1.algorithms.B] unknown key 'colour': (known: cost, reliability)"),
        ("[events.e1.contxt]", "[events.e1] unknown key 'contxt': did you mean 'context'?"),
        ("[machin]", "unknown key 'machin': did you mean 'machine'?"),
    ],
)
def test_unknown_keys_are_errors_with_a_suggestion(
    tmp_path: Path, capsys, extra: str, fragment: str
) -> None:
    path = tmp_path / "m.toml"
    path.write_text(machine_text(extra=extra))
    code, _, stderr = run(learn(path, tmp_path / "out"), capsys)
    assert_one_line_error(code, stderr, f"{path}: ", fragment)
    assert not (tmp_path / "out").exists()


def test_every_known_key_is_accepted() -> None:
    assert parse_machine(machine_text()).event("e1").algorithms[0].name == "A"
    assert load_machine().name == "grab-strut" and load_machine("grab-strut-drake").rho == 0.5
    assert load_machine("grab-strut-drake-table").event("e2").context is not None


@pytest.mark.drake
@pytest.mark.parametrize("design", ["", "   "])
def test_replay_refuses_an_empty_design(tmp_path: Path, capsys, design: str) -> None:
    pytest.importorskip("pydrake")
    out = tmp_path / "episode.html"
    code, _, stderr = run(["replay", "--design", design, "--out", str(out)], capsys)
    assert_one_line_error(code, stderr, f"empty design {design!r}")
    assert not out.exists()


# -- learning caches are data ------------------------------------------------------------------


class _Planted:
    """A pickle that, when loaded, writes a marker file: it must never be loaded."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.write_text, (self.marker, "code ran"))


@pytest.mark.drake
def test_learning_caches_are_data_never_code(tmp_path: Path) -> None:
    pytest.importorskip("pydrake")
    from analysis.grab_strut import drake_learning

    marker = tmp_path / "marker"
    foreign = tmp_path / "drake-learning-event.npz"
    foreign.write_bytes(pickle.dumps({"fingerprint": {}, "result": _Planted(marker)}))
    with pytest.raises(ValueError, match="not a learning-run cache of im-drake") as raised:
        drake_learning.drake_learning("event", 1, 2, cache=foreign)
    assert str(foreign) in str(raised.value) and not marker.exists()
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(ValueError, match="corrupt.npz: not a learning-run cache"):
        drake_learning.drake_learning("event", 1, 2, cache=corrupt)


# -- Drake faults from a scenario file ---------------------------------------------------------

STIFF = "[station.contact]\nstiffness_range = [1e12, 1e12]\n"
"""A pad stiffness so high that the grasp's error-controlled integrator fails (step below its
minimum): a Drake fault inside e2 and e5."""


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        (
            "[station.contact]\nstifness_range = [1.0, 2.0]\n",
            "unknown field 'station.contact.stifness_range' of ContactStiffnessRange: did you mean "
            "'stiffness_range'?",
        ),  # fmt: skip
        ("[grasp]\neps2 = nan\n", "'grasp.eps2' must be a finite number, got nan"),
        ("[station.contact]\nstiffness_range = [1.0]\n", "must be a list of 2 values"),
        ("station = 3\n", "'station' is a table of StationParameters fields"),
        ("[station.planner]\nmax_iterations = 2.5\n", "must be a whole number, got 2.5"),
        ("[grasp", "not valid TOML"),
    ],
)
@pytest.mark.drake
def test_a_bad_scenario_file_is_one_line_before_any_simulation(
    tmp_path: Path, capsys, text: str, fragment: str
) -> None:
    pytest.importorskip("pydrake")
    scenario = tmp_path / "scenario.toml"
    scenario.write_text(text)
    out = tmp_path / "out"
    for argv in (
        learn(Path("grab-strut-drake"), out, "--env", "drake", "--scenario", str(scenario)),
        ["primitive", "e2", "MSD4", "--scenario", str(scenario), "--no-progress"],
        ["replay", "--scenario", str(scenario), "--out", str(out)],
    ):
        code, stdout, stderr = run(argv, capsys)
        assert_one_line_error(code, stderr, f"{scenario}: ", fragment)
        assert not out.exists()
    code, _, stderr = run(learn(Path("grab-strut"), out, "--scenario", str(scenario)), capsys)
    assert_one_line_error(code, stderr, "--scenario: the table environment takes no scenario")


@pytest.mark.drake
def test_a_drake_fault_from_a_scenario_is_the_primitives_failure_and_the_run_goes_on(
    tmp_path: Path, capsys
) -> None:
    pytest.importorskip("pydrake")
    scenario = tmp_path / "stiff.toml"
    scenario.write_text(STIFF)
    argv = ["primitive", "e2", "MSD4", "--episodes", "2", "--no-progress"]
    code, stdout, _ = run([*argv, "--scenario", str(scenario)], capsys)
    assert code == 0 and "(0/2 episodes)" in stdout and "faults: 2" in stdout
    code, stdout, _ = run(argv, capsys)
    assert code == 0 and "faults: 0" in stdout  # the default scenario: no fault

    out = tmp_path / "learn"
    argv = learn(Path("grab-strut-drake"), out, "--env", "drake", "--scenario", str(scenario))
    code, _, stderr = run([*argv, "--runs", "1", "--iterations", "2", "--observed"], capsys)
    assert code == 0, stderr
    summary = strict_loads((out / "summary.json").read_text())
    rows = [row for rows in summary["learned_reliability"].values() for row in rows]
    grasps = [r for r in rows if r["event"] in ("e2", "e5") and r["observations"] > 0]
    assert grasps and all(r["estimate"] == 0.0 for r in grasps)
    moves = [r for r in rows if r["event"] == "e4" and r["observations"] > 0]
    assert moves and any(r["estimate"] > 0.0 for r in moves)  # the rest of the task still ran


@pytest.mark.drake
def test_a_drake_run_is_not_resumed_with_another_scenario(
    tmp_path: Path, capsys, monkeypatch
) -> None:
    pytest.importorskip("pydrake")
    scenario = tmp_path / "stiff.toml"
    scenario.write_text(STIFF)
    out = tmp_path / "learn"
    argv = learn(Path("grab-strut-drake"), out, "--env", "drake", "--runs", "1")
    argv += ["--iterations", "1"]
    with monkeypatch.context() as keep:
        keep.setattr(Checkpoint, "remove", lambda self: None)  # as if interrupted at the end
        code, _, stderr = run([*argv, "--scenario", str(scenario)], capsys)
    assert code == 0, stderr
    looser = tmp_path / "looser.toml"
    looser.write_text("[grasp]\neps2 = 1.0\n")
    for other in ([], ["--scenario", str(looser)]):
        code, _, stderr = run([*argv, *other], capsys)
        assert_one_line_error(code, stderr, "holds the checkpoint of another run")
        assert "scenario" in stderr
    code, stdout, _ = run([*argv, "--scenario", str(scenario)], capsys)
    assert code == 0 and "resumed: 1 finished unit(s)" in stdout


# -- figures of machines without a choice, or with many ----------------------------------------


def wide(events: int, algorithms: int) -> str:
    """One task of ``events`` events with ``algorithms`` algorithms each."""
    lines = ['[machine]\nname = "wide"\nrho = 1.0']
    for e in range(events):
        for a in range(algorithms):
            lines.append(f"[events.e{e}.algorithms.A{a}]\ncost = 0.1\nreliability = [0.{a + 5}]")
    rhs = ", ".join(f'"e{e}"' for e in range(events))
    lines.append(f'[grammar]\nstart = "S"\nproductions = [{{ lhs = "S", rhs = [{rhs}], p = 1.0 }}]')
    return "\n".join(lines) + "\n"


def test_figures_of_a_machine_without_a_choice_and_of_one_with_many_decisions(
    tmp_path: Path, capsys
) -> None:
    from im_drake.experiment import ExperimentSettings, run_experiment
    from im_drake.figures import MAX_COLUMNS, plot_curves

    path = tmp_path / "single.toml"
    path.write_text(wide(3, 1))
    code, _, stderr = run(learn(path, tmp_path / "single"), capsys)
    assert code == 0, stderr
    assert (tmp_path / "single" / "curves-shared.png").is_file()

    machine = parse_machine(wide(MAX_COLUMNS + 3, 2))
    result = run_experiment(machine, ExperimentSettings(runs=2, iterations=2))
    figure = plot_curves(result)
    assert len(figure.axes) == 2 * MAX_COLUMNS
    assert "(the first 12 decisions; 3 more in curves.csv)" in figure.texts[0].get_text()


# -- hostile size ------------------------------------------------------------------------------


def test_a_grammar_beyond_the_task_limit_is_refused_naming_its_count(
    tmp_path: Path, capsys
) -> None:
    path = tmp_path / "chain20.toml"
    path.write_text(chain_of_choices(20))
    code, _, stderr = run(learn(path, tmp_path / "out"), capsys)
    assert_one_line_error(code, stderr, "derives 1048576 tasks", f"limit of {MAX_TASKS}")
    assert not (tmp_path / "out").exists()
    small = tmp_path / "chain10.toml"
    small.write_text(chain_of_choices(10))
    assert len(parse_machine(small.read_text()).grammar.tasks()) == 1024
    code, stdout, _ = run(learn(small, tmp_path / "out10"), capsys)
    assert code == 0 and "optimum" in stdout


def test_twenty_events_of_four_algorithms_find_their_optimum_without_listing(
    tmp_path: Path, capsys
) -> None:
    machine = parse_machine(wide_task(20, 4))
    assert design_count(machine) == 4**20 > ENUMERATION_LIMIT
    with pytest.raises(ValueError, match=r"has 1099511627776 designs, more than the 50000"):
        enumerate_designs(machine, 0)
    best = optimal_design(machine, 0)
    # the events are alike, and here the best design gives all of them one algorithm
    assert best.objective == pytest.approx(
        min(1 - (0.99 - 0.9 * j / 4) ** 20 + 20 * 0.01 * j for j in range(4))
    )
    path = tmp_path / "wide.toml"
    path.write_text(wide_task(20, 4))
    code, stdout, _ = run(learn(path, tmp_path / "out"), capsys)
    assert code == 0 and f"J={best.objective:.3f}" in stdout


def test_the_front_search_equals_the_enumeration_with_and_without_contexts(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import im_drake.design as design

    machines = [
        load_machine(),
        load_machine("grab-strut-drake-table"),
        parse_machine(wide_task(3, 3)),
    ]
    expected = {
        (m.name, s, per): design.enumerate_designs(m, s, per=per)[0]
        for m in machines
        for s in range(len(m.states))
        for per in ("event", "occurrence")
    }
    monkeypatch.setattr(design, "ENUMERATION_LIMIT", 0)
    for (name, state, per), optimum in expected.items():
        machine = next(m for m in machines if m.name == name)
        found = design.optimal_design(machine, state, per=per)
        assert found.objective == pytest.approx(optimum.objective, abs=1e-12)
        assert found.label == optimum.label


def test_ten_thousand_algorithms_on_one_event(tmp_path: Path, capsys) -> None:
    path = tmp_path / "many.toml"
    path.write_text(wide_task(1, 10_000))
    machine = parse_machine(path.read_text())
    assert optimal_design(machine, 0).label == "e0(A0)"
    argv = ["learn", str(path), "--runs", "5", "--iterations", "20", "--no-progress"]
    code, stdout, _ = run(argv + ["--out", str(tmp_path / "out")], capsys)
    assert code == 0 and "e0(A0)" in stdout


def test_an_event_with_many_algorithms_draws_its_best_and_says_what_is_left_out(
    tmp_path: Path,
) -> None:
    from im_drake import ExperimentSettings, run_experiment
    from im_drake.figures import MAX_LINES, plot_curves

    machine = parse_machine(wide_task(1, 30))
    result = run_experiment(machine, ExperimentSettings(runs=3, iterations=40, scheme="thompson"))
    figure = plot_curves(result)
    top = figure.axes[0]
    assert len(top.get_lines()) == MAX_LINES
    assert "10 of least final J left out" in top.get_title()
    final = result.mean[-1, 1, 0, :30]
    best = result.alternatives[int(np.argmin(final))].name
    assert best in [line.get_label() for line in top.get_lines()]


def test_the_search_over_many_tasks_visits_only_those_whose_bound_can_win(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import im_drake.design as design

    # a0 gets a second algorithm, cheaper and less reliable: the 256 tasks through a0 have no
    # algorithm both most reliable and cheapest there, so they need the programme, but only
    # those whose lower bound of J is below the best J found are searched
    text = chain_of_choices(9).replace(
        "[events.a0.algorithms.X]", "[events.a0.algorithms.W]\ncost = 0.0\nreliability = [0.5]\n"
        "[events.a0.algorithms.X]"
    )  # fmt: skip
    machine = parse_machine(text)
    expected = design.enumerate_designs(machine, 0, per="occurrence")[0]
    searched = []
    search = design._best_in_task
    monkeypatch.setattr(design, "ENUMERATION_LIMIT", 0)
    monkeypatch.setattr(
        design,
        "_best_in_task",
        lambda m, task, *rest: searched.append(task) or search(m, task, *rest),
    )
    found = design.optimal_design(machine, 0, per="occurrence")
    assert found.objective == pytest.approx(expected.objective, abs=1e-12)
    assert found.task == expected.task
    assert 0 < len(searched) < len(machine.grammar.tasks()) // 2


def test_curves_csv_quotes_names_holding_commas_quotes_and_percents(tmp_path: Path, capsys) -> None:
    path = tmp_path / "quoted.toml"
    text = machine_text(event='"e,1%"', algorithm='"A\\"%sx"', states='["on,%d", "off"]')
    path.write_text(text.replace('[""e,1%""]', '["e,1%"]'))  # the production names the event
    out = tmp_path / "out"
    code, _, stderr = run(learn(path, out, "--observed"), capsys)
    assert code == 0, stderr
    with (out / "curves.csv").open(encoding="utf-8", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 4 * 2 * 3  # 4 iterations x 2 states x (2 algorithms + 1 production)
    assert {(row["decision"], row["alternative"]) for row in rows} == {
        ("e,1%", 'A"%sx'),
        ("e,1%", "B"),
        ("S", "S -> e,1%"),
    }
    assert {row["state"] for row in rows} == {"on,%d", "off"}

"""The paper-style figures: which decisions are drawn, what each panel holds, the PNG files."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import csv
from pathlib import Path

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from im_drake.experiment import ExperimentSettings, Schedule, run_experiment  # noqa: E402
from im_drake.figures import (  # noqa: E402
    MAX_COLUMNS,
    MAX_LINES,
    figure_file_names,
    learned_decisions,
    plot_curves,
    save_figures,
)
from im_drake.machine_file import load_machine, parse_machine
from im_drake.synthetic import wide_task
from tests.im_drake.commands import assert_one_line_error, learn, machine_text, run


@pytest.fixture(scope="module")
def result():
    settings = ExperimentSettings(
        runs=4, iterations=20, schedule=Schedule.switch(0, 1, at=12), observed=True, seed=1
    )
    return run_experiment(load_machine(), settings)


def test_only_decisions_with_a_choice_are_drawn(result) -> None:
    # e0, e4, e5 have one algorithm; A and C one production each.
    assert learned_decisions(result) == ["e1", "e2", "e3", "S", "B"]


def test_each_panel_holds_the_mean_curve_of_every_alternative(result) -> None:
    figure = plot_curves(result, state_set=1, decisions=["e2", "S"])
    axes = np.array(figure.axes).reshape(2, 2)
    assert [ax.get_title() for ax in axes[0]] == ["e2", "S"]
    assert [ax.get_ylabel() for ax in axes[:, 0]] == ["probability", "1 - R + rho C"]
    names = [a.name for a in result.alternatives]
    for column, decision in enumerate(["e2", "S"]):
        members = [i for i, a in enumerate(result.alternatives) if a.decision == decision]
        for quantity in (0, 1):
            lines = [line for line in axes[quantity, column].lines if line.get_label()[0] != "_"]
            assert [line.get_label() for line in lines] == [names[i] for i in members]
            for line, i in zip(lines, members, strict=True):
                np.testing.assert_array_equal(line.get_xdata(), np.arange(1, 21))
                np.testing.assert_array_equal(line.get_ydata(), result.mean[:, quantity, 1, i])
            switches = [line.get_xdata()[0] for line in axes[quantity, column].lines[len(lines) :]]
            assert switches == [12]  # the dashed vertical where the lights go off
    assert "automata set 'lights-off'" in figure._suptitle.get_text()
    plt.close(figure)


def test_one_png_per_automata_set(result, tmp_path) -> None:
    paths = save_figures(result, tmp_path)
    assert [p.name for p in paths] == ["curves-lights-on.png", "curves-lights-off.png"]
    for path in paths:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plt.get_fignums() == []  # every figure closed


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


def test_figures_of_a_machine_without_a_choice_and_of_one_with_many_decisions(
    tmp_path: Path, capsys
) -> None:
    path = tmp_path / "single.toml"
    path.write_text(wide_task(3, 1))
    code, _, stderr = run(learn(path, tmp_path / "single"), capsys)
    assert code == 0, stderr
    assert (tmp_path / "single" / "curves-shared.png").is_file()

    machine = parse_machine(wide_task(MAX_COLUMNS + 3, 2))
    result = run_experiment(machine, ExperimentSettings(runs=2, iterations=2))
    figure = plot_curves(result)
    assert len(figure.axes) == 2 * MAX_COLUMNS
    assert "(the first 12 decisions; 3 more in curves.csv)" in figure.texts[0].get_text()


def test_an_event_with_many_algorithms_draws_its_best_and_says_what_is_left_out(
    tmp_path: Path,
) -> None:
    machine = parse_machine(wide_task(1, 30))
    result = run_experiment(machine, ExperimentSettings(runs=3, iterations=40, scheme="thompson"))
    figure = plot_curves(result)
    top = figure.axes[0]
    assert len(top.get_lines()) == MAX_LINES
    assert "10 of least final J left out" in top.get_title()
    final = result.mean[-1, 1, 0, :30]
    best = result.alternatives[int(np.argmin(final))].name
    assert best in [line.get_label() for line in top.get_lines()]

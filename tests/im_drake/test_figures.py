"""The paper-style figures: which decisions are drawn, what each panel holds, the PNG files."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from im_drake.experiment import ExperimentSettings, Schedule, run_experiment  # noqa: E402
from im_drake.figures import learned_decisions, plot_curves, save_figures  # noqa: E402
from im_drake.machine_file import load_machine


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

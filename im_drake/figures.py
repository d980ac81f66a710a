"""Figures like the paper's panels: probability and ``1 - R + rho C`` against iterations."""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from im_drake.experiment import ExperimentResult
from im_drake.publish import file_stems

LINE_STYLES = ("-", "--", ":", "-.")

MAX_LINES = 20
"""The most alternatives drawn per decision: those of least final estimated J (every one is in
``curves.csv``)."""


def _most_relevant(result: ExperimentResult, state_set: int, members: list[int]) -> list[int]:
    """At most :data:`MAX_LINES` of ``members``: every one when they fit, else those of least
    estimated J after the last iteration (the optimum among them), in file order."""
    if len(members) <= MAX_LINES:
        return members
    final = result.mean[-1, 1, state_set]
    kept = sorted(sorted(members, key=lambda i: final[i])[:MAX_LINES])
    return kept


MAX_COLUMNS = 12
"""Most decisions one figure draws (one column each); a larger machine's are all in the CSV."""


def figure_file_names(set_names: Sequence[str]) -> list[str]:
    """One PNG name per automata set: ``curves-<set>.png`` when every set name is safe in a
    file name (:data:`~im_drake.publish.SAFE_FILE_NAME`, and distinct without regard to case),
    else ``curves-<index>-<slug>.png`` for all of them (:func:`~im_drake.publish.file_stems`), so
    that names such as ``a/b`` or ``A`` beside ``a`` give distinct files inside the output
    folder."""
    return [f"{stem}.png" for stem in file_stems("curves", set_names)]


def learned_decisions(result: ExperimentResult) -> list[str]:
    """Decisions (events, conflict sets) with more than one alternative: the ones that learn."""
    counts: dict[str, int] = {}
    for alternative in result.alternatives:
        counts[alternative.decision] = counts.get(alternative.decision, 0) + 1
    return [decision for decision, n in counts.items() if n > 1]


def plot_curves(
    result: ExperimentResult,
    state_set: int = 0,
    decisions: Sequence[str] | None = None,
) -> Figure:
    """Probability (top) and estimated J (bottom) of each alternative, mean over runs with a 95%
    band, one column per decision (the first decision when none has a choice), at most
    :data:`MAX_COLUMNS` (the title says how many were left out); dashed verticals where the
    environment state switches."""
    first = [result.alternatives[0].decision]
    chosen = list(decisions or learned_decisions(result) or first)
    decisions = chosen[:MAX_COLUMNS]
    figure, axes = plt.subplots(
        2, len(decisions), figsize=(3.4 * len(decisions), 5.6), sharex=True, squeeze=False
    )
    iterations = np.arange(1, result.mean.shape[0] + 1)
    switches = [first - 1 for first, _ in result.settings.schedule.changes[1:]]
    for column, decision in enumerate(decisions):
        members = [i for i, a in enumerate(result.alternatives) if a.decision == decision]
        drawn = _most_relevant(result, state_set, members)
        for quantity, ylabel in ((0, "probability"), (1, "1 - R + rho C")):
            ax = axes[quantity, column]
            for i, style in zip(drawn, itertools.cycle(LINE_STYLES), strict=False):
                mean = result.mean[:, quantity, state_set, i]
                band = 1.96 * np.nan_to_num(result.se[:, quantity, state_set, i])
                label = result.alternatives[i].name
                (line,) = ax.plot(iterations, mean, style, lw=1.3, label=label)
                ax.fill_between(
                    iterations, mean - band, mean + band, color=line.get_color(), alpha=0.15, lw=0
                )
            for switch in switches:
                ax.axvline(switch, color="0.5", ls="--", lw=0.8)
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
            if quantity == 0:
                ax.set_ylim(0.0, 1.02)
                hidden = len(members) - len(drawn)
                ax.set_title(
                    decision + (f" ({hidden} of least final J left out)" if hidden else ""),
                    fontsize=9,
                )
                ax.legend(fontsize=7, loc="best")
            else:
                ax.set_xlabel("iterations")
    set_name = result.set_names[state_set]
    left_out = len(chosen) - len(decisions)
    figure.suptitle(
        f"{result.machine.name}: {result.settings.runs} runs, automata set '{set_name}'"
        + (
            f" (the first {len(decisions)} decisions; {left_out} more in curves.csv)"
            if left_out
            else ""
        ),
        fontsize=10,
    )
    figure.tight_layout()
    return figure


def save_figures(
    result: ExperimentResult, out: Path, decisions: Sequence[str] | None = None
) -> list[Path]:
    """One PNG per automata set, named by :func:`figure_file_names`."""
    paths = []
    for state_set, name in enumerate(figure_file_names(result.set_names)):
        figure = plot_curves(result, state_set, decisions)
        path = out / name
        figure.savefig(path, dpi=120)
        plt.close(figure)
        paths.append(path)
    return paths

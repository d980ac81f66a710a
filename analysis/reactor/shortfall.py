"""The model's shortfall on the regulation rows Holm's correction rejects, named and measured.

A regulation row's spec has three parts (:data:`analysis.reactor.models.REGULATION_PARTS`). For
every rejected row this module sets the model's Gaussian probability of each part on its own
beside the fraction of Drake episodes meeting it (:func:`analysis.reactor.responses.
regulation_parts`, episodes drawn from the run's seed), and, at the sample where the model puts
T_R likeliest above the safety limit, T_R's mean and spread there, model against Drake: the part
whose probabilities differ is where the linear model falls short, and the mean and spread at
that sample say how. ``im-drake analyze --machine reactor-drake`` appends the table to
``agreement.md``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from analysis.agreement import AgreementRow
from analysis.reactor import models
from analysis.reactor.responses import Stations, regulation_parts
from systems.reactor.primitive_specs import STATE_NAMES
from systems.reactor.scenario import ReactorScenario

SHORTFALL_EPISODES = 40
"""Drake episodes per rejected row (beyond the Monte Carlo's: these keep the trajectories)."""


@dataclass(frozen=True)
class Shortfall:
    """One rejected regulation row: the model's and Drake's figures per part (see module)."""

    row: AgreementRow
    model: dict[str, float]
    drake: dict[str, float]
    episodes: int
    sample_period: float
    """h."""

    @property
    def worst_part(self) -> str:
        """The part whose model probability is farthest from Drake's."""
        return max(
            models.REGULATION_PARTS, key=lambda part: abs(self.model[part] - self.drake[part])
        )


def shortfalls(
    rows: Sequence[AgreementRow],
    scenario: ReactorScenario | None = None,
    seed: int = 0,
    episodes: int = SHORTFALL_EPISODES,
) -> list[Shortfall]:
    """A :class:`Shortfall` per regulation row of ``rows`` that does not agree."""
    scenario = scenario or ReactorScenario()
    stations = Stations(scenario)
    found = []
    for number, row in enumerate(rows):
        if row.agrees or row.event != "regulate":
            continue
        state = STATE_NAMES.index(row.state)
        model = models.regulation_parts(scenario, state, row.algorithm, row.condition)
        seeds = [np.random.SeedSequence([seed, number, i]) for i in range(episodes)]
        sample = int(model["binding sample"])
        drake = regulation_parts(stations, state, seeds, row.algorithm, row.condition, sample)
        found.append(Shortfall(row, model, drake, episodes, scenario.sample_period))
    return found


def shortfall_markdown(found: Sequence[Shortfall]) -> str:
    """The table of :func:`shortfalls`, with a line saying what it measures."""
    if not found:
        return "No regulation row is rejected."
    episodes = found[0].episodes
    parts = models.REGULATION_PARTS
    minutes = found[0].sample_period * 60.0
    header = (
        "| row | model | MC | "
        + " | ".join(f"{part}: model / Drake" for part in parts)
        + " | binding sample (min) | T_R there °C: model / Drake | spread there K: model / Drake"
        + " | worst part |"
    )
    lines = [
        f"The model's shortfall on the rejected regulation rows: each part of the spec on its "
        f"own, the model's Gaussian probability against the fraction of {episodes} Drake "
        f"episodes meeting it (episodes of their own, trajectories kept); the regulation's sample "
        f"where the model puts T_R likeliest above the safety limit (minutes into the "
        f"regulation), and T_R's mean and standard deviation there.",
        "",
        header,
        "|" + "---|" * (len(parts) + 7),
    ]
    for item in found:
        row = item.row
        cells = [
            f"{row.algorithm} after {row.condition}, {row.state}",
            f"{row.model_point:.3f}",
            f"{row.mc_estimate:.3f}",
            *(f"{item.model[part]:.3f} / {item.drake[part]:.3f}" for part in parts),
            f"{item.model['binding sample'] * minutes:.1f}",
            f"{item.model['mean there']:.2f} / {item.drake['mean there']:.2f}",
            f"{item.model['spread there']:.2f} / {item.drake['spread there']:.2f}",
            item.worst_part,
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)

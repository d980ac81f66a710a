"""The agreement table: per (event, algorithm, state), what the model predicts, what the Drake
Monte Carlo measures, and what the HLSA learned.

Flags: ``bound_holds`` — the model's lower bound does not exceed the Monte Carlo interval's upper
limit; ``agrees`` — the model's point value is within ``AGREEMENT_TOLERANCE`` of the Monte Carlo
estimate or inside its 95% interval. A row whose model leaves out a mechanism says so in ``note``.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from analysis.monte_carlo import Proportion

AGREEMENT_TOLERANCE = 0.03


@dataclass(frozen=True)
class ModelPrediction:
    """A model-based reliability: its point value, a lower bound and what the model assumes."""

    point: float
    bound: float
    method: str
    note: str = ""

    def __post_init__(self) -> None:
        for name, value in (("point", self.point), ("bound", self.bound)):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"model {name} {value!r} is outside [0, 1] ({self.method})")


@dataclass(frozen=True)
class Learned:
    """The HLSA's learned reliability of one algorithm in one state: mean estimate and count."""

    estimate: float
    observations: float


@dataclass(frozen=True)
class AgreementRow:
    event: str
    algorithm: str
    state: str
    condition: str
    model_point: float
    model_bound: float
    model_method: str
    mc_estimate: float
    mc_low: float
    mc_high: float
    mc_trials: int
    mc_mean_error: float
    learned_estimate: float
    learned_observations: float
    bound_holds: bool
    agrees: bool
    note: str

    @property
    def key(self) -> tuple[str, str, str, str]:
        return (self.event, self.algorithm, self.state, self.condition)


Key = tuple[str, str, str, str]
"""(event, algorithm, state, condition): condition names what the case is conditional on (e.g.
the pose source of a grasp), or is empty."""


def agreement_rows(
    models: Mapping[Key, ModelPrediction],
    measured: Mapping[Key, Proportion],
    learned: Mapping[tuple[str, str, str], Learned] | None = None,
) -> list[AgreementRow]:
    """One row per key of ``measured`` (in its order); each needs a model prediction."""
    rows = []
    for key, proportion in measured.items():
        if key not in models:
            raise ValueError(f"no model prediction for {key}")
        model = models[key]
        low, high = proportion.interval()
        estimate = proportion.estimate
        learned_value = (learned or {}).get(key[:3])
        rows.append(
            AgreementRow(
                event=key[0],
                algorithm=key[1],
                state=key[2],
                condition=key[3],
                model_point=model.point,
                model_bound=model.bound,
                model_method=model.method,
                mc_estimate=estimate,
                mc_low=low,
                mc_high=high,
                mc_trials=proportion.trials,
                mc_mean_error=proportion.mean_error,
                learned_estimate=learned_value.estimate if learned_value else math.nan,
                learned_observations=learned_value.observations if learned_value else math.nan,
                bound_holds=model.bound <= high,
                agrees=abs(model.point - estimate) <= AGREEMENT_TOLERANCE
                or low <= model.point <= high,
                note=model.note,
            )
        )
    return rows


def write_csv(rows: Sequence[AgreementRow], path: Path) -> None:
    names = [f.name for f in fields(AgreementRow)]
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=names)
        writer.writeheader()
        for row in rows:
            writer.writerow(
                {k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in asdict(row).items()}
            )


def markdown_table(rows: Sequence[AgreementRow]) -> str:
    """The table as Markdown (for the report notebook and the terminal)."""
    header = (
        "| event | algorithm | state | condition | model | bound | MC [95%] | learned (n) "
        "| bound holds | agrees |\n|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = [header]
    for r in rows:
        learned = (
            f"{r.learned_estimate:.3f} ({r.learned_observations:.0f})"
            if math.isfinite(r.learned_estimate)
            else "–"
        )
        lines.append(
            f"| {r.event} | {r.algorithm} | {r.state} | {r.condition or '–'} | {r.model_point:.3f} "
            f"| {r.model_bound:.3f} | {r.mc_estimate:.3f} [{r.mc_low:.3f}, {r.mc_high:.3f}] "
            f"| {learned} | {'yes' if r.bound_holds else 'NO'} "
            f"| {'yes' if r.agrees else 'NO: ' + (r.note or 'unexplained')} |"
        )
    return "\n".join(lines)

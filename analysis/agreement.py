"""The agreement table: per (event, algorithm, state), what the model predicts, what the Drake
Monte Carlo measures, and what the HLSA learned; and the verdict over the family of rows.

Each row carries two lower bounds: ``model_bound``, certified under the model's stated
assumptions (``bound_method`` says how and under which), and ``distribution_free_bound``, a
moment-only (Chebyshev-type) bound valid for any law with the model's moments (NaN where the row
has none).

The verdict is a family of exact tests judged together, so that a row does not "disagree" by
chance one time in twenty:

- ``p_value``: the exact two-sided binomial test (:func:`scipy.stats.binomtest`) of the Monte
  Carlo's successes against the model's point value;
- ``bound_p_value``: the exact one-sided test of "the reliability is at least the bound"
  (small when the Monte Carlo has too few successes for the bound);
- both families are corrected by Holm's step-down method (:func:`holm_adjusted`) and a row
  ``agrees`` / its bound ``holds`` unless its Holm-adjusted p-value is below
  :data:`FAMILY_WISE_LEVEL`: the chance that any row of a correct model is flagged is then at
  most 5 %, whatever the number of rows;
- one goodness-of-fit statistic over all rows (:func:`family_verdict`): Pearson's chi-square of
  the successes against the model's points, over the rows where it is valid (at least
  :data:`CHI_SQUARE_MIN_EXPECTED` expected successes and failures).

The per-row 95 % Wilson interval is kept (``mc_low``, ``mc_high``) and ``in_interval`` says
whether the model's point lies inside it (about 2 rows of 42 outside by chance alone).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
from scipy.stats import binomtest, chi2

from analysis.monte_carlo import Proportion

FAMILY_WISE_LEVEL = 0.05
"""The family-wise error rate of the corrected verdicts (Holm)."""

CHI_SQUARE_MIN_EXPECTED = 5.0
"""A row enters the chi-square when its expected successes and failures are both at least this."""


@dataclass(frozen=True)
class ModelPrediction:
    """A model-based reliability: its point value, lower bounds and what the model assumes.

    ``bound`` is certified under the model's stated assumptions (``bound_method``);
    ``distribution_free`` is a moment-only bound (NaN where there is none).
    """

    point: float
    bound: float
    method: str
    note: str = ""
    distribution_free: float = math.nan
    bound_method: str = ""

    def __post_init__(self) -> None:
        for name, value in (("point", self.point), ("bound", self.bound)):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"model {name} {value!r} is outside [0, 1] ({self.method})")
        if not (math.isnan(self.distribution_free) or 0.0 <= self.distribution_free <= 1.0):
            raise ValueError(
                f"distribution-free bound {self.distribution_free!r} is outside [0, 1] "
                f"({self.method})"
            )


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
    distribution_free_bound: float
    model_method: str
    bound_method: str
    mc_successes: int
    mc_trials: int
    mc_estimate: float
    mc_low: float
    mc_high: float
    mc_mean_error: float
    learned_estimate: float
    learned_observations: float
    p_value: float
    holm_p_value: float
    bound_p_value: float
    bound_holm_p_value: float
    in_interval: bool
    bound_holds: bool
    agrees: bool
    note: str

    @property
    def key(self) -> tuple[str, str, str, str]:
        return (self.event, self.algorithm, self.state, self.condition)


Key = tuple[str, str, str, str]
"""(event, algorithm, state, condition): condition names what the case is conditional on (e.g.
the pose source of a grasp), or is empty."""


def holm_adjusted(p_values: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjusted p-values (same order as given).

    Sorted ascending, ``p_(i)`` (i = 1..m) becomes ``max_{j <= i} min(1, (m - j + 1) p_(j))``;
    rejecting every hypothesis whose adjusted value is below alpha controls the family-wise error
    rate at alpha under any dependence (Holm, Scand. J. Statist. 6, 1979).
    """
    values = np.asarray(p_values, dtype=float)
    if values.ndim != 1 or np.any(np.isnan(values)) or np.any((values < 0) | (values > 1)):
        raise ValueError("p-values must be a 1-D sequence of numbers in [0, 1]")
    m = values.size
    order = np.argsort(values, kind="stable")
    scaled = np.minimum(1.0, (m - np.arange(m)) * values[order])
    adjusted = np.empty(m)
    adjusted[order] = np.maximum.accumulate(scaled)
    return adjusted


def _two_sided_p(successes: int, trials: int, point: float) -> float:
    if trials == 0:
        return 1.0
    return float(binomtest(successes, trials, point, alternative="two-sided").pvalue)


def _bound_p(successes: int, trials: int, bound: float) -> float:
    """P(X <= successes) for X ~ Binomial(trials, bound): small when the bound is too high."""
    if trials == 0 or bound <= 0.0:
        return 1.0
    return float(binomtest(successes, trials, bound, alternative="less").pvalue)


def agreement_rows(
    models: Mapping[Key, ModelPrediction],
    measured: Mapping[Key, Proportion],
    learned: Mapping[tuple[str, str, str], Learned] | None = None,
) -> list[AgreementRow]:
    """One row per key of ``measured`` (in its order); each needs a model prediction. The Holm
    corrections are over these rows (the family)."""
    for key in measured:
        if key not in models:
            raise ValueError(f"no model prediction for {key}")
    keys = list(measured)
    p_values = [
        _two_sided_p(measured[k].successes, measured[k].trials, models[k].point) for k in keys
    ]
    bound_p_values = [
        _bound_p(measured[k].successes, measured[k].trials, models[k].bound) for k in keys
    ]
    holm = holm_adjusted(p_values) if keys else np.array([])
    bound_holm = holm_adjusted(bound_p_values) if keys else np.array([])
    rows = []
    for index, key in enumerate(keys):
        model, proportion = models[key], measured[key]
        low, high = proportion.interval()
        learned_value = (learned or {}).get(key[:3])
        rows.append(
            AgreementRow(
                event=key[0],
                algorithm=key[1],
                state=key[2],
                condition=key[3],
                model_point=model.point,
                model_bound=model.bound,
                distribution_free_bound=model.distribution_free,
                model_method=model.method,
                bound_method=model.bound_method,
                mc_successes=proportion.successes,
                mc_trials=proportion.trials,
                mc_estimate=proportion.estimate,
                mc_low=low,
                mc_high=high,
                mc_mean_error=proportion.mean_error,
                learned_estimate=learned_value.estimate if learned_value else math.nan,
                learned_observations=learned_value.observations if learned_value else math.nan,
                p_value=p_values[index],
                holm_p_value=float(holm[index]),
                bound_p_value=bound_p_values[index],
                bound_holm_p_value=float(bound_holm[index]),
                in_interval=low <= model.point <= high,
                bound_holds=bool(bound_holm[index] >= FAMILY_WISE_LEVEL),
                agrees=bool(holm[index] >= FAMILY_WISE_LEVEL),
                note=model.note,
            )
        )
    return rows


@dataclass(frozen=True)
class FamilyVerdict:
    """The verdict over all rows: Holm's rejections of the points and of the bounds, and
    Pearson's chi-square of the successes against the model points (``chi_square_rows`` rows,
    as many degrees of freedom: the models are not fitted to the Monte Carlo)."""

    rows: int
    disagreeing: int
    bounds_failing: int
    outside_interval: int
    chi_square: float
    chi_square_rows: int
    chi_square_p_value: float

    @property
    def agrees(self) -> bool:
        """No row flagged by Holm and the chi-square not rejected, both at the 5 % level."""
        return self.disagreeing == 0 and not self.chi_square_p_value < FAMILY_WISE_LEVEL


def family_verdict(rows: Sequence[AgreementRow]) -> FamilyVerdict:
    statistic, used = 0.0, 0
    for r in rows:
        expected = r.mc_trials * r.model_point
        missing = r.mc_trials - expected
        if min(expected, missing) < CHI_SQUARE_MIN_EXPECTED:
            continue
        statistic += (r.mc_successes - expected) ** 2 / (expected * (1.0 - r.model_point))
        used += 1
    return FamilyVerdict(
        rows=len(rows),
        disagreeing=sum(not r.agrees for r in rows),
        bounds_failing=sum(not r.bound_holds for r in rows),
        outside_interval=sum(not r.in_interval for r in rows),
        chi_square=statistic,
        chi_square_rows=used,
        chi_square_p_value=float(chi2(used).sf(statistic)) if used else math.nan,
    )


def write_csv(rows: Sequence[AgreementRow], path: Path) -> None:
    names = [f.name for f in fields(AgreementRow)]
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=names)
        writer.writeheader()
        for row in rows:
            writer.writerow(
                {k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in asdict(row).items()}
            )


def _number(value: float) -> str:
    return f"{value:.3f}" if math.isfinite(value) else "–"


def markdown_table(rows: Sequence[AgreementRow]) -> str:
    """The table as Markdown (for the report notebook, agreement.md and the terminal), followed
    by the family's verdict (Holm and the chi-square)."""
    header = (
        "| event | algorithm | state | condition | model | bound | distribution-free bound "
        "| MC [95%] | learned (n) | p | Holm p | bound holds | agrees |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = [header]
    for r in rows:
        learned = (
            f"{r.learned_estimate:.3f} ({r.learned_observations:.0f})"
            if math.isfinite(r.learned_estimate)
            else "–"
        )
        verdict = "yes" if r.agrees else "NO: " + (r.note or "unexplained")
        lines.append(
            f"| {r.event} | {r.algorithm} | {r.state} | {r.condition or '–'} "
            f"| {r.model_point:.3f} | {r.model_bound:.3f} | {_number(r.distribution_free_bound)} "
            f"| {r.mc_estimate:.3f} [{r.mc_low:.3f}, {r.mc_high:.3f}] | {learned} "
            f"| {r.p_value:.2g} | {r.holm_p_value:.2g} | {'yes' if r.bound_holds else 'NO'} "
            f"| {verdict} |"
        )
    family = family_verdict(rows)
    lines += [
        "",
        f"Holm's correction at a family-wise {FAMILY_WISE_LEVEL:.0%} over {family.rows} rows "
        f"(exact binomial tests): {family.rows - family.disagreeing}/{family.rows} agree, "
        f"the bound holds in {family.rows - family.bounds_failing}/{family.rows}; "
        f"{family.outside_interval} model points outside their row's 95% Wilson interval "
        "(uncorrected).",
        f"Goodness of fit: Pearson chi-square {family.chi_square:.1f} on "
        f"{family.chi_square_rows} rows (those with at least {CHI_SQUARE_MIN_EXPECTED:g} "
        f"expected successes and failures), p = {family.chi_square_p_value:.2g}: "
        + ("the model is not rejected." if family.agrees else "the model is REJECTED."),
    ]
    methods: dict[str, list[str]] = {}
    for r in rows:
        if r.bound_method:
            methods.setdefault(r.bound_method, []).append(f"{r.event} {r.algorithm}")
    if methods:
        lines += ["", "Bounds (method and assumptions):"]
        lines += [
            f"- {', '.join(dict.fromkeys(names))}: {method}" for method, names in methods.items()
        ]
    return "\n".join(lines)

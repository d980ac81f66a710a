"""The agreement table (analysis.agreement): its flags and learned columns, Holm's correction, how
often a correct model is flagged and an injected error is found, the bound's and the chi-square's
rules."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.agreement import (
    FAMILY_WISE_LEVEL,
    Learned,
    ModelPrediction,
    agreement_rows,
    family_verdict,
    holm_adjusted,
    markdown_table,
    write_csv,
)
from analysis.monte_carlo import Proportion


def test_flags_and_learned_columns(tmp_path) -> None:
    key_ok = ("e3", "M0", "lights-on", "")
    key_off = ("e2", "MSD4", "lights-off", "prior")
    models = {
        key_ok: ModelPrediction(point=0.86, bound=0.47, method="gaussian"),
        key_off: ModelPrediction(point=0.60, bound=0.99, method="quadrature", note="no bias"),
    }
    measured = {key_ok: Proportion(850, 1000), key_off: Proportion(400, 1000)}
    rows = agreement_rows(models, measured, {("e3", "M0", "lights-on"): Learned(0.84, 120.0)})
    ok, off = rows
    assert ok.agrees and ok.bound_holds and ok.learned_estimate == 0.84
    assert not off.agrees and not off.bound_holds and math.isnan(off.learned_estimate)
    table = markdown_table(rows)
    assert "NO: no bias" in table and "0.840 (120)" in table
    write_csv(rows, tmp_path / "agreement.csv")
    assert (tmp_path / "agreement.csv").read_text().startswith("event,algorithm,state")


def test_missing_model_and_bad_values_are_errors() -> None:
    with pytest.raises(ValueError, match="no model prediction"):
        agreement_rows({}, {("e1", "PI", "on", ""): Proportion(1, 2)})
    with pytest.raises(ValueError, match="outside"):
        ModelPrediction(point=1.2, bound=0.5, method="x")


def test_holm_matches_a_hand_computed_example() -> None:
    # sorted 0.01, 0.02, 0.03, 0.5 -> 4 * 0.01, 3 * 0.02, max(0.06, 2 * 0.03), max(0.06, 0.5)
    adjusted = holm_adjusted([0.03, 0.5, 0.01, 0.02])
    assert adjusted == pytest.approx([0.06, 0.5, 0.04, 0.06])
    assert holm_adjusted([0.9, 0.2]) == pytest.approx([0.9, 0.4])
    with pytest.raises(ValueError, match="p-values"):
        holm_adjusted([0.1, 1.5])


def _synthetic_family(
    trials: int, injected: int | None, error: float, seed: int = 3
) -> tuple[dict, dict, list]:
    """42 rows of true reliabilities, binomial counts drawn from them; the model equals the truth
    except row ``injected`` (truth 0.9), off by ``error``."""
    rng = np.random.default_rng(seed)
    truths = rng.uniform(0.3, 0.95, size=42)
    if injected is not None:
        truths[injected] = 0.9
    keys = [(f"e{i}", "A", "lights-on", "") for i in range(42)]
    measured = {
        k: Proportion(int(rng.binomial(trials, p)), trials)
        for k, p in zip(keys, truths, strict=True)
    }
    models = {
        k: ModelPrediction(
            point=float(p + (error if i == injected else 0.0)), bound=0.0, method="synthetic"
        )
        for i, (k, p) in enumerate(zip(keys, truths, strict=True))
    }
    return models, measured, keys


def test_a_correct_model_is_flagged_in_at_most_about_5_percent_of_families() -> None:
    """200 seeded families of 42 rows from a correct model: uncorrected, nearly every family
    has a row below p = 0.05 (its 95% interval missing); with Holm's correction about 1 in 20
    has a flagged row, and the chi-square rejects about as rarely."""
    families, any_raw, any_holm, chi_rejects = 200, 0, 0, 0
    for seed in range(families):
        models, measured, _ = _synthetic_family(300, None, 0.0, seed)
        rows = agreement_rows(models, measured)
        any_raw += any(r.p_value < FAMILY_WISE_LEVEL for r in rows)
        any_holm += not all(r.agrees for r in rows)
        chi_rejects += family_verdict(rows).chi_square_p_value < FAMILY_WISE_LEVEL
    assert any_raw / families > 0.7
    assert any_holm / families < 0.09
    assert chi_rejects / families < 0.09


def test_an_injected_model_error_of_005_is_flagged_at_1000_episodes() -> None:
    """A model 0.05 low on a row of reliability 0.9 (0.85 predicted) is 5 standard errors at
    1000 episodes: Holm flags it in nearly every family (power falls with the binomial spread:
    about 3/4 at 0.8, 1/2 at 0.5); the other 41 rows stay within the family-wise 5 %."""
    families, found, others = 40, 0, 0
    for seed in range(families):
        models, measured, keys = _synthetic_family(1000, 17, -0.05, seed)
        rows = agreement_rows(models, measured)
        flagged = [r.key for r in rows if not r.agrees]
        found += keys[17] in flagged
        others += len(flagged) - (keys[17] in flagged)
        if seed == 1:
            assert flagged == [keys[17]]
            verdict = family_verdict(rows)
            assert verdict.disagreeing == 1 and not verdict.agrees
            assert "NO: unexplained" in markdown_table(rows)
    assert found / families >= 0.9
    assert others / families < 0.15


def test_bound_fails_only_when_the_measurement_is_clearly_below() -> None:
    key = ("e3", "M0", "lights-on", "")
    measured = {key: Proportion(830, 1000)}
    holds = agreement_rows({key: ModelPrediction(0.85, 0.84, "x")}, measured)[0]
    fails = agreement_rows({key: ModelPrediction(0.95, 0.9, "x")}, measured)[0]
    assert holds.bound_holds and not fails.bound_holds
    assert fails.bound_p_value < 1e-6


def test_chi_square_skips_rows_with_few_expected_counts() -> None:
    keys = [("e4", "Paul", "lights-on", ""), ("e3", "M0", "lights-on", "")]
    models = {keys[0]: ModelPrediction(1.0, 1.0, "x"), keys[1]: ModelPrediction(0.5, 0.4, "x")}
    measured = {keys[0]: Proportion(300, 300), keys[1]: Proportion(170, 300)}
    verdict = family_verdict(agreement_rows(models, measured))
    assert verdict.chi_square_rows == 1
    assert verdict.chi_square == pytest.approx((170 - 150) ** 2 / 75.0)
    with pytest.raises(ValueError, match="distribution-free"):
        ModelPrediction(0.5, 0.4, "x", distribution_free=1.5)

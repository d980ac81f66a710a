# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 02 — Primitive reliability: model against Drake Monte Carlo
#
# Every (event, algorithm, lights state[, pose source]) of the Drake Grab-Strut scenario: the
# model-based reliability from the scenario's parameters alone — its point value, the lower bound
# certified under the model's stated assumptions (Gaussian pixel noise, the stiffness and mass
# intervals, the strut pose set; each row's method below the table) and, where there is one, the
# distribution-free (Chebyshev-type) bound — against the Drake Monte Carlo estimate with its 95%
# Wilson interval. The verdict is judged over the family of rows: exact binomial tests with
# Holm's correction at a family-wise 5%, and one chi-square over all rows. Then e3's reliability
# and cost as functions of the frames averaged, and the fewest frames reaching a target (the
# Information-Based-Complexity reading of the paper's cost).

# %% tags=["parameters"]
episodes = 300
workers = 2
seed = 0
cache_dir = None  # a folder: Drake runs are kept there and re-used when asked for again

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Markdown, display

from analysis.agreement import agreement_rows, family_verdict, markdown_table
from analysis.grab_strut.reliability import measured_reliabilities, model_predictions
from analysis.grab_strut.stereo_reliability import reliability_curve, smallest_frames
from systems.grab_strut.primitives import all_cases
from systems.grab_strut.scenario import GrabStrutScenario

scenario = GrabStrutScenario()
cases = all_cases()
models = model_predictions(cases, scenario)
measured = measured_reliabilities(
    cases,
    episodes,
    seed,
    workers,
    cache=Path(cache_dir) / "monte-carlo.json" if cache_dir else None,
)
rows = agreement_rows(models, measured)
display(Markdown(markdown_table(rows)))
verdict = family_verdict(rows)
gaps = np.array([r.mc_estimate - r.model_bound for r in rows])
print(
    f"Holm: {verdict.rows - verdict.disagreeing}/{verdict.rows} rows agree, the bound holds in "
    f"{verdict.rows - verdict.bounds_failing}/{verdict.rows}; chi-square {verdict.chi_square:.1f} "
    f"on {verdict.chi_square_rows} rows, p = {verdict.chi_square_p_value:.2g}"
)
print(
    f"gap Monte Carlo - certified bound: median {np.median(gaps):.3f}, largest {gaps.max():.3f}; "
    f"bounds at 0 where the Monte Carlo is >= 0.2: "
    f"{sum(r.model_bound == 0 and r.mc_estimate >= 0.2 for r in rows)}"
)

# %% [markdown]
# Per row: the Monte Carlo's 95% interval (bar), the model's point (cross), the certified bound
# (triangle; the grey span joins it to the point: the model's own slack) and the distribution-free
# bound (open circle, where there is one). A red triangle is a bound that Holm's test rejects.

# %%
fig, axes = plt.subplots(2, 1, figsize=(13, 8), sharey=True)
for state, ax in zip(("lights-on", "lights-off"), axes, strict=True):
    chosen = [r for r in rows if r.state == state]
    x = np.arange(len(chosen))
    ax.vlines(
        x + 0.15,
        [r.model_bound for r in chosen],
        [r.model_point for r in chosen],
        color="0.7",
        linewidth=4,
    )
    ax.errorbar(
        x - 0.15,
        [r.mc_estimate for r in chosen],
        yerr=[
            [r.mc_estimate - r.mc_low for r in chosen],
            [r.mc_high - r.mc_estimate for r in chosen],
        ],
        fmt="o",
        markersize=4,
        label=f"Drake Monte Carlo (95% Wilson, {chosen[0].mc_trials} episodes)",
    )
    ax.plot(x + 0.15, [r.model_point for r in chosen], "kx", markersize=8, label="model point")
    ax.scatter(
        x + 0.15,
        [r.model_bound for r in chosen],
        marker="v",
        c=["tab:green" if r.bound_holds else "tab:red" for r in chosen],
        zorder=3,
        label="certified bound (green: holds, red: rejected)",
    )
    ax.plot(
        x + 0.15,
        [r.distribution_free_bound for r in chosen],
        "o",
        mfc="none",
        color="tab:purple",
        label="distribution-free bound",
    )
    ax.set_xticks(x, [f"{r.event} {r.algorithm}\n{r.condition}" for r in chosen], fontsize=7)
    ax.set_title(state)
    ax.set_ylabel("reliability")
    ax.set_ylim(0, 1.05)
axes[0].legend(fontsize=7, loc="lower left")
fig.tight_layout()
plt.show()

# %% [markdown]
# ## e3: reliability and cost against the frames averaged

# %%
frames = np.arange(1, 21)
fig, ax = plt.subplots(figsize=(6, 3.5))
for lights, name in ((0, "lights on"), (1, "lights off")):
    curve = reliability_curve(scenario.stereo, lights, list(frames))
    ax.plot(frames, [c.gaussian for c in curve], label=f"{name}: Gaussian model")
    ax.plot(
        frames,
        [c.chebyshev.probability_lower_bound for c in curve],
        "--",
        label=f"{name}: distribution-free bound",
    )
    for target in (0.9, 0.95):
        n = smallest_frames(scenario.stereo, lights, target)
        cost = n * scenario.stereo.cost_per_frame
        print(f"{name}: fewest frames for R >= {target}: {n} (cost {cost:.1f})")
ax.set_xlabel("frames averaged N")
ax.set_ylabel("reliability of e3")
ax.legend(fontsize=7)
plt.show()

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
# model-based reliability (point value and lower bound, from the scenario's parameters alone)
# against the Drake Monte Carlo estimate with its 95% Wilson interval. Then e3's reliability and
# cost as functions of the frames averaged, and the fewest frames reaching a target (the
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

from analysis.agreement import agreement_rows, markdown_table
from analysis.grab_strut import measured_reliabilities, model_predictions
from analysis.stereo_reliability import reliability_curve, smallest_frames
from systems.primitives import all_cases
from systems.scenario import GrabStrutScenario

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
print(
    f"{sum(r.agrees for r in rows)}/{len(rows)} rows agree; "
    f"the bound holds in {sum(r.bound_holds for r in rows)}/{len(rows)}"
)

# %%
fig, axes = plt.subplots(2, 1, figsize=(12, 7), sharey=True)
for state, ax in zip(("lights-on", "lights-off"), axes, strict=True):
    chosen = [r for r in rows if r.state == state]
    x = np.arange(len(chosen))
    ax.errorbar(
        x,
        [r.mc_estimate for r in chosen],
        yerr=[
            [r.mc_estimate - r.mc_low for r in chosen],
            [r.mc_high - r.mc_estimate for r in chosen],
        ],
        fmt="o",
        label="Drake Monte Carlo (95% Wilson)",
    )
    ax.plot(x, [r.model_point for r in chosen], "x", markersize=9, label="model")
    ax.plot(x, [r.model_bound for r in chosen], "v", label="model lower bound")
    ax.set_xticks(x, [f"{r.event} {r.algorithm}\n{r.condition}" for r in chosen], fontsize=7)
    ax.set_title(state)
    ax.set_ylabel("reliability")
    ax.set_ylim(0, 1.05)
axes[0].legend(fontsize=8)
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

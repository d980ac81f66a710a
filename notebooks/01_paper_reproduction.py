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
# # 01 — The paper's experiment on Table 1
#
# Lima & Saridis' Grab-Strut machine (with the a priori pseudo-event `e0` of `docs/design.md`):
# independent runs of the two-level HLSA, the lights going off half way without the machine being
# told, reliability estimates with a forgetting factor. The curves are the paper's Figures 1–2:
# probability and `1 - R + rho C` of every alternative against iterations, averaged over runs.

# %% tags=["parameters"]
runs = 50
iterations = 800
seed = 0

# %%
import matplotlib.pyplot as plt
import numpy as np

from im_drake import ExperimentSettings, load_machine, run_experiment
from im_drake.figures import plot_curves
from im_drake.results import phase_reports

machine = load_machine()
settings = ExperimentSettings.paper(runs, iterations, seed)
result = run_experiment(machine, settings, keep_trajectories=True)
print(f"{runs} runs x {iterations} iterations in {result.learning_seconds:.2f} s")

# %%
plot_curves(result, decisions=["e2", "e3", "S", "B"])
plt.show()

# %% [markdown]
# ## Learned against the off-line optimum
#
# At the end of each phase, the most probable task and algorithms (mean probabilities over runs)
# against the optimum enumerated from the machine file's reliabilities.

# %%
for report in phase_reports(result):
    state = machine.states[report.phase.state]
    print(f"{state}, iterations {report.phase.first}-{report.phase.last}")
    print(f"  optimum  J={report.optimum.objective:.3f}  {report.optimum.label}")
    print(f"  learned  J={report.learned.objective:.3f}  {report.learned.label}")

# %% [markdown]
# ## How many runs have switched?
#
# The fraction of runs whose most probable start production is the a priori pose (`S -> e0 A`),
# per iteration: the switch from stereo after the lights go off, run by run.

# %%
prior = [i for i, a in enumerate(result.alternatives) if a.name == "S -> e0 A"][0]
stereo = [i for i, a in enumerate(result.alternatives) if a.name == "S -> e3 A"][0]
probability = result.trajectories[:, 0, 0]  # [iteration, alternative, run]
switched = (probability[:, prior] > probability[:, stereo]).mean(axis=-1)
fig, ax = plt.subplots(figsize=(6, 3))
ax.plot(np.arange(1, iterations + 1), switched)
ax.axvline(iterations // 2, color="0.5", ls="--")
ax.set_xlabel("iterations")
ax.set_ylabel("runs preferring the prior")
ax.set_ylim(0, 1)
plt.show()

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
# # 03 — Learned against optimal: Drake in the loop, Storm verification, Pareto front
#
# 1. The off-line optimal design per lights state, from a Drake Monte Carlo of every primitive
#    (grasps conditional on the pose source).
# 2. The HLSA learning in Drake with the state observed, lights on for the first half, off for
#    the second: its learned J against iterations, with the Monte Carlo band; in what fraction of
#    runs the learned argmin is the optimum, and from which iteration — with the paper's
#    Coordination automata (one per event) and with automata keyed by the task (context), side by
#    side.
# 3. Storm: the learned machine (on the paper's Table 1) verified as a DTMC against the optimum,
#    and the reliability–cost Pareto front with the J-optimal design marked.

# %% tags=["parameters"]
runs = 8
iterations = 400
episodes = 300
workers = 2
seed = 0

# %%
import matplotlib.pyplot as plt
import numpy as np

from analysis.convergence import convergence
from analysis.drake_design import conditional_optimum
from analysis.grab_strut import STATE_NAMES, conditional_table, measured_reliabilities
from analysis.model_checking import pareto_front, plot_pareto_front, verify_learned
from im_drake import ExperimentSettings, Schedule, load_machine, run_experiment
from im_drake.design import enumerate_designs
from im_drake.results import learned_probabilities
from systems.environment import DrakeEnvironment
from systems.primitives import all_cases

drake_machine = load_machine("grab-strut-drake")
cases = all_cases()
measured = measured_reliabilities(cases, episodes, seed, workers)
optimum = conditional_optimum(
    drake_machine, conditional_table({k: p.estimate for k, p in measured.items()}, drake_machine)
)
for state, design in optimum.items():
    print(f"{state}: {design.label}  J={design.objective:.3f}  R={design.reliability:.3f}")

# %% [markdown]
# ## The HLSA in Drake

# %%
results = {}
for coordination in ("event", "task"):
    settings = ExperimentSettings(
        runs=runs,
        iterations=iterations,
        schedule=Schedule.switch(0, 1, at=iterations // 2),
        observed=True,
        coordination=coordination,
        seed=seed,
    )
    results[coordination] = run_experiment(
        drake_machine, settings, DrakeEnvironment, workers=workers, keep_trajectories=True
    )
    print(f"{coordination}: {results[coordination].learning_seconds:.0f} s")

# %% [markdown]
# Learned J of e2's algorithms (per-event automata) in each state's phase, against the Monte
# Carlo reliability of the same algorithm after the pose source the optimum uses (band: 95%
# Wilson interval mapped to J).

# %%
result = results["event"]
fig, axes = plt.subplots(1, 2, figsize=(11, 3.6), sharey=True)
half = iterations // 2
for state, ax in enumerate(axes):
    source = optimum[STATE_NAMES[state]].algorithm_per_event.get("e3", "prior")
    phase = slice(0, half) if state == 0 else slice(half, iterations)
    steps = np.arange(1, iterations + 1)[phase]
    for i, alternative in enumerate(result.alternatives):
        if alternative.decision != "e2":
            continue
        (line,) = ax.plot(steps, result.mean[phase, 1, state, i], label=alternative.name)
        cost = drake_machine.rho * drake_machine.event("e2").algorithms[0].cost
        low, high = measured[("e2", alternative.name, STATE_NAMES[state], source)].interval()
        ax.fill_between(steps, 1 - high + cost, 1 - low + cost, color=line.get_color(), alpha=0.15)
    ax.set_title(f"{STATE_NAMES[state]} (MC band after {source})")
    ax.set_xlabel("iterations")
axes[0].set_ylabel("estimated 1 - R + rho C")
axes[0].legend(fontsize=8)
plt.show()

# %% [markdown]
# Fraction of runs whose learned argmin equals the off-line optimum, per state's phase.

# %%
fig, ax = plt.subplots(figsize=(7, 3.4))
for coordination, result in results.items():
    for state in (0, 1):
        report = convergence(result, state, optimum[STATE_NAMES[state]])
        phase = slice(0, half) if state == 0 else slice(half, iterations)
        ax.plot(
            np.arange(1, iterations + 1)[phase],
            report.fraction[phase],
            "-" if coordination == "event" else "--",
            label=f"{coordination}-keyed, {STATE_NAMES[state]}",
        )
        print(
            f"{coordination}-keyed, {STATE_NAMES[state]}: final fraction "
            f"{report.fraction[phase][-1]:.2f}"
        )
ax.set_xlabel("iterations")
ax.set_ylabel("runs at the optimum")
ax.set_ylim(0, 1)
ax.legend(fontsize=8)
plt.show()

# %% [markdown]
# ## Storm: the learned machine on Table 1, and the Pareto front

# %%
paper = load_machine()
table_run = run_experiment(
    paper,
    ExperimentSettings(
        runs=runs * 6,
        iterations=3 * iterations,
        schedule=Schedule.constant(0),
        observed=True,
        seed=seed,
    ),
)
verification = verify_learned(
    paper,
    0,
    learned_probabilities(table_run, 3 * iterations, 0),
    properties=['P>=0.6 [F "success"]', 'P=? [F "success"]'],
)
print(
    f"learned: P(success) {verification.success_probability:.3f}, expected J "
    f"{verification.expected_objective:.3f}; optimum {verification.optimum.label} J "
    f"{verification.optimum.objective:.3f}; most probable {verification.most_probable.label}"
)
print(verification.properties)

# %%
front = pareto_front(paper, 0)
plot_pareto_front(front, enumerate_designs(paper, 0), paper.rho)
plt.show()

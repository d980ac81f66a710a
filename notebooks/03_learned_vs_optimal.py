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
# 3. Learning schemes side by side in Drake: the paper's Fu scheme with one automaton per event
#    against KL-UCB with context keying, against the table prediction of the same comparison.
# 4. Storm: the optimum of the Drake machine with the grasps conditional on the pose source, and
#    the Drake-learned machine verified as a DTMC against it; the learned machine on the paper's
#    Table 1 verified as a DTMC against the optimum, and the reliability–cost Pareto front with the
#    J-optimal design marked.

# %% tags=["parameters"]
runs = 8
iterations = 800
episodes = 300
workers = 2
seed = 0
compare_runs = 16  # Drake runs per scheme in the side-by-side comparison
prediction_runs = 500  # table runs per scheme for its prediction
cache_dir = None  # a folder: Drake runs are kept there and re-used when asked for again

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from analysis.convergence import convergence, near_optimal
from analysis.grab_strut.drake_learning import drake_learning
from analysis.grab_strut.reliability import (
    STATE_NAMES,
    conditional_table,
    measured_reliabilities,
    model_predictions,
)
from analysis.model_checking import (
    pareto_front,
    plot_pareto_front,
    storm_optimum,
    verify_learned,
)
from im_drake import ExperimentSettings, Schedule, load_machine, run_experiment
from im_drake.design import enumerate_designs, optimal_designs
from im_drake.results import learned_probabilities, phases
from systems.grab_strut.primitive_specs import GRASP_EVENTS
from systems.grab_strut.primitives import all_cases
from systems.grab_strut.scenario import GrabStrutScenario


def cached(name: str) -> Path | None:
    return Path(cache_dir) / name if cache_dir else None


drake_machine = load_machine("grab-strut-drake")
cases = all_cases()
measured = measured_reliabilities(cases, episodes, seed, workers, cache=cached("monte-carlo.json"))
measured_table = conditional_table({k: p.estimate for k, p in measured.items()}, drake_machine)
optimum = optimal_designs(drake_machine, measured_table)
for state, design in optimum.items():
    print(f"{state}: {design.label}  J={design.objective:.3f}  R={design.reliability:.3f}")

# %% [markdown]
# The same optimum by Storm: the Drake machine as a PRISM MDP whose grasp reliabilities are
# selected by the pose source chosen at run time (the e3 algorithm, or the prior through e0), from
# the Monte Carlo table, next to the enumeration.

# %%
for state, name in enumerate(STATE_NAMES):
    storm = storm_optimum(drake_machine, state, measured_table)
    print(
        f"{name}: Storm {storm.design.label}  J={storm.value:.6f} ({storm.seconds:.2f} s, "
        f"{storm.states} states); enumeration {optimum[name].label}  "
        f"J={optimum[name].objective:.6f}"
    )

# %% [markdown]
# ## The HLSA in Drake

# %%
results = {}
for coordination in ("event", "task"):
    results[coordination] = drake_learning(
        coordination,
        runs,
        iterations,
        seed,
        workers,
        cache=cached(f"drake-learning-{coordination}.npz"),
    )
    print(
        f"{coordination}-keyed Coordination: {runs} runs x {iterations} iterations, "
        f"learning {results[coordination].learning_seconds:.0f} s"
    )

# %% [markdown]
# Learned J of every algorithm with a choice (per-event automata, mean over runs) in each state's
# phase, against the model's point value (dotted) and the Monte Carlo band (95% Wilson interval
# mapped to J). A grasp's reference is its reliability after the pose source the state's optimum
# uses; the per-event automaton pools grasps after every source.

# %%
result = results["event"]
# each lights state's phase of the schedule: iterations first..last (from 1)
phase_of = {phase.state: phase for phase in phases(result)}
window = {state: slice(p.first - 1, p.last) for state, p in phase_of.items()}
models = model_predictions(cases, GrabStrutScenario())
events_with_choice = [e.id for e in drake_machine.events if len(e.algorithms) > 1]
fig, axes = plt.subplots(
    len(events_with_choice), 2, figsize=(11, 2.6 * len(events_with_choice)), sharex=True
)
for state, name in enumerate(STATE_NAMES):
    source = optimum[name].algorithm_per_event.get("e3", "prior")
    phase = window[state]
    steps = np.arange(1, iterations + 1)[phase]
    for ax, event_id in zip(axes[:, state], events_with_choice, strict=True):
        event = drake_machine.event(event_id)
        condition = source if event_id in GRASP_EVENTS else ""
        for i, alternative in enumerate(result.alternatives):
            if alternative.decision != event_id:
                continue
            algorithm = event.algorithms[event.algorithm_index(alternative.name)]
            cost = drake_machine.rho * algorithm.cost
            key = (event_id, alternative.name, name, condition)
            (line,) = ax.plot(steps, result.mean[phase, 1, state, i], label=alternative.name)
            low, high = measured[key].interval()
            ax.fill_between(
                steps, 1 - high + cost, 1 - low + cost, color=line.get_color(), alpha=0.15
            )
            ax.axhline(1 - models[key].point + cost, color=line.get_color(), linestyle=":")
        ax.set_title(f"{event_id}, {name}" + (f" (after {source})" if condition else ""))
        ax.legend(fontsize=7)
for ax in axes[:, 0]:
    ax.set_ylabel("1 - R + rho C")
for ax in axes[-1]:
    ax.set_xlabel("iterations")
fig.tight_layout()
plt.show()

# %% [markdown]
# Fraction of runs whose learned argmin (least estimated J at every automaton along the design)
# is the off-line optimum, per state's phase; at the end of the phase, how many runs have settled
# on it and from which iteration (median over those runs). Right: the same against the designs
# within `tolerance` of the optimal J (near-ties the Monte Carlo cannot separate count as optimal).

# %%
tolerance = 0.01
near = {
    name: near_optimal(enumerate_designs(drake_machine, state, measured_table), tolerance)
    for state, name in enumerate(STATE_NAMES)
}
for name, designs in near.items():
    print(f"{name}: within {tolerance} of J* = {optimum[name].objective:.3f}:")
    for design in designs:
        print(f"    {design.label}  J={design.objective:.3f}")
fig, axes = plt.subplots(1, 2, figsize=(12, 3.6), sharey=True)
for coordination, result in results.items():
    for state, name in enumerate(STATE_NAMES):
        phase = window[state]
        steps = np.arange(1, iterations + 1)[phase]
        style = "-" if coordination == "event" else "--"
        for ax, target, what in (
            (axes[0], optimum[name], "the optimum"),
            (axes[1], near[name], f"within {tolerance} of J*"),
        ):
            report = convergence(result, state, target)
            ax.plot(steps, report.fraction[phase], style, label=f"{coordination}-keyed, {name}")
            print(
                f"{coordination}-keyed, {name}, {what}: {report.fraction[phase][-1]:.2f} of runs "
                f"at iteration {phase_of[state].last} (most over the phase "
                f"{report.fraction[phase].max():.2f}); {report.settling()}"
            )
axes[0].set_title("learned argmin = the optimum")
axes[1].set_title(f"learned argmin within {tolerance} of J*")
for ax in axes:
    ax.set_xlabel("iterations")
    ax.set_ylim(0, 1)
axes[0].set_ylabel("fraction of runs")
axes[0].legend(fontsize=8)
plt.show()

# %% [markdown]
# Storm on the Drake-learned machine (per-event automata): the DTMC of the mean learned
# probabilities at the end of each state's phase, the grasps succeeding with the Monte Carlo
# reliability given the pose source drawn in each task, against the conditional optimum.

# %%
for state, name in enumerate(STATE_NAMES):
    end_of_phase = phase_of[state].last
    drake_check = verify_learned(
        drake_machine,
        state,
        learned_probabilities(results["event"], end_of_phase, state),
        measured_table,
    )
    print(
        f"{name} (iteration {end_of_phase}): P(success) {drake_check.success_probability:.3f}, "
        f"expected J {drake_check.expected_objective:.3f}; optimum {drake_check.optimum.label} "
        f"J {drake_check.optimum.objective:.3f}; most probable {drake_check.most_probable.label}"
    )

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

# %% [markdown]
# The Drake machine's reliability–cost front in each state, every design scored given its own
# pose source (Monte Carlo table), with the J-optimal design for its rho marked.

# %%
fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True)
for state, ax in enumerate(axes):
    plot_pareto_front(
        pareto_front(drake_machine, state, measured_table),
        enumerate_designs(drake_machine, state, measured_table),
        drake_machine.rho,
        ax=ax,
    )
    ax.set_title(f"Drake machine, {STATE_NAMES[state]}")
plt.show()


# %% [markdown]
# ## Learning schemes side by side in Drake
#
# The paper's Fu scheme with one Coordination automaton per event (`fu@event`) against KL-UCB+
# (`klucb`) and ESCB (`escb`, the learners' benchmark's pick) with the machine's contexts (the
# grasps keyed by the pose source, prior or stereo), all with Drake in the loop: state observed,
# lights on for the first half, off for the second. J* and the true J of each recommended design
# come from the Drake Monte Carlo's conditional table (`grab-strut-drake-table`). Beside it, the
# table prediction: the same comparison on that table with many runs; the Drake fraction at the
# optimum at the end of each phase must lie in the prediction's binomial 95% interval for that
# many runs.

# %%
import json
from dataclasses import replace

from scipy import stats

from im_drake.compare import CompareSettings, compare, format_table
from systems.environment import make_drake_environment

drake_table = load_machine("grab-strut-drake-table")
compare_schemes = ("fu@event", "klucb", "escb")
switch = iterations // 2
compare_settings = CompareSettings(
    schemes=compare_schemes,
    runs=compare_runs,
    iterations=iterations,
    schedule=((1, 0), (switch + 1, 1)),
    observed=True,
    seed=seed,
)


def fingerprint_of(scheme: str) -> str:
    """The settings of one scheme's comparison: each Drake run's episodes come from its own seed,
    whatever the other schemes, so each scheme's runs are kept (and re-used) on their own."""
    return json.dumps(replace(compare_settings, schemes=(scheme,)).as_dict(), sort_keys=True)


drake_within = {}
for scheme in compare_schemes:
    cache = cached(f"drake-compare-{scheme}.npz")
    if cache is not None and cache.exists():
        stored = np.load(cache, allow_pickle=False)
        if str(stored["fingerprint"]) != fingerprint_of(scheme):
            raise ValueError(f"{cache} holds another comparison: delete it to measure again")
        drake_within[scheme] = stored["within"]
missing = tuple(s for s in compare_schemes if s not in drake_within)
if missing:
    drake_result = compare(
        drake_machine,
        replace(compare_settings, schemes=missing),
        drake_table,
        make_drake_environment,
        workers=workers,
    )
    print(format_table(drake_result, [switch, iterations]))
    for curves in drake_result.curves:
        drake_within[curves.scheme] = curves.within
        cache = cached(f"drake-compare-{curves.scheme}.npz")
        if cache is not None:
            fingerprint = np.array(fingerprint_of(curves.scheme))
            np.savez(cache, fingerprint=fingerprint, within=curves.within)
prediction = compare(
    drake_table,
    CompareSettings(
        schemes=compare_schemes,
        runs=prediction_runs,
        iterations=iterations,
        schedule=((1, 0), (switch + 1, 1)),
        observed=True,
        seed=seed,
    ),
)
predicted = {c.scheme: c.within for c in prediction.curves}
rows = []
for scheme in compare_schemes:
    for at in (switch, iterations):
        k = int(drake_within[scheme][at - 1].sum())
        p = float(predicted[scheme][at - 1].mean())
        low, high = stats.binom.interval(0.95, compare_runs, p)
        agrees = low <= k <= high
        rows.append((scheme, at, k, p, low, high, agrees))
print(
    "| scheme | iteration | Drake: runs within 0.01 of J* | table prediction | 95% range | agrees |"
)
print("|---|---|---|---|---|---|")
for scheme, at, k, p, low, high, agrees in rows:
    print(
        f"| {scheme} | {at} | {k}/{compare_runs} | {p:.2f} | {low:.0f}-{high:.0f} of "
        f"{compare_runs} | {'yes' if agrees else 'no'} |"
    )

# %%
fig, ax = plt.subplots(figsize=(8, 3.6))
t = np.arange(1, iterations + 1)
for scheme in compare_schemes:
    (line,) = ax.plot(t, drake_within[scheme].mean(axis=1), lw=1.3, label=f"{scheme}, Drake")
    ax.plot(
        t, predicted[scheme].mean(axis=1), ls=":", color=line.get_color(), label=f"{scheme}, table"
    )
ax.axvline(switch, color="0.5", ls="--", lw=0.8)
ax.set_xlabel("iterations")
ax.set_ylabel("runs within 0.01 of J*")
ax.set_ylim(0, 1.02)
ax.legend(fontsize=8)
ax.grid(alpha=0.3)
plt.show()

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
# # 04 — The reactor: a second Intelligent Machine in Drake
#
# Temperature regulation of the Van de Vusse CSTR (`systems/reactor/`, `docs/reactor.md`): the
# machine `reactor-drake` chooses one sensor or redundant sensors, an estimator (moving average,
# filterpy's Kalman and unscented filters) and a controller (two PI tunings, Drake's LQR, an MPC
# solved through cvxpy, or a PI tuned by a relay experiment), in two environment states: the
# thermocouple clean or fouled.
#
# 1. The plant's response under each controller, and the estimators' errors, in one episode.
# 2. The Drake Monte Carlo of every primitive against the model-based prediction from the
#    linearised plant (`analysis/reactor/models.py`): the agreement table judged by Holm's
#    correction, and where the model falls short, part by part of the spec.
# 3. The off-line optimum per state, and the HLSA learning with Drake in the loop against the
#    prediction the Monte Carlo's table makes for it.

# %% tags=["parameters"]
episodes = 200  # Monte Carlo episodes per case (docs/reactor-analyze's size)
workers = 2
seed = 0
response_seed = 3  # the episode the responses and the estimators' errors are drawn from
shortfall_episodes = 40  # Drake episodes per rejected regulation row, trajectories kept
compare_runs = 4  # Drake-in-the-loop learning runs
iterations = 400
prediction_runs = 200  # table runs for the prediction
distribution_free = True  # the Chebyshev SDP bounds (most of the model's time)
cache_dir = None  # a folder: Drake runs are kept there and re-used when asked for again

# %%
import json
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Markdown, display
from scipy import stats

from analysis.agreement import agreement_rows, family_verdict, markdown_table
from analysis.reactor.measure import measured_reliabilities, reliability_table
from analysis.reactor.models import MODELLED_EVENTS, model_predictions
from analysis.reactor.responses import CONTROLLERS, Stations, controller_response, estimator_logs
from analysis.reactor.shortfall import shortfall_markdown, shortfalls
from analysis.reactor.table import table_machine_text
from im_drake import load_machine
from im_drake.compare import CompareSettings, compare
from im_drake.design import optimal_designs
from systems.environment import make_drake_environment
from systems.reactor.estimators import ESTIMATORS, SENSOR_SETS
from systems.reactor.primitive_specs import STATE_NAMES
from systems.reactor.primitives import all_cases
from systems.reactor.scenario import ReactorScenario


def cached(name: str) -> Path | None:
    return Path(cache_dir) / name if cache_dir else None


scenario = ReactorScenario()
machine = load_machine("reactor-drake")
stations = Stations(scenario)
minutes = 60.0  # per hour: the station's time is in hours
spec = scenario.regulate

# %% [markdown]
# ## The plant under each controller
#
# One episode (the same draws for every controller: inlet, sensor noise), the thermocouple
# clean, both sensors read by the Kalman filter, as a controller's Monte Carlo trial runs it:
# the observe window with Q̇ open loop, the relay experiment for the tuned PIs, then the
# regulation window with the set point at 135 °C and the inlet temperature stepped by +3 K half
# way (dotted). The band is ±ΔT about the set point, the dashed line the safety limit.

# %%
responses = {c: controller_response(stations, 0, response_seed, c) for c in CONTROLLERS}
fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
for name, response in responses.items():
    logs = [log for log in (response.observe, response.tune, response.regulate) if log]
    times = np.concatenate([log.times for log in logs]) * minutes
    (line,) = top.plot(times, np.concatenate([log.states[:, 2] for log in logs]), label=name)
    bottom.plot(times, np.concatenate([log.heat for log in logs]), color=line.get_color())
    verdict = "meets" if response.outcome.success else "fails"
    error = response.outcome.error
    detail = response.outcome.fault or f"largest |T_R - T_set| in the final window {error:.2f} K"
    print(f"{name}: {verdict} the regulation spec ({detail})")
last = responses["LQR"].regulate
step_at = last.times[len(last.times) // 2] * minutes
top.axhspan(spec.setpoint - spec.tolerance, spec.setpoint + spec.tolerance, color="0.9")
top.axhline(spec.safety_limit, color="tab:red", linestyle="--", linewidth=0.8)
for ax in (top, bottom):
    ax.axvline(step_at, color="0.5", linestyle=":", linewidth=0.8)
top.set_ylabel("T_R (°C)")
bottom.set_ylabel("Q̇ (kJ/h)")
bottom.set_xlabel("minutes (each controller's episode from its own start)")
top.legend(fontsize=7, ncol=3)
fig.tight_layout()
plt.show()

# %% [markdown]
# ## The estimators' errors
#
# The observe window (6 minutes, Q̇ stepped to a known value) of the same episode under every
# sensor set and estimator: the error T̂_R - T_R at each sample, clean (left) and fouled (right,
# the thermocouple lagging 20 s and offset). The spec is RMS(T̂_R - T_R) <= ε over the window
# (dashed: ±ε).

# %%
eps = scenario.estimate.eps
fig, axes = plt.subplots(len(SENSOR_SETS), 2, figsize=(10, 7), sharex=True, sharey=True)
for state, name in enumerate(STATE_NAMES):
    logs = estimator_logs(stations, state, response_seed)
    for row, sensors in enumerate(SENSOR_SETS):
        ax = axes[row, state]
        for estimator in ESTIMATORS:
            log, rms = logs[(sensors, estimator)]
            ax.plot(
                log.times * minutes,
                log.estimates[:, 2] - log.states[:, 2],
                label=f"{estimator} (RMS {rms:.2f} K)",
            )
        for bound in (-eps, eps):
            ax.axhline(bound, color="0.5", linestyle="--", linewidth=0.8)
        ax.set_title(f"{name}, sensors {sensors}", fontsize=9)
        ax.legend(fontsize=7)
for ax in axes[:, 0]:
    ax.set_ylabel("T̂_R - T_R (K)")
for ax in axes[-1]:
    ax.set_xlabel("minutes")
axes[0, 0].set_ylim(-2, 2)
fig.tight_layout()
plt.show()

# %% [markdown]
# ## The Drake Monte Carlo
#
# `episodes` episodes of every primitive in every state and condition (a controller's trial
# reads both sensors and runs its condition's estimator first), with 95% Wilson intervals. The
# estimators' reliabilities and their mean RMS error:

# %%
cases = all_cases()
measured = measured_reliabilities(
    cases, episodes, seed, workers=workers, cache=cached("reactor-monte-carlo.json")
)
lines = ["| estimator | sensors | clean R [95%] | clean RMS K | fouled R [95%] | fouled RMS K |"]
lines.append("|---|---|---|---|---|---|")
for estimator in ESTIMATORS:
    for sensors in SENSOR_SETS:
        cells = []
        for name in STATE_NAMES:
            p = measured[("estimate", estimator, name, sensors)]
            low, high = p.interval()
            cells += [f"{p.estimate:.3f} [{low:.3f}, {high:.3f}]", f"{p.mean_error:.3f}"]
        lines.append(f"| {estimator} | {sensors} | " + " | ".join(cells) + " |")
display(Markdown("\n".join(lines)))

# %% [markdown]
# ## Predicted against measured
#
# The linearised model's reliability of every estimator and controller row (the relay and the
# PI it tunes switch: measured only) against the Monte Carlo, judged over the family by exact
# binomial tests with Holm's correction at a family-wise 5%.

# %%
modelled = [key for key in measured if key[0] in MODELLED_EVENTS]
models = model_predictions(modelled, scenario, distribution_free)
rows = agreement_rows(models, {key: measured[key] for key in modelled})
display(Markdown(markdown_table(rows)))
verdict = family_verdict(rows)
print(
    f"Holm: {verdict.rows - verdict.disagreeing}/{verdict.rows} rows agree, the bound holds in "
    f"{verdict.rows - verdict.bounds_failing}/{verdict.rows}"
)

# %% [markdown]
# Per row: the Monte Carlo's 95% interval (bar) and the model's point (cross, red where Holm's
# correction rejects the row).

# %%
fig, axes = plt.subplots(2, 1, figsize=(13, 7), sharey=True)
for name, ax in zip(STATE_NAMES, axes, strict=True):
    chosen = [r for r in rows if r.state == name]
    x = np.arange(len(chosen))
    ax.errorbar(
        x,
        [r.mc_estimate for r in chosen],
        yerr=[
            [r.mc_estimate - r.mc_low for r in chosen],
            [r.mc_high - r.mc_estimate for r in chosen],
        ],
        fmt="o",
        markersize=4,
        label=f"Drake Monte Carlo (95% Wilson, {episodes} episodes)",
    )
    ax.scatter(
        x,
        [r.model_point for r in chosen],
        marker="x",
        c=["k" if r.agrees else "tab:red" for r in chosen],
        zorder=3,
        label="model (red: rejected by Holm)",
    )
    ax.set_xticks(x, [f"{r.event} {r.algorithm}\n{r.condition}" for r in chosen], fontsize=6)
    ax.set_title(name)
    ax.set_ylabel("reliability")
    ax.set_ylim(-0.05, 1.05)
axes[0].legend(fontsize=7, loc="center left")
fig.tight_layout()
plt.show()

# %% [markdown]
# Where the model falls short: each rejected regulation row's spec part by part (the final band,
# the safety limit over the whole window, the product band), the model's Gaussian probability
# against the fraction of Drake episodes meeting it, and the spread of T_R at the hottest sample
# of the mean trajectory.

# %%
display(Markdown(shortfall_markdown(shortfalls(rows, scenario, seed, shortfall_episodes))))

# %% [markdown]
# ## Learned against optimal
#
# The off-line optimum per state from the Monte Carlo and from the model (the model takes the
# Monte Carlo's values where it has none), then the HLSA (`escb` with the machine's contexts,
# the state observed, the thermocouple clean for the first half of the iterations and fouled
# for the second) with Drake in the loop, against the prediction the Monte Carlo's table twin
# makes for the same comparison with many runs: the Drake fraction of runs within 0.01 of J*
# at the end of each phase must lie in the binomial 95% range of the prediction.

# %%
estimates = {key: p.estimate for key, p in measured.items()}
points = {**estimates, **{key: m.point for key, m in models.items()}}
for source, values in (("Monte Carlo", estimates), ("model", points)):
    for name, design in optimal_designs(machine, reliability_table(values, machine)).items():
        print(f"{source}, {name}: {design.label}  J={design.objective:.3f}")
with tempfile.TemporaryDirectory() as folder:
    twin_path = Path(folder) / "reactor_drake_table.toml"
    twin_path.write_text(table_machine_text(measured, episodes, seed), encoding="utf-8")
    twin = load_machine(twin_path)

switch = iterations // 2
settings = CompareSettings(
    schemes=("escb",),
    runs=compare_runs,
    iterations=iterations,
    schedule=((1, 0), (switch + 1, 1)),
    observed=True,
    seed=seed,
)
fingerprint = json.dumps({**settings.as_dict(), "episodes": episodes}, sort_keys=True)
cache = cached("reactor-drake-compare.npz")
if cache is not None and cache.exists():
    stored = np.load(cache, allow_pickle=False)
    if str(stored["fingerprint"]) != fingerprint:
        raise ValueError(f"{cache} holds another comparison: delete it to measure again")
    drake_within = stored["within"]
else:
    drake = compare(machine, settings, twin, make_drake_environment, workers=workers)
    drake_within = drake.curves[0].within
    if cache is not None:
        np.savez(cache, fingerprint=np.array(fingerprint), within=drake_within)
prediction = compare(
    twin,
    CompareSettings(
        schemes=("escb",),
        runs=prediction_runs,
        iterations=iterations,
        schedule=((1, 0), (switch + 1, 1)),
        observed=True,
        seed=seed,
    ),
)
predicted = prediction.curves[0].within
lines = [
    "| state | iteration | Drake: runs within 0.01 of J* | table prediction | 95% range | agrees |",
    "|---|---|---|---|---|---|",
]
for name, at in zip(STATE_NAMES, (switch, iterations), strict=True):
    k = int(drake_within[at - 1].sum())
    p = float(predicted[at - 1].mean())
    low, high = stats.binom.interval(0.95, compare_runs, p)
    agrees = "yes" if low <= k <= high else "no"
    lines.append(
        f"| {name} | {at} | {k}/{compare_runs} | {p:.2f} | {low:.0f}-{high:.0f} | {agrees} |"
    )
display(Markdown("\n".join(lines)))

# %%
fig, ax = plt.subplots(figsize=(8, 3.4))
t = np.arange(1, iterations + 1)
ax.plot(t, drake_within.mean(axis=1), label=f"escb, Drake ({compare_runs} runs)")
ax.plot(t, predicted.mean(axis=1), ls=":", label=f"escb, table ({prediction_runs} runs)")
ax.axvline(switch, color="0.5", ls="--", lw=0.8)
ax.set_xlabel("iterations (the thermocouple fouls after the dashed line)")
ax.set_ylabel("runs within 0.01 of J*")
ax.set_ylim(0, 1.02)
ax.legend(fontsize=8)
plt.show()

"""Benchmark of the learning schemes: each learning target beside its figure.

On the shipped conditional table of the Drake machine (``grab-strut-drake-table``: the Drake Monte
Carlo's reliabilities, grasps conditional on the pose source), every scheme with context keying
and the paper's Fu scheme with one automaton per event, state observed, each state learned from
its start (``im_drake.compare``: the recommended design within 0.01 of J*, the policy's expected J
minus J*, the regret):

- lights on: >= 0.65 of runs within 0.01 of J* at iteration 400, >= 0.90 by 1000; E[J] - J* <=
  0.05 at 400; regret over the first 400 iterations <= 35;
- lights off: >= 0.75 within 0.01 of J* at 400;
- the lights going off at 400 without the machine being told: >= 0.65 within 0.01 of the
  lights-off optimum 400 iterations later, while keeping >= 0.60 with the lights on at 400;
- with model-informed priors (the project's own model-based reliabilities, ``analysis``): >= 0.95
  at 400 in both states; with a wrong model (the MSD ordering after stereo reversed): >= 0.65 by
  1000.

On the paper's Table 1 machine (the paper's protocol, unobserved, lights off after 400): e2's
sub-optimality (the expected J of e2's choice minus the best) <= 0.012 at 400 and <= 0.002 at 2000
(stationary, lights on), <= 0.05 at 800 (400 after the unobserved switch).

On the shipped coupled machine (``sense-filter-control``: the sensor decides which filter works;
with the plant quiet the optimum takes the sensor whose own J is 0.01 worse), state observed, each
state from its start, the decision rule (docs/design.md, "Decisions for what follows") beside the
previous local rule (``local=1``): the best posterior scheme >= 0.65 within 0.01 of J* at 400
and >= 0.85 at 1000 in every state, and in no state below the local rule.

Speed: every scheme 500 runs x 800 iterations on the conditional table in <= 2 s on one core;
the decision rule's price: on a machine of 16,384 tasks whose every task opens with a sensor that
decides a later event's automaton (``im_drake.synthetic.sensed_chain``), an iteration costs at most
5x one on the same machine without the context (100 runs, one core; the numpy iteration, and
Fu's compiled one).

Each fraction is printed with its 95% Wilson interval. A target set at what a scheme reaches on
average is met by one seed's 500 runs about half the time, so the three leading stationary schemes
and the chosen tracking scheme are measured again on ``--confirm`` further seeds (default 4: seeds
11-14, never used to choose a scheme or a parameter), pooled: that figure tells whether the scheme
reaches the target or only one seed did.

Run: ``python3 benchmarks/bench_learners.py`` (``--runs 100`` for a shorter run; ``--prior FILE``
to pass an ``agreement.csv`` instead of computing the model, which needs pydrake).
"""

from __future__ import annotations

import argparse
import csv
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy import stats
from threadpoolctl import threadpool_limits

from im_drake.compare import CompareSettings, compare
from im_drake.design import conditional_reliabilities
from im_drake.learner import Learner
from im_drake.machine_file import load_machine, parse_machine
from im_drake.priors import load_prior
from im_drake.schemes import parse_scheme
from im_drake.synthetic import sensed_chain

TABLE = load_machine("grab-strut-drake-table")
PAPER = load_machine()
COUPLED = load_machine("sense-filter-control")
COUPLED_SCHEMES = ("thompson", "klucb", "escb")
SCHEMES = (
    "fu@event",
    "fu",
    "pursuit",
    "thompson",
    "klucb",
    "klucb:base=0.5",
    "escb",
    "discounted-thompson:discount=0.996",
    "cd-thompson",
)
UNOBSERVED = (
    "thompson",
    "discounted-thompson:discount=0.996",
    "discounted-klucb:discount=0.996,base=0.75",
    "sliding-klucb:window=300",
    "sliding-klucb:window=350",
    "cd-thompson",
)
"""discounted-klucb's parameters were chosen on seeds 1-6 (a grid of discount 0.995-0.997, base
0.75-1), sliding-klucb's windows on seeds 1-8 (250, 300, 350; 400, the benchmark's whole time
after the switch, left out), not on the benchmark's seeds."""
PRIOR_SCHEME = "thompson:trust=0.7"
PRIOR_STRENGTH = 200.0


def curves_of(result, scheme: str):
    """One scheme's curves in a comparison."""
    return next(c for c in result.curves if c.scheme == scheme)


def within(result, scheme: str, iteration: int) -> float:
    return float(curves_of(result, scheme).within[iteration - 1].mean())


def gap(result, scheme: str, iteration: int) -> float:
    return float(curves_of(result, scheme).gap[iteration - 1].mean())


def regret(result, scheme: str, iteration: int) -> float:
    return float(curves_of(result, scheme).regret[iteration - 1].mean())


def fraction(values: np.ndarray, target: float) -> str:
    """A fraction of runs with its 95% Wilson interval, beside its target."""
    k, n = int(values.sum()), values.size
    interval = stats.binomtest(k, n).proportion_ci(0.95, method="wilson")
    met = k / n >= target
    return (
        f"{k / n:7.3f}  [{interval.low:.3f}, {interval.high:.3f}] of {n} runs  "
        f"(>= {target:g}: {'met' if met else 'MISSED'})"
    )


def runs_within(result, scheme: str, iteration: int) -> np.ndarray:
    return curves_of(result, scheme).within[iteration - 1]


def mean_verdict(values: np.ndarray, target: float) -> str:
    """The mean over runs of a figure that must stay at or below its target, with its standard
    error."""
    mean, error = float(values.mean()), float(values.std(ddof=1) / np.sqrt(values.size))
    return f"{mean:7.3f} +- {error:.3f}  (<= {target:g}: {'met' if mean <= target else 'MISSED'})"


def verdict(value: float, target: float, at_least: bool) -> str:
    met = value >= target if at_least else value <= target
    return f"{value:7.3f}  ({'>=' if at_least else '<='} {target:g}: {'met' if met else 'MISSED'})"


def model_prior_file(directory: Path) -> tuple[Path, Path]:
    """The model's reliabilities as an agreement-style CSV, and the same with the MSD ordering
    after stereo reversed (a deliberately wrong model)."""
    from analysis.grab_strut.reliability import model_predictions
    from systems.grab_strut.primitive_specs import POSE_SOURCES
    from systems.grab_strut.primitives import all_cases
    from systems.grab_strut.scenario import GrabStrutScenario

    predictions = model_predictions(all_cases(), GrabStrutScenario())
    columns = ["event", "algorithm", "state", "condition", "model_point", "model_bound"]
    right = directory / "model.csv"
    wrong = directory / "wrong-model.csv"
    swap = {"MSD1": "MSD4", "MSD2": "MSD3", "MSD3": "MSD2", "MSD4": "MSD1"}
    for path, reverse in ((right, False), (wrong, True)):
        with path.open("w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(columns)
            for (event, algorithm, state, condition), model in predictions.items():
                if reverse and event == "e2" and condition in POSE_SOURCES[1:]:  # stereo
                    model = predictions[(event, swap[algorithm], state, condition)]
                writer.writerow([event, algorithm, state, condition, model.point, model.bound])
    return right, wrong


def e2_suboptimality(
    scheme: str, runs: int, iterations: int, switch_at: int | None, seed: int
) -> np.ndarray:
    """Per iteration, the mean over runs of e2's expected J under its policy minus the best J."""
    learner = Learner(PAPER, runs, scheme=parse_scheme(scheme), keying="event", forgetting=0.95)
    h = learner.hierarchy
    truth = np.stack([h.truth(conditional_reliabilities(PAPER, s)) for s in (0, 1)])
    automaton = next(i for i, a in enumerate(h.automata) if a.label == "e2")
    e2 = PAPER.event_index("e2")
    cost = PAPER.rho * h.event_cost[e2, :4]
    rng = np.random.default_rng(seed)
    environment = np.random.default_rng(seed + 1)
    out = np.empty(iterations)
    for t in range(iterations):
        state = 0 if switch_at is None or t < switch_at else 1
        learner.step_table(state, truth[state], rng, environment.random((h.length, runs)))
        j = 1.0 - truth[state, e2, 0, :4] + cost
        policy = learner.scheme.probability()[0, automaton, :4]  # [slot, run]
        out[t] = float(((policy * j[:, None]).sum(axis=0) - j.min()).mean())
    return out


def speed(scheme: str, runs: int, iterations: int) -> tuple[float, float]:
    """Wall and CPU seconds of this process for ``runs`` x ``iterations`` of one scheme on the
    conditional table, best of 3 (the CPU time is not inflated by waiting for a shared core)."""
    times = []
    for repeat in range(3):
        learner = Learner(TABLE, runs, scheme=parse_scheme(scheme), observed=True)
        h = learner.hierarchy
        truth = h.truth(conditional_reliabilities(TABLE, 0))
        rng = np.random.default_rng(repeat)
        uniforms = np.random.default_rng(100 + repeat).random((iterations, h.length, runs))
        start, cpu = time.perf_counter(), time.process_time()
        for t in range(iterations):
            learner.step_table(0, truth, rng, uniforms[t])
        times.append((time.perf_counter() - start, time.process_time() - cpu))
    return min(t[0] for t in times), min(t[1] for t in times)


def print_coupled(runs: int, seed: int) -> None:
    """The coupled machine: every posterior scheme with the decision rule and with the local
    rule, each state from its start, the targets of the best scheme."""
    schemes = tuple(s for name in COUPLED_SCHEMES for s in (name, f"{name}:local=1"))
    print(
        f"\nCoupled machine ({COUPLED.name}), state observed, each state from its start, "
        f"{runs} runs, seed {seed}: within 0.01 of J* at 400 / 1000, the rule beside local=1"
    )
    results = {}
    with threadpool_limits(limits=1, user_api="blas"):
        for state, name in enumerate(COUPLED.states):
            results[name] = compare(
                COUPLED,
                CompareSettings(
                    schemes=schemes,
                    runs=runs,
                    iterations=1000,
                    schedule=((1, state),),
                    observed=True,
                    seed=seed,
                ),
            )
    print(f"{'scheme':<12}" + "".join(f" {n + ' rule':>17} {n + ' local':>17}" for n in results))
    for scheme in COUPLED_SCHEMES:
        cells = ""
        for result in results.values():
            for spec in (scheme, f"{scheme}:local=1"):
                cells += f" {within(result, spec, 400):8.3f}/{within(result, spec, 1000):.3f}"
        print(f"{scheme:<12}{cells}")
    best = max(
        COUPLED_SCHEMES,
        key=lambda s: min(
            min(within(r, s, 400) - 0.65, within(r, s, 1000) - 0.85) for r in results.values()
        ),
    )
    print(f"best posterior scheme (the largest least margin to the targets): {best}")
    for name, result in results.items():
        for at, target in ((400, 0.65), (1000, 0.85)):
            figure = fraction(runs_within(result, best, at), target)
            print(f"  {name}, within 0.01 of J* at {at}: {figure}")
        for at in (400, 1000):
            rule, local = within(result, best, at), within(result, f"{best}:local=1", at)
            print(
                f"  {name}, at {at} the rule {rule:.3f} against local {local:.3f}: "
                f"{'met' if rule >= local else 'MISSED'} (no state below the local rule)"
            )
        missed = curves_of(result, f"{best}:local=1").final_counts(missed=True)
        if missed:
            label, count = next(iter(missed.items()))
            print(f"  {name}, the local rule's runs most often end on {label} ({count} of {runs})")


def iteration_cpu(machine, scheme: str, runs: int, compiled: bool = False) -> float:
    """CPU seconds of one table iteration (the mean of 5, after one warm-up)."""
    learner = Learner(machine, runs, scheme=parse_scheme(scheme), compiled=compiled)
    truth = learner.hierarchy.truth(conditional_reliabilities(machine, 0))
    rng = np.random.default_rng(0)
    learner.step_table(0, truth, rng)
    start = time.process_time()
    for _ in range(5):
        learner.step_table(0, truth, rng)
    return (time.process_time() - start) / 5


def print_rule_cost() -> None:
    """The decision rule's price on a large machine whose sensor decides in every task."""
    with_context = parse_machine(sensed_chain(14))
    without = parse_machine(sensed_chain(14, context=False))
    tasks = len(with_context.grammar.tasks())
    print(
        f"\nThe decision rule's price: {tasks} tasks, a deciding sensor in each, 100 runs, one "
        f"core (load average {os.getloadavg()[0]:.1f}); CPU ms per iteration, with / without the "
        "context"
    )
    with threadpool_limits(limits=1, user_api="blas"):
        for scheme in ("fu", "klucb", "thompson"):  # (escb: seconds per iteration at this size)
            costly = iteration_cpu(with_context, scheme, 100)
            plain = iteration_cpu(without, scheme, 100)
            ratio = costly / plain
            print(
                f"  {scheme:<10} {1000 * costly:8.0f} / {1000 * plain:6.0f}  = {ratio:4.1f}x "
                f"(<= 5x: {'met' if ratio <= 5 else 'MISSED'})"
            )
        costly = iteration_cpu(with_context, "fu", 100, compiled=True)
        plain = iteration_cpu(without, "fu", 100, compiled=True)
        ratio = costly / plain
        print(
            f"  {'fu, compiled':<10} {1000 * costly:8.0f} / {1000 * plain:6.0f}  = {ratio:4.1f}x "
            f"(<= 5x: {'met' if ratio <= 5 else 'MISSED'})"
        )


def print_speed() -> None:
    """Every scheme of the benchmark (stationary and unobserved), 500 x 800, against 2 s."""
    print(
        "\nSpeed: 500 runs x 800 iterations on the conditional table, one core, best of 3 "
        f"(load average {os.getloadavg()[0]:.1f}); CPU seconds against the target, wall beside"
    )
    with threadpool_limits(limits=1, user_api="blas"):
        for scheme in dict.fromkeys(s.partition("@")[0] for s in SCHEMES + UNOBSERVED):
            wall, cpu = speed(scheme, 500, 800)
            print(f"  {scheme:<42} CPU {verdict(cpu, 2.0, False)} s, wall {wall:.2f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--prior", type=Path, default=None, help="model agreement.csv")
    parser.add_argument("--wrong-prior", type=Path, default=None)
    parser.add_argument(
        "--confirm",
        type=int,
        default=4,
        help="further seeds on which the chosen schemes' figures are measured again (0: none)",
    )
    parser.add_argument("--speed-only", action="store_true", help="only the speed figures")
    parser.add_argument(
        "--coupled-only", action="store_true", help="only the coupled machine's section"
    )
    arguments = parser.parse_args()
    if arguments.speed_only:
        print_speed()
        return
    if arguments.coupled_only:
        print_coupled(arguments.runs, arguments.seed)
        print_rule_cost()
        return
    runs, seed = arguments.runs, arguments.seed
    print(f"load average at start: {os.getloadavg()[0]:.1f}; {runs} runs per figure, seed {seed}")

    with threadpool_limits(limits=1, user_api="blas"):
        on = compare(
            TABLE,
            CompareSettings(schemes=SCHEMES, runs=runs, iterations=1000, observed=True, seed=seed),
        )
        off = compare(
            TABLE,
            CompareSettings(
                schemes=SCHEMES,
                runs=runs,
                iterations=400,
                schedule=((1, 1),),
                observed=True,
                seed=seed,
            ),
        )
    print("\nConditional Drake table, state observed, each state from its start")
    print(
        f"{'scheme':<36} {'on@400':>7} {'on@1000':>8} {'E[J]-J*@400':>12} {'regret@400':>11} "
        f"{'off@400':>8}"
    )
    for scheme in SCHEMES:
        print(
            f"{scheme:<36} {within(on, scheme, 400):7.3f} {within(on, scheme, 1000):8.3f} "
            f"{gap(on, scheme, 400):12.4f} {regret(on, scheme, 400):11.1f} "
            f"{within(off, scheme, 400):8.3f}"
        )
    contexts = [s for s in SCHEMES if "@" not in s]
    leaders = sorted(
        contexts,
        key=lambda s: min(
            within(on, s, 400) - 0.65, within(on, s, 1000) - 0.90, within(off, s, 400) - 0.75
        ),
        reverse=True,
    )[:3]
    best = leaders[0]
    print(
        f"\nbest scheme with context keying (the largest least margin to the three targets): {best}"
    )
    print(f"  lights on, within 0.01 of J* at 400:   {fraction(runs_within(on, best, 400), 0.65)}")
    print(f"  lights on, within 0.01 of J* at 1000:  {fraction(runs_within(on, best, 1000), 0.90)}")
    print(f"  lights on, E[J] - J* at 400:           {verdict(gap(on, best, 400), 0.05, False)}")
    print(f"  lights on, regret over 400:            {verdict(regret(on, best, 400), 35, False)}")
    print(f"  lights off, within 0.01 of J* at 400:  {fraction(runs_within(off, best, 400), 0.75)}")
    print("\nThe designs the three leading schemes' lights-on runs miss with at 1000 (run shares)")
    for scheme in leaders:
        for label, count in curves_of(on, scheme).final_counts(missed=True).items():
            print(f"  {scheme:<16} {count / runs:.3f}  {label}")

    switch = compare(
        TABLE,
        CompareSettings(
            schemes=UNOBSERVED, runs=runs, iterations=800, schedule=((1, 0), (401, 1)), seed=seed
        ),
    )
    print("\nLights off at 400, the machine not told (one shared set of automata)")
    for scheme in UNOBSERVED:
        print(
            f"  {scheme:<36} on@400 {within(switch, scheme, 400):.3f}  "
            f"off@800 {within(switch, scheme, 800):.3f}"
        )
    tracking = max(
        UNOBSERVED,
        key=lambda s: min(within(switch, s, 400) - 0.60, within(switch, s, 800) - 0.65),
    )
    print(f"  best: {tracking}")
    print(f"    lights on at 400:           {fraction(runs_within(switch, tracking, 400), 0.60)}")
    print(f"    lights-off optimum at 800:  {fraction(runs_within(switch, tracking, 800), 0.65)}")

    if arguments.confirm:
        seeds = range(seed + 11, seed + 11 + arguments.confirm)
        print(
            f"\nThe three leading stationary schemes and the chosen tracking one on seeds "
            f"{seeds[0]}-{seeds[-1]} ({arguments.confirm} x {runs} runs pooled: the fraction each "
            "scheme reaches, measured more precisely than by one seed)"
        )
        pooled: dict[str, list[np.ndarray]] = {
            f"{scheme} {k}": []
            for scheme in leaders
            for k in ("on400", "on1000", "off", "gap", "regret")
        }
        pooled.update({"s400": [], "s800": []})
        missed_more: dict[str, dict[str, int]] = {scheme: {} for scheme in leaders}
        with threadpool_limits(limits=1, user_api="blas"):
            for other in seeds:
                on_more = compare(
                    TABLE,
                    CompareSettings(
                        schemes=tuple(leaders),
                        runs=runs,
                        iterations=1000,
                        observed=True,
                        seed=other,
                    ),
                )
                off_more = compare(
                    TABLE,
                    CompareSettings(
                        schemes=tuple(leaders),
                        runs=runs,
                        iterations=400,
                        schedule=((1, 1),),
                        observed=True,
                        seed=other,
                    ),
                )
                switch_more = compare(
                    TABLE,
                    CompareSettings(
                        schemes=(tracking,),
                        runs=runs,
                        iterations=800,
                        schedule=((1, 0), (401, 1)),
                        seed=other,
                    ),
                )
                for scheme in leaders:
                    curves = curves_of(on_more, scheme)
                    for label, count in curves.final_counts(missed=True).items():
                        missed_more[scheme][label] = missed_more[scheme].get(label, 0) + count
                    pooled[f"{scheme} on400"].append(runs_within(on_more, scheme, 400))
                    pooled[f"{scheme} on1000"].append(runs_within(on_more, scheme, 1000))
                    pooled[f"{scheme} off"].append(runs_within(off_more, scheme, 400))
                    pooled[f"{scheme} gap"].append(curves.gap[399])
                    pooled[f"{scheme} regret"].append(curves.regret[399])
                pooled["s400"].append(runs_within(switch_more, tracking, 400))
                pooled["s800"].append(runs_within(switch_more, tracking, 800))
        joined = {k: np.concatenate(v) for k, v in pooled.items()}
        for scheme in leaders:
            print(f"  {scheme}, observed")
            print(f"    lights on at 400:           {fraction(joined[f'{scheme} on400'], 0.65)}")
            print(f"    lights on at 1000:          {fraction(joined[f'{scheme} on1000'], 0.90)}")
            print(f"    lights off at 400:          {fraction(joined[f'{scheme} off'], 0.75)}")
            print(f"    lights on, E[J] - J* at 400: {mean_verdict(joined[f'{scheme} gap'], 0.05)}")
            print(f"    lights on, regret over 400: {mean_verdict(joined[f'{scheme} regret'], 35)}")
            print("    the designs its lights-on runs miss with at 1000 (share of all runs):")
            total = runs * arguments.confirm
            for label, count in sorted(missed_more[scheme].items(), key=lambda item: -item[1]):
                print(f"      {count / total:.3f}  {label}")
        print(f"  {tracking}, the switch not told")
        print(f"    lights on at 400:           {fraction(joined['s400'], 0.60)}")
        print(f"    lights-off optimum at 800:  {fraction(joined['s800'], 0.65)}")

    with tempfile.TemporaryDirectory() as scratch:
        right, wrong = arguments.prior, arguments.wrong_prior
        if right is None:
            try:
                right, wrong = model_prior_file(Path(scratch))
            except ImportError as error:
                print(f"\nmodel-informed priors skipped: the model needs pydrake ({error})")
        if right is not None:
            print(
                f"\nModel-informed priors ({PRIOR_SCHEME}, strength {PRIOR_STRENGTH:g}), observed"
            )
            figures = {}
            for label, path, state, iterations in (
                ("model, lights on", right, 0, 400),
                ("model, lights off", right, 1, 400),
                ("wrong model, lights on", wrong, 0, 1000),
            ):
                if path is None:
                    continue
                prior = load_prior(path, TABLE, PRIOR_STRENGTH)
                result = compare(
                    TABLE,
                    CompareSettings(
                        schemes=(PRIOR_SCHEME,),
                        runs=runs,
                        iterations=iterations,
                        schedule=((1, state),),
                        observed=True,
                        seed=seed,
                        prior=prior,
                    ),
                )
                figures[label] = within(result, PRIOR_SCHEME, iterations)
            for label, target, at in (
                ("model, lights on", 0.95, 400),
                ("model, lights off", 0.95, 400),
                ("wrong model, lights on", 0.65, 1000),
            ):
                if label in figures:
                    print(f"  {label + f' at {at}:':<36} {verdict(figures[label], target, True)}")

    print("\nPaper's Table 1 machine, e2 inside the hierarchy (keyed by event, forgetting 0.95)")
    paper_figures = {}
    for scheme in ("fu", "thompson", "klucb", "discounted-thompson:discount=0.98"):
        stationary = e2_suboptimality(scheme, min(runs, 200), 2000, None, seed)
        switched = e2_suboptimality(scheme, min(runs, 200), 800, 400, seed)
        paper_figures[scheme] = (stationary[399], stationary[1999], switched[799])
        print(
            f"  {scheme:<36} @400 {stationary[399]:.4f}  @2000 {stationary[1999]:.4f}  "
            f"@800 after the switch {switched[799]:.4f}"
        )
    stationary_best = min(paper_figures, key=lambda s: paper_figures[s][0])
    switch_best = min(paper_figures, key=lambda s: paper_figures[s][2])
    print(f"  best stationary: {stationary_best}")
    print(
        f"    e2 sub-optimality at 400: {verdict(paper_figures[stationary_best][0], 0.012, False)}"
    )
    print(
        f"    e2 sub-optimality at 2000: {verdict(paper_figures[stationary_best][1], 0.002, False)}"
    )
    print(f"  best after the unobserved switch: {switch_best}")
    print(f"    e2 sub-optimality at 800: {verdict(paper_figures[switch_best][2], 0.05, False)}")

    print_coupled(runs, seed)
    print_rule_cost()
    print_speed()


if __name__ == "__main__":
    main()

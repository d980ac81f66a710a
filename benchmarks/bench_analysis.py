"""Benchmark of the model-based analysis: every primitive's model reliability and its bounds
(certified and distribution-free; all algorithms, both lights states, every pose source), the
off-line optimal designs, and Storm's checks.

Target: under 30 s in all on one core, judged on the process's CPU time (the
wall time is printed beside it: on a loaded machine it is the larger). Run:
``OMP_NUM_THREADS=1 python3 benchmarks/bench_analysis.py``.
"""

from __future__ import annotations

import os
import time

from analysis.grab_strut.reliability import conditional_table, model_predictions
from analysis.model_checking import pareto_front, storm_optimum, verify_learned
from im_drake.design import optimal_design, optimal_designs
from im_drake.learned import Learned
from im_drake.machine_file import load_machine
from systems.grab_strut.primitives import all_cases
from systems.grab_strut.scenario import GrabStrutScenario

TIMES: list[float] = []
"""Wall seconds of every timed step, in order."""
CPU_TIMES: list[float] = []
"""CPU seconds of this process for every timed step (what one core spends, whatever else the
machine runs), in order."""


def timed(label: str, work):
    """Run ``work()``, print and keep its wall and CPU time, return its value."""
    start, cpu_start = time.perf_counter(), time.process_time()
    value = work()
    seconds, cpu = time.perf_counter() - start, time.process_time() - cpu_start
    TIMES.append(seconds)
    CPU_TIMES.append(cpu)
    print(f"  {label:<66s} {seconds:7.2f} s wall {cpu:7.2f} s CPU")
    return value


def main() -> None:
    print(f"{os.cpu_count()} cores (one used); load average {os.getloadavg()[0]:.2f} at start")
    scenario = GrabStrutScenario()
    cases = all_cases()
    drake_machine = load_machine("grab-strut-drake")
    paper = load_machine()

    models = timed(
        f"model reliability of {len(cases)} cases", lambda: model_predictions(cases, scenario)
    )
    table = conditional_table({k: m.point for k, m in models.items()}, drake_machine)
    optimum = timed(
        "conditional optimal design, Drake machine, both states",
        lambda: optimal_designs(drake_machine, table),
    )
    enumerated = timed(
        "enumerated optimum, paper machine, both states",
        lambda: [optimal_design(paper, s) for s in (0, 1)],
    )
    storm = timed(
        "Storm minimal expected J + scheduler, paper machine, both states",
        lambda: [storm_optimum(paper, s) for s in (0, 1)],
    )
    learned = Learned.converged_on(paper, enumerated[0])
    timed(
        "Storm DTMC of a learned machine, P>=0.7 [F success]",
        lambda: verify_learned(paper, 0, learned, properties=['P>=0.7 [F "success"]']),
    )
    timed(
        "Storm Pareto front, paper machine, both states",
        lambda: [pareto_front(paper, s) for s in (0, 1)],
    )
    drake_storm = timed(
        "Storm conditional optimum + scheduler, Drake machine, both states",
        lambda: [storm_optimum(drake_machine, s, table) for s in (0, 1)],
    )
    drake_learned = Learned.converged_on(drake_machine, optimum["lights-on"])
    timed(
        "Storm conditional DTMC of a learned Drake machine",
        lambda: verify_learned(drake_machine, 0, drake_learned, table),
    )
    timed(
        "Storm conditional Pareto front, Drake machine, both states",
        lambda: [pareto_front(drake_machine, s, table) for s in (0, 1)],
    )
    total, cpu = sum(TIMES), sum(CPU_TIMES)
    print(
        f"  {'total':<66s} {total:7.2f} s wall {cpu:7.2f} s CPU  (target < 30 s of one core: "
        f"{'met' if cpu < 30 else 'MISSED'}; load average {os.getloadavg()[0]:.2f} at the end)"
    )
    bounded = sum(m.bound > 0.0 for m in models.values())
    print(f"  certified bounds above 0: {bounded}/{len(models)}")
    for (state, design), storm_check in zip(optimum.items(), drake_storm, strict=True):
        same = design.label == storm_check.design.label
        same &= abs(design.objective - storm_check.value) < 1e-9
        print(
            f"model optimum, {state}: {design.label}  J = {design.objective:.3f}; = Storm: {same}"
        )
    for state, (a, b) in enumerate(zip(enumerated, storm, strict=True)):
        same = a.label == b.design.label and abs(a.objective - b.value) < 1e-9
        print(f"paper machine, state {state}: enumeration {a.label} = Storm: {same}")


if __name__ == "__main__":
    main()

"""Compiled table iteration: :meth:`HLSA.step_table <im_drake.hlsa.HLSA.step_table>` for Fu's
scheme with the recursive mean, in one numba kernel per iteration.

At the paper's size (50 runs, a dozen algorithms) the vectorised numpy iteration is bound by the
~100 array operations it issues per iteration, not by arithmetic. This kernel runs the same
iteration run by run in compiled loops, on the same uniform draws (drawn by the caller's
generator exactly as the numpy path draws them) and with the same floating-point expressions, so
the two paths give the same numbers: the tests check the task choices and counts equal and every
probability and estimate equal to 1e-12.

numba is optional (the ``fast`` extra): without it :func:`table_kernel` returns None and the HLSA
uses its numpy iteration, which serves every :class:`~im_drake.learning.LearningScheme` and
:class:`~im_drake.learning.ReliabilityEstimator`. The kernel is used only for the exact types
:class:`~im_drake.learning.FuScheme` and :class:`~im_drake.learning.RecursiveMean` (a subclass
may change their behaviour, so it takes the numpy path). The first call in a process compiles the
kernel, or loads it from numba's on-disk cache.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from im_drake.learning import FuScheme, RecursiveMean

if TYPE_CHECKING:
    from im_drake.hlsa import LearningConfig

try:
    import numba
except ImportError:  # the numpy path serves without it
    numba = None

TableKernel = Callable[..., None]


def table_kernel(config: LearningConfig) -> TableKernel | None:
    """The compiled iteration for ``config``, or None when numba or the config does not allow it."""
    if numba is None:
        return None
    if type(config.scheme) is not FuScheme or type(config.estimator) is not RecursiveMean:
        return None
    return _table_iteration


def _compile(function: Callable) -> Callable:
    """numba's lazy compilation (at the first call, cached on disk) when numba is installed."""
    return (
        function
        if numba is None
        else numba.njit(cache=True, error_model="numpy", inline="always")(function)
    )


@_compile
def _fu_update(probability, counts, costs, cost_column, starts, size, automaton, run):
    """Fu's implicit update of one automaton of one run (as :class:`FuScheme`, element-wise).

    ``costs[row, cost_column]`` is the estimated J of each of the automaton's alternatives.
    """
    least = np.inf
    for j in range(size):
        least = min(least, costs[starts[j] + automaton, cost_column])
    ties = 0.0
    for j in range(size):
        if costs[starts[j] + automaton, cost_column] <= least:
            ties += 1.0
    gain = 1.0 / (counts[automaton, run] + 2.0)
    for j in range(size):
        row = starts[j] + automaton
        reinforcement = (1.0 / ties) if costs[row, cost_column] <= least else 0.0
        probability[row, run] += (reinforcement - probability[row, run]) * gain
    counts[automaton, run] += 1.0


@_compile
def _padded_product(indices, values):
    """The product of ``values[i]`` over ``indices`` in order, up to the first -1 (padding)."""
    product = 1.0
    for i in indices:
        if i < 0:
            break
        product *= values[i]
    return product


@_compile
def _table_iteration(
    draws,  # [1 + 2 * rounds, automaton, run] float32 uniforms, as the numpy path draws them
    algorithm_probability,  # [row, run], internal event rows
    reliability,  # [row, run]
    weight,  # [row, run]
    observations,  # [row, run]
    event_updates,  # [automaton, run]
    production_probability,  # [production row, run]
    conflict_updates,  # [conflict set, run]
    production_cost,  # [production row, run]
    success_probability,  # [row]: the environment's reliability of each row's algorithm
    cost_offset,  # [row]: 1 + rho * C
    cost_starts,  # [task + 1]: the task's entries of the next two arrays, cost_starts[task]...
    cost_rows,  # row of each non-zero entry of [task, row] "rho * C times the occurrences of the
    cost_values,  # row's event in the task", task by task and row by row (a sparse matrix)
    forgetting,  # beta of the recursive mean
    expected,  # propagation: probability-weighted (True) or best-rated algorithm (False)
    event_starts,  # row of (internal automaton k, slot j) is event_starts[j] + k
    event_sizes,  # [automaton]
    event_owner,  # [row] -> internal automaton
    set_starts,  # production row of (conflict set c, slot j) is set_starts[j] + c
    set_sizes,  # [conflict set]
    task_rows,  # [task, position] production rows of the derivation, -1 after its end
    task_sequences,  # [task, position] internal automaton of each event, -1 after the end
    task_event_counts,  # [task, automaton]
    task_passes,  # [task, conflict set]
    tasks,  # out: [run] the task index each run chose
):
    """One iteration of :meth:`HLSA.step_table` for every run, updating the arrays in place."""
    n_rows, runs = algorithm_probability.shape
    n_automata = event_sizes.shape[0]
    n_tasks = task_rows.shape[0]
    task_cumulative = np.empty(n_tasks)
    algorithm_cost = np.empty((n_rows, 1))
    weights = np.empty(n_rows)
    event_reliability = np.empty(n_automata)
    task_objective = np.empty(n_tasks)
    for run in range(runs):
        # Step 1: the task, by inverse CDF over the tasks' derivation probabilities.
        total = 0.0
        for d in range(n_tasks):
            total += _padded_product(task_rows[d], production_probability[:, run])
            task_cumulative[d] = total
        u = np.float64(draws[0, 0, run]) * task_cumulative[n_tasks - 1]
        task = 0
        for d in range(n_tasks):
            if u >= task_cumulative[d]:
                task += 1
        tasks[run] = task

        # Step 2: the events, first occurrences of all events, then the second ones, ...
        rounds = 0
        for k in range(n_automata):
            rounds = max(rounds, task_event_counts[task, k])
        for round_ in range(rounds):
            for k in range(n_automata):
                if task_event_counts[task, k] <= round_:
                    continue
                choice = np.float64(draws[1 + 2 * round_, k, run])
                outcome = np.float64(draws[2 + 2 * round_, k, run])
                cumulative = 0.0
                size = event_sizes[k]
                for j in range(size):
                    row = event_starts[j] + k
                    p = algorithm_probability[row, run]
                    cumulative += p
                    upper = cumulative + (1.0 if j == size - 1 else 0.0)
                    if choice >= cumulative - p and choice < upper:
                        z = 1.0 if outcome < success_probability[row] else 0.0
                        updated = weight[row, run] * forgetting + 1.0
                        weight[row, run] = updated
                        reliability[row, run] += (z - reliability[row, run]) / updated
                        observations[row, run] += 1.0
                for j in range(size):
                    row = event_starts[j] + k
                    algorithm_cost[row, 0] = cost_offset[row] - reliability[row, run]
                _fu_update(
                    algorithm_probability,
                    event_updates,
                    algorithm_cost,
                    0,
                    event_starts,
                    size,
                    k,
                    run,
                )

        # Step 3: every production's J by propagation, then the conflict sets passed through.
        for row in range(n_rows):
            algorithm_cost[row, 0] = cost_offset[row] - reliability[row, run]
        for k in range(n_automata):
            least = np.inf
            for j in range(event_sizes[k]):
                least = min(least, algorithm_cost[event_starts[j] + k, 0])
            first = True
            for j in range(event_sizes[k]):
                row = event_starts[j] + k
                if expected:
                    weights[row] = algorithm_probability[row, run]
                elif first and algorithm_cost[row, 0] <= least:
                    weights[row] = 1.0
                    first = False
                else:
                    weights[row] = 0.0
        event_reliability[:] = 0.0
        for row in range(n_rows):
            event_reliability[event_owner[row]] += weights[row] * reliability[row, run]
        production_cost[:, run] = np.inf
        for d in range(n_tasks):
            task_reliability = _padded_product(task_sequences[d], event_reliability)
            cost = 0.0  # the rows in order, as a dense product would add them (zeros left out)
            for entry in range(cost_starts[d], cost_starts[d + 1]):
                cost += cost_values[entry] * weights[cost_rows[entry]]
            objective = 1.0 - task_reliability + cost
            task_objective[d] = objective
            # each production's J: the least J of the tasks through it
            for row in task_rows[d]:
                if row < 0:
                    break
                production_cost[row, run] = min(production_cost[row, run], objective)
        for c in range(set_sizes.shape[0]):
            if task_passes[task, c]:
                _fu_update(
                    production_probability,
                    conflict_updates,
                    production_cost,
                    run,
                    set_starts,
                    set_sizes[c],
                    c,
                    run,
                )

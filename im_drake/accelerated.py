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

import numpy as np

from im_drake.learning import FuScheme, LearningConfig, RecursiveMean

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


def derivation_steps(
    task_rows: np.ndarray, task_sequences: np.ndarray, words: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(task_steps, shared_steps, step_ends)`` of the kernel from ``task_rows[task, step]``
    (production rows, -1 after the end), ``task_sequences[task, position]`` (the automaton of each
    occurrence) and ``words[row]``, the events each production emits. A step is shared with the
    previous task when it and every step before it use the same productions and automata."""
    used = task_rows >= 0
    task_steps = used.sum(axis=1)
    step_ends = np.cumsum(np.where(used, words[np.maximum(task_rows, 0)], 0), axis=1)
    same_rows = np.logical_and.accumulate((task_rows[1:] == task_rows[:-1]) & used[1:], axis=1)
    same_automata = np.logical_and.accumulate(task_sequences[1:] == task_sequences[:-1], axis=1)
    equal_positions = same_automata.sum(axis=1)
    shared_steps = np.zeros(len(task_rows), dtype=np.int64)
    shared_steps[1:] = (same_rows & (step_ends[1:] <= equal_positions[:, None])).sum(axis=1)
    return task_steps, shared_steps, step_ends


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
    task_steps,  # [task]: productions of the derivation
    shared_steps,  # [task]: productions its derivation shares with the previous task's, from the
    step_ends,  # start; [task, step]: occurrences emitted up to the end of the step
    tasks,  # out: [run] the task index each run chose
):
    """One iteration of :meth:`HLSA.step_table` for every run, updating the arrays in place.

    The walks over the tasks (steps 1 and 3) serve all runs at once, task by task, so that the
    [task, ...] arrays are read once per iteration; the runs are independent, so this is the
    same computation as run after run."""
    n_rows, runs = algorithm_probability.shape
    n_automata = event_sizes.shape[0]
    n_tasks = task_rows.shape[0]
    algorithm_cost = np.empty((n_rows, 1))
    weights = np.empty((n_rows, runs))
    event_reliability = np.zeros((n_automata, runs))
    depth = task_rows.shape[1]
    prefix = np.ones((depth + 1, runs))  # the product along the derivation up to each step
    below = np.empty((depth, runs))  # the least J of the tasks below each step of the derivation

    # Step 1: the task, by inverse CDF over the tasks' derivation probabilities (a task's
    # product continues the previous task's over the steps they share: the same products). A
    # first walk sums them; a second, with the same sums, finds the first task past the uniform.
    total = np.zeros(runs)
    for d in range(n_tasks):
        for k in range(shared_steps[d], task_steps[d]):
            row = task_rows[d, k]
            for run in range(runs):
                prefix[k + 1, run] = prefix[k, run] * production_probability[row, run]
        for run in range(runs):
            total[run] += prefix[task_steps[d], run]
    u = np.empty(runs)
    for run in range(runs):
        u[run] = np.float64(draws[0, 0, run]) * total[run]
        tasks[run] = n_tasks
    cumulative = np.zeros(runs)
    remaining = runs
    for d in range(n_tasks):
        for k in range(shared_steps[d], task_steps[d]):
            row = task_rows[d, k]
            for run in range(runs):
                prefix[k + 1, run] = prefix[k, run] * production_probability[row, run]
        for run in range(runs):
            if tasks[run] == n_tasks:
                cumulative[run] += prefix[task_steps[d], run]
                if cumulative[run] > u[run]:
                    tasks[run] = d
                    remaining -= 1
        if remaining == 0:
            break

    for run in range(runs):
        task = tasks[run]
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
                cumulative_p = 0.0
                size = event_sizes[k]
                for j in range(size):
                    row = event_starts[j] + k
                    p = algorithm_probability[row, run]
                    cumulative_p += p
                    upper = cumulative_p + (1.0 if j == size - 1 else 0.0)
                    if choice >= cumulative_p - p and choice < upper:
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

        # Step 3 (propagation): each event's R and C weights, from the estimates after step 2.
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
                    weights[row, run] = algorithm_probability[row, run]
                elif first and algorithm_cost[row, 0] <= least:
                    weights[row, run] = 1.0
                    first = False
                else:
                    weights[row, run] = 0.0
        for row in range(n_rows):
            event_reliability[event_owner[row], run] += weights[row, run] * reliability[row, run]

    # Step 3: each task's J; a production's J is the least J of the tasks through it: the tasks
    # below one step of the derivations are consecutive, so each step's least J is folded into
    # its production's when the walk leaves the step.
    production_cost[:, :] = np.inf
    for d in range(n_tasks + 1):
        shared = shared_steps[d] if d < n_tasks else 0
        if d > 0:
            for k in range(task_steps[d - 1] - 1, shared - 1, -1):
                row = task_rows[d - 1, k]
                for run in range(runs):
                    production_cost[row, run] = min(production_cost[row, run], below[k, run])
                    if k > 0:
                        below[k - 1, run] = min(below[k - 1, run], below[k, run])
        if d == n_tasks:
            break
        for k in range(shared, task_steps[d]):
            start = step_ends[d, k - 1] if k > 0 else 0
            for run in range(runs):
                product = prefix[k, run]
                for position in range(start, step_ends[d, k]):
                    product *= event_reliability[task_sequences[d, position], run]
                prefix[k + 1, run] = product
                below[k, run] = np.inf
        last = task_steps[d] - 1
        for run in range(runs):
            cost = 0.0  # the rows in order, as a dense product would add them (zeros left out)
            for entry in range(cost_starts[d], cost_starts[d + 1]):
                cost += cost_values[entry] * weights[cost_rows[entry], run]
            below[last, run] = min(below[last, run], 1.0 - prefix[last + 1, run] + cost)

    for run in range(runs):
        task = tasks[run]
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

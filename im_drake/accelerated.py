"""Compiled table iteration: :meth:`Learner.step_table <im_drake.learner.Learner.step_table>` of
the probability schemes (:class:`~im_drake.schemes.Fu`, :class:`~im_drake.schemes.Pursuit`), in
one numba kernel per iteration: their optional fast path.

At the paper's size (50 runs, a dozen algorithms) the vectorised numpy iteration is bound by the
~100 array operations it issues per iteration, not by arithmetic. This kernel runs the same
iteration run by run in compiled loops, on the same uniform draws (drawn by the learner's
generator as the numpy iteration draws them), with the same floating-point expressions in the
same order, on the scheme's own arrays: the two give the same numbers (the tests check every
task, probability and estimate equal).

Without deciding positions every occurrence's automaton is known from its task, and the tasks'
J are folded along the derivation tree (the machines of 10^5 tasks); with them (docs/design.md,
"Decisions for what follows") the automaton of an occurrence is looked up from the slot its source
ran, and the design rows are rated run by run, as :meth:`Hierarchy.decide
<im_drake.hierarchy.Hierarchy.decide>` rates them. numba is optional (the
``fast`` extra): without it :func:`compiled` returns None and the learner runs its numpy
iteration. The first call in a process compiles the kernel, or loads it from numba's on-disk
cache.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the learner hands itself over; this module never imports it at run time
    from im_drake.hierarchy import Hierarchy

try:
    import numba
except ImportError:  # the numpy iteration serves without it
    numba = None


def _compile(function: Callable) -> Callable:
    """numba's lazy compilation (at the first call, cached on disk) when numba is installed."""
    return (
        function
        if numba is None
        else numba.njit(cache=True, error_model="numpy", inline="always")(function)
    )


def derivation_steps(
    task_productions: np.ndarray, task_automata: np.ndarray, words: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(task_steps, shared_steps, step_ends)`` of the kernel from ``task_productions[task,
    step]`` (-1 after the end), ``task_automata[task, position]`` (the automaton of each
    occurrence) and ``words[production]``, the events each production emits. A step is shared
    with the previous task when it and every step before it use the same productions and
    automata."""
    used = task_productions >= 0
    task_steps = used.sum(axis=1)
    step_ends = np.cumsum(np.where(used, words[np.maximum(task_productions, 0)], 0), axis=1)
    same_rows = np.logical_and.accumulate(
        (task_productions[1:] == task_productions[:-1]) & used[1:], axis=1
    )
    same_automata = np.logical_and.accumulate(task_automata[1:] == task_automata[:-1], axis=1)
    equal_positions = same_automata.sum(axis=1)
    shared_steps = np.zeros(len(task_productions), dtype=np.int64)
    shared_steps[1:] = (same_rows & (step_ends[1:] <= equal_positions[:, None])).sum(axis=1)
    return task_steps, shared_steps, step_ends


class CompiledIteration:
    """The compiled table iteration of one learner whose scheme is Fu's or pursuit."""

    def __init__(self, hierarchy: Hierarchy, scheme, observations: np.ndarray) -> None:
        h = hierarchy
        self.scheme = scheme
        self.observations = observations
        machine = h.machine
        grammar = machine.grammar
        nonterminals = set(grammar.nonterminals)
        words = np.array([sum(s not in nonterminals for s in p.rhs) for p in grammar.productions])
        self.automata = np.where(h.event_of >= 0, h.automaton_of[:, :, 0], -1)
        steps = derivation_steps(h.task_productions, self.automata, words)
        self.layout = (
            h.event_of,
            h.source_position,
            h.context_of,
            self.automata,
            h.draw_row,
            h.sizes,
            h.cost_offset,
            h.weighted_cost,
            h.conflict_sizes,
            h.production_set,
            h.production_slot,
            h.task_productions,
            h.passes,
            *steps,
            bool(h.decides.any()),
            h.automaton_of,
            h.row_automaton,
            h.row_fixed,
            h.task_rows,
            h.deciding,
            np.searchsorted(h._pair_automaton, np.arange(len(h.automata))),
            np.searchsorted(h._pair_automaton, np.arange(len(h.automata)), side="right"),
            h._pair_slot,
            h._pair_starts,
            np.append(h._pair_starts[1:], len(h._pair_rows)).astype(np.int64),
            h._pair_rows,
        )
        # The rows in an order where neighbours share long prefixes (each task's first rows, then
        # its second ones, ...), with how many leading positions each shares with the previous
        # (the same automaton and fixed slot): its product is continued from there.
        branch = np.zeros(len(h.row_task), dtype=np.int64)
        listed = h.task_rows >= 0
        branch[h.task_rows[listed]] = np.nonzero(listed)[1]
        order = np.lexsort((np.arange(len(branch)), branch))
        automata, fixed = h.row_automaton[order], h.row_fixed[order]
        same = (automata[1:] == automata[:-1]) & (fixed[1:] == fixed[:-1]) & (automata[1:] >= 0)
        shared = np.zeros(len(order), dtype=np.int64)
        shared[1:] = np.logical_and.accumulate(same, axis=1).sum(axis=1)
        self.layout = (*self.layout, order, shared)
        self.expected = scheme.propagation == "expected"
        self.gain = float(getattr(scheme, "gain", 0.0))

    def step(self, q: int, truth: np.ndarray, draws: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One iteration in set ``q`` on ``draws`` (as the numpy iteration): the tasks and slots."""
        scheme = self.scheme
        runs = draws.shape[-1]
        tasks = np.empty(runs, dtype=np.int64)
        slots = np.full((self.automata.shape[1], runs), -1, dtype=np.int64)
        _iteration(
            draws,
            scheme._probability[q],
            scheme._estimate[q],
            scheme._weight[q],
            self.observations[q],
            scheme._updates[q],
            scheme._production_probability[q],
            scheme._conflict_updates[q],
            scheme._production_cost[q],
            truth,
            scheme.forgetting,
            self.expected,
            self.gain,
            *self.layout,
            tasks,
            slots,
        )
        scheme._decisions[q] = None  # the production costs are the kernel's; decisions stale
        return tasks, slots


def compiled(hierarchy: Hierarchy, scheme, observations: np.ndarray) -> CompiledIteration | None:
    """The compiled iteration of ``scheme`` on ``hierarchy``, or None without numba."""
    if numba is None:
        return None
    return CompiledIteration(hierarchy, scheme, observations)


@_compile
def _reinforce(probability, updates, cost, size, automaton, run, gain):
    """Fu's implicit update (``gain`` 0: ``1 / (N + 2)``) or pursuit's (a constant ``gain``) of
    one automaton of one run toward the least of ``cost[slot]`` (ties share it)."""
    least = np.inf
    for j in range(size):
        least = min(least, cost[j])
    ties = 0.0
    for j in range(size):
        if cost[j] <= least:
            ties += 1.0
    step = 1.0 / (updates[automaton, run] + 2.0) if gain == 0.0 else gain
    for j in range(size):
        reinforcement = (1.0 / ties) if cost[j] <= least else 0.0
        probability[automaton, j, run] += step * (reinforcement - probability[automaton, j, run])
    updates[automaton, run] += 1.0


@_compile
def _automaton_values(probability, estimate, weighted_cost, sizes, expected, event_r, event_c, run):
    """Each automaton's R and C in run ``run``: its least-J algorithm's (first among ties), or
    the probability-weighted means (as :meth:`Hierarchy.decide`)."""
    n_automata, n_slots, _ = probability.shape
    for k in range(n_automata):
        if expected:
            r = 0.0
            c = 0.0
            for j in range(n_slots):
                r += probability[k, j, run] * estimate[k, j, run]
            for j in range(n_slots):
                c += probability[k, j, run] * weighted_cost[k, j]
            event_r[k, run] = r
            event_c[k, run] = c
        else:
            best = 0
            least = np.inf
            for j in range(sizes[k]):
                local = (1.0 - estimate[k, j, run]) + weighted_cost[k, j]
                if local < least:
                    least = local
                    best = j
            event_r[k, run] = estimate[k, best, run]
            event_c[k, run] = weighted_cost[k, best]


@_compile
def _rate_rows(
    row_automaton,
    row_fixed,
    row_order,
    row_shared,
    estimate,
    weighted_cost,
    event_r,
    event_c,
    runs,
    prefix_r,
    prefix_c,
    out,
):
    """The J of every design row ``out[row, i]`` in run ``runs[i]`` (as
    :meth:`Hierarchy.decide`: the occurrences' R multiplied and C added in task order from 1 and
    0, ``(1 - R) + C``), each row's product and sum continued from the leading positions it
    shares with the row rated before it (the same numbers in the same order)."""
    length = row_automaton.shape[1]
    n = runs.shape[0]
    for i in range(row_order.shape[0]):
        row = row_order[i]
        end = row_shared[i]
        for position in range(row_shared[i], length):
            k = row_automaton[row, position]
            if k < 0:
                break
            fixed = row_fixed[row, position]
            if fixed >= 0:
                c = weighted_cost[k, fixed]
                for m in range(n):
                    prefix_r[position + 1, m] = prefix_r[position, m] * estimate[k, fixed, runs[m]]
                    prefix_c[position + 1, m] = prefix_c[position, m] + c
            else:
                for m in range(n):
                    run = runs[m]
                    prefix_r[position + 1, m] = prefix_r[position, m] * event_r[k, run]
                    prefix_c[position + 1, m] = prefix_c[position, m] + event_c[k, run]
            end = position + 1
        if end == row_shared[i]:  # the row ends within the shared prefix
            while end > 0 and row_automaton[row, end - 1] < 0:
                end -= 1
        for m in range(n):
            out[row, m] = (1.0 - prefix_r[end, m]) + prefix_c[end, m]


@_compile
def _iteration(
    draws,  # [1 + 2 * rounds, draw row, run] float32 uniforms, as the numpy iteration draws them
    probability,  # [automaton, slot, run]
    estimate,  # [automaton, slot, run]
    weight,  # [automaton, slot, run]
    observations,  # [automaton, slot, run]
    updates,  # [automaton, run]
    production_probability,  # [conflict set, slot, run]
    conflict_updates,  # [conflict set, run]
    production_cost,  # [conflict set, slot, run]
    truth,  # [event, context value, slot]
    forgetting,  # beta of the recursive mean
    expected,  # propagation: probability-weighted (True) or least-J algorithm (False)
    gain,  # 0: Fu's 1 / (N + 2); else pursuit's constant gain
    event_of,  # [task, position], -1 after the end
    source_position,  # [task, position]
    context_of,  # [task, position, slot at the source]
    automata,  # [task, position] the automaton serving the occurrence, -1 after the end
    draw_row,  # [automaton] its row in the draws
    sizes,  # [automaton]
    cost_offset,  # [automaton, slot]: 1 + rho C
    weighted_cost,  # [automaton, slot]: rho C
    conflict_sizes,  # [conflict set]
    production_set,  # [production]
    production_slot,  # [production]
    task_productions,  # [task, step] productions of the derivation, -1 after its end
    passes,  # [task, conflict set]
    task_steps,  # [task]: productions of the derivation
    shared_steps,  # [task]: productions its derivation shares with the previous task's
    step_ends,  # [task, step]: occurrences emitted up to the end of the step
    decides,  # some position decides a later occurrence's automaton: the design rows below
    automaton_of,  # [task, position, slot at the source] the automaton serving the occurrence
    row_automaton,  # [row, position] the automaton of each design row's occurrences, -1 after
    row_fixed,  # [row, position] the slot the row fixes there, -1 where free
    task_rows,  # [task, branch] the task's rows, -1 after the last
    deciding,  # [automaton] it serves a deciding position somewhere
    group_first,  # [automaton] its first (automaton, slot) group of the fixed pairs
    group_end,  # [automaton] one past its last
    group_slot,  # [group] the slot
    group_start,  # [group] its first entry of pair_rows
    group_stop,  # [group] one past its last
    pair_rows,  # the rows that fix each (automaton, slot), group by group
    row_order,  # the rows in the order they are rated (neighbours share prefixes)
    row_shared,  # [i] the leading positions row_order[i] shares with row_order[i - 1]
    tasks,  # out: [run] the task each run chose
    slots,  # out: [position, run] the slot executed (-1 after the end)
):
    """One iteration for every run, updating the arrays in place. The walks over the tasks
    (steps 1 and 3) serve all runs at once, task by task, so that the [task, ...] arrays are read
    once per iteration; the runs are independent, so this is the same computation as run after
    run."""
    n_automata, n_slots, runs = probability.shape
    n_sets, n_members, _ = production_probability.shape
    n_tasks, length = automata.shape
    depth = task_productions.shape[1]
    prefix = np.ones((depth + 1, runs))  # the product along the derivation up to each step
    prefix_cost = np.zeros((depth + 1, runs))  # the cost summed along it
    below = np.empty((depth, runs))  # the least J of the tasks below each step
    event_r = np.empty((n_automata, runs))
    event_c = np.empty((n_automata, runs))
    cost = np.empty(n_slots)
    n_rows = row_automaton.shape[0]
    task_cost = np.empty(runs)
    prefix_r = np.ones((length + 1, runs))  # a row's product and sum up to each position
    prefix_c = np.zeros((length + 1, runs))

    # Step 1: the task, by inverse CDF over the tasks' derivation probabilities (a task's product
    # continues the previous task's over the steps they share: the same products).
    total = np.zeros(runs)
    for d in range(n_tasks):
        for k in range(shared_steps[d], task_steps[d]):
            p = task_productions[d, k]
            for run in range(runs):
                prefix[k + 1, run] = (
                    prefix[k, run]
                    * production_probability[production_set[p], production_slot[p], run]
                )
        for run in range(runs):
            total[run] += prefix[task_steps[d], run]
    u = np.empty(runs)
    for run in range(runs):
        u[run] = np.float64(draws[0, 0, run]) * total[run]
        tasks[run] = n_tasks - 1
    cumulative = np.zeros(runs)
    found = np.zeros(runs, dtype=np.bool_)
    remaining = runs
    for d in range(n_tasks):
        for k in range(shared_steps[d], task_steps[d]):
            p = task_productions[d, k]
            for run in range(runs):
                prefix[k + 1, run] = (
                    prefix[k, run]
                    * production_probability[production_set[p], production_slot[p], run]
                )
        for run in range(runs):
            if not found[run]:
                cumulative[run] += prefix[task_steps[d], run]
                if cumulative[run] > u[run]:
                    tasks[run] = d
                    found[run] = True
                    remaining -= 1
        if remaining == 0:
            break

    # Step 2: the occurrences in task order, position by position over the runs (each run's
    # numbers are its own: the same as run after run); a deciding automaton's algorithms are
    # rated by the design rows, for every run that executed one at this position at once.
    served = np.zeros((n_automata, runs), dtype=np.int64)
    waiting = np.empty(runs, dtype=np.int64)  # the runs whose deciding automaton waits
    waiting_automaton = np.empty(runs, dtype=np.int64)
    rated = np.empty((n_rows, runs))
    for position in range(length):
        n_waiting = 0
        for run in range(runs):
            task = tasks[run]
            if automata[task, position] < 0:
                continue
            source = source_position[task, position]
            k = automaton_of[task, position, slots[source, run] if source >= 0 else 0]
            row = draw_row[k]
            choice = np.float64(draws[1 + 2 * served[k, run], row, run])
            outcome = np.float64(draws[2 + 2 * served[k, run], row, run])
            served[k, run] += 1
            size = sizes[k]
            chosen = 0
            running = 0.0
            for j in range(size):
                running += probability[k, j, run]
                if choice >= running:
                    chosen += 1
            chosen = min(chosen, size - 1)
            slots[position, run] = chosen
            value = context_of[task, position, slots[source, run] if source >= 0 else 0]
            z = 1.0 if outcome < truth[event_of[task, position], value, chosen] else 0.0
            updated = weight[k, chosen, run] * forgetting + 1.0
            weight[k, chosen, run] = updated
            estimate[k, chosen, run] = (
                estimate[k, chosen, run] + (z - estimate[k, chosen, run]) / updated
            )
            observations[k, chosen, run] += 1.0
            if deciding[k]:
                waiting[n_waiting] = run
                waiting_automaton[n_waiting] = k
                n_waiting += 1
                continue
            for j in range(size):
                cost[j] = cost_offset[k, j] - estimate[k, j, run]
            _reinforce(probability, updates, cost, size, k, run, gain)
        if n_waiting == 0:
            continue
        # each algorithm of a deciding automaton by the best design through it
        for i in range(n_waiting):
            _automaton_values(
                probability, estimate, weighted_cost, sizes, expected, event_r, event_c, waiting[i]
            )
        _rate_rows(row_automaton, row_fixed, row_order, row_shared, estimate, weighted_cost,
                   event_r, event_c, waiting[:n_waiting], prefix_r, prefix_c, rated)  # fmt: skip
        for i in range(n_waiting):
            run, k = waiting[i], waiting_automaton[i]
            size = sizes[k]
            for j in range(size):  # a slot no row fixes: its own J (1 - R + rho C)
                cost[j] = (1.0 - estimate[k, j, run]) + weighted_cost[k, j]
            for g in range(group_first[k], group_end[k]):
                least = np.inf
                for entry in range(group_start[g], group_stop[g]):
                    least = min(least, rated[pair_rows[entry], i])
                cost[group_slot[g]] = least
            _reinforce(probability, updates, cost, size, k, run, gain)

    # Step 3 (propagation): each automaton's R and C, from the estimates after step 2.
    for run in range(runs):
        _automaton_values(
            probability, estimate, weighted_cost, sizes, expected, event_r, event_c, run
        )
    if decides:  # every design row rated; a task's J the least of its rows', a production's
        everyone = np.arange(runs)
        _rate_rows(row_automaton, row_fixed, row_order, row_shared, estimate, weighted_cost,
                   event_r, event_c, everyone, prefix_r, prefix_c, rated)  # fmt: skip
        for c in range(n_sets):
            for j in range(n_members):
                for run in range(runs):
                    production_cost[c, j, run] = np.inf
        for d in range(n_tasks):
            for run in range(runs):
                least = np.inf
                for b in range(task_rows.shape[1]):
                    row = task_rows[d, b]
                    if row < 0:
                        break
                    least = min(least, rated[row, run])
                task_cost[run] = least
            for k in range(task_steps[d]):
                p = task_productions[d, k]
                c, j = production_set[p], production_slot[p]
                for run in range(runs):
                    production_cost[c, j, run] = min(production_cost[c, j, run], task_cost[run])

    # Step 3 without deciding positions: each task's J; a production's J is the least J of the
    # tasks through it: the tasks below one step of the derivations are consecutive, so each
    # step's least J is folded into its production's when the walk leaves the step.
    for c in range(n_sets if not decides else 0):
        for j in range(n_members):
            for run in range(runs):
                production_cost[c, j, run] = np.inf
    for d in range(n_tasks + 1 if not decides else 0):
        shared = shared_steps[d] if d < n_tasks else 0
        if d > 0:
            for k in range(task_steps[d - 1] - 1, shared - 1, -1):
                p = task_productions[d - 1, k]
                c, j = production_set[p], production_slot[p]
                for run in range(runs):
                    production_cost[c, j, run] = min(production_cost[c, j, run], below[k, run])
                    if k > 0:
                        below[k - 1, run] = min(below[k - 1, run], below[k, run])
        if d == n_tasks:
            break
        for k in range(shared, task_steps[d]):
            start = step_ends[d, k - 1] if k > 0 else 0
            for run in range(runs):
                product = prefix[k, run]
                summed = prefix_cost[k, run]
                for position in range(start, step_ends[d, k]):
                    product *= event_r[automata[d, position], run]
                    summed += event_c[automata[d, position], run]
                prefix[k + 1, run] = product
                prefix_cost[k + 1, run] = summed
                below[k, run] = np.inf
        last = task_steps[d] - 1
        for run in range(runs):
            below[last, run] = min(
                below[last, run], (1.0 - prefix[last + 1, run]) + prefix_cost[last + 1, run]
            )

    member_cost = np.empty(n_members)
    for run in range(runs):
        task = tasks[run]
        for c in range(n_sets):
            if passes[task, c]:
                for j in range(conflict_sizes[c]):
                    member_cost[j] = production_cost[c, j, run]
                _reinforce(
                    production_probability,
                    conflict_updates,
                    member_cost,
                    conflict_sizes[c],
                    c,
                    run,
                    gain,
                )

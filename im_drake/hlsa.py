"""The two-level Hierarchical Learning Stochastic Automaton (HLSA), batched over independent runs.

One :class:`HLSA` holds ``runs`` independent machines (sample functions). Each has one automaton
per conflict set of the grammar (Organization level) and one per event (Coordination level), for
every environment state when the state is observed, one shared set when it is not, plus a
reliability estimate and an observation count per (state set, algorithm). One iteration follows
docs/design.md ("One iteration, precisely") exactly:

1. sample a task by walking the grammar with the current production probabilities;
2. for each event occurrence in order: sample an algorithm, execute it, update its reliability
   estimate, then update the event's automaton with Fu's scheme on the current estimated J of all
   of its algorithms;
3. for every conflict set the derivation passed through, compute each production's J by bottom-up
   propagation (event -> task -> production) and update that automaton once.

Two ways of executing step 2 give the same process: :meth:`HLSA.step_table` (vectorised Bernoulli
draws; occurrences of *different* events commute, since they touch disjoint automata and estimates,
so the first occurrences of all events are processed together, then the second ones, ...) and
:meth:`HLSA.step_environment` (any :class:`~im_drake.environment.Environment`, one call per event
in task order, the world state flowing through the episode's context). With numba installed,
:meth:`HLSA.step_table` runs each iteration as the compiled kernel of :mod:`im_drake.accelerated`
(the same draws and expressions, so the same numbers).

Arrays are laid out ``[state set, alternative, run]``: all algorithms of all events in file order
(event by event), or all productions in file order (conflict set by conflict set).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from im_drake.accelerated import derivation_steps, table_kernel
from im_drake.environment import Environment, Outcome, execute_safely
from im_drake.layout import MachineLayout
from im_drake.learning import LearningConfig
from im_drake.machine import Machine


@dataclass
class Execution:
    """One executed algorithm, as recorded by :meth:`HLSA.step_environment`."""

    run: int
    event: str
    algorithm: str
    outcome: Outcome


class HLSA:
    """``runs`` independent HLSAs for one machine, advanced together one iteration at a time."""

    def __init__(self, machine: Machine, runs: int, config: LearningConfig | None = None) -> None:
        if runs < 1:
            raise ValueError(f"runs must be >= 1, got {runs}")
        self.machine = machine
        self.config = config or LearningConfig()
        self.layout = layout = MachineLayout(machine, self.config.coordination)
        self.runs = runs
        n_sets = len(machine.states) if self.config.observed else 1
        n_algorithms = len(layout.events.owner)
        n_productions = len(layout.conflict_sets.owner)

        self.reliability = np.zeros((n_sets, n_algorithms, runs))
        self.weight = np.zeros_like(self.reliability)
        self.observations = np.zeros_like(self.reliability)
        self.algorithm_probability = np.empty_like(self.reliability)
        self.algorithm_probability[...] = layout.initial_algorithm_probability
        self.event_updates = np.zeros((n_sets, len(layout.automata), runs))
        self.production_probability = np.empty((n_sets, n_productions, runs))
        self.production_probability[...] = layout.initial_production_probability
        self.conflict_updates = np.zeros((n_sets, len(layout.conflict_sets.sizes), runs))
        self._rho_cost = machine.rho * layout.cost
        self._cost_offset = 1.0 + self._rho_cost
        self._ones = np.ones((1, runs))
        self._event_shape = (len(layout.automata), runs)
        self._task_cost = layout.task_event_counts @ (layout.events.membership * self._rho_cost.T)
        """``[task, row]``: rho times the task's cost when the row's algorithm serves its event."""
        self.production_cost = np.stack([self._production_costs(s) for s in range(n_sets)])
        self._kernel = table_kernel(self.config) if self.config.compiled else None
        tasks_of_cost, rows_of_cost = np.nonzero(self._task_cost)  # task by task, row by row
        cost_starts = np.searchsorted(tasks_of_cost, np.arange(len(layout.tasks) + 1))
        # The kernel streams the [task, ...] arrays once per run and iteration: 32-bit indices
        # halve the memory it reads.
        self._sparse_task_cost = (
            cost_starts,
            rows_of_cost.astype(np.int32),
            self._task_cost[tasks_of_cost, rows_of_cost],
        )
        task_steps, shared_steps, step_ends = derivation_steps(
            layout.task_rows, layout.task_sequences, layout.production_words
        )
        self._kernel_layout = (
            layout.block_starts,
            np.array(layout.events.sorted_sizes),
            layout.events.owner,
            np.array([block.start for block in layout.conflict_sets.blocks]),
            np.array(layout.conflict_sets.sorted_sizes),
            layout.task_rows.astype(np.int32),
            layout.task_sequences.astype(np.int32),
            layout.task_event_counts,
            layout.task_passes,
            task_steps,
            shared_steps,
            step_ends.astype(np.int32),
        )

    # -- the cost function and its propagation ----------------------------------------------

    def algorithm_costs(self, state_set: int | slice = slice(None)) -> np.ndarray:
        """Estimated ``J = 1 - R + rho C`` of every algorithm ``[(set,) algorithm, run]``."""
        return self._cost_offset - self.reliability[state_set]

    def task_costs(self, state_set: int) -> np.ndarray:
        """Estimated J of every task ``[task, run]`` by the propagation rules of docs/design.md
        ("Bottom-up propagation").

        Event: R and C of its best-rated algorithm (or the probability-weighted means). Task (its
        events in series, independent): ``R = prod R_e``, ``C = sum C_e``.
        """
        layout = self.layout
        if self.config.propagation == "best":
            weights = layout.events.first_least(self.algorithm_costs(state_set))
        else:
            weights = self.algorithm_probability[state_set]
        event_reliability = layout.events.total(weights * self.reliability[state_set])
        padded = np.concatenate([event_reliability, self._ones])
        task_reliability = padded[layout.task_sequences].prod(axis=1)
        return 1.0 - task_reliability + self._task_cost @ weights

    def _production_costs(self, state_set: int) -> np.ndarray:
        """Each production's J ``[production row, run]``: the least J of the tasks through it."""
        task_cost = self.task_costs(state_set)
        least = np.full((len(self.layout.production_in_task), self.runs), np.inf)
        for step in self.layout.task_rows.T:  # the tasks' productions, step by step
            tasks = np.flatnonzero(step >= 0)
            tasks = tasks[np.argsort(step[tasks], kind="stable")]
            rows, starts = np.unique(step[tasks], return_index=True)
            least[rows] = np.minimum(least[rows], np.minimum.reduceat(task_cost[tasks], starts))
        return least

    # -- one iteration -------------------------------------------------------------------------

    def state_set(self, state: int) -> int:
        """The automata set used in environment ``state``."""
        return state if self.config.observed else 0

    def sample_tasks(self, state_set: int, uniforms: np.ndarray) -> np.ndarray:
        """Step 1: a task index per run, walking the grammar with the production probabilities.

        A walk samples each derivation with the product of its productions' probabilities: that
        product is computed for every task and one uniform per run picks one.
        """
        probability = np.concatenate(
            [self.production_probability[state_set], np.ones((1, self.runs))]
        )
        task_probability = probability[self.layout.task_rows].prod(axis=1)
        cumulative = np.cumsum(task_probability, axis=0)
        return (uniforms * cumulative[-1] >= cumulative).sum(axis=0)

    def learn_from(
        self,
        state_set: int,
        active: np.ndarray,
        executed: np.ndarray,
        successes: np.ndarray,
    ) -> None:
        """Step 2's updates: the estimates of the executed algorithms, then their events' automata.

        ``active[event, run]``: the event occurred; ``executed[row, run]``: the algorithm ran (one
        per active event); ``successes[row, run]``: its z (read only where executed).
        """
        events = self.layout.events
        self.config.estimator.update(
            self.reliability[state_set], self.weight[state_set], executed, successes
        )
        self.observations[state_set] += executed
        self.config.scheme.update(
            events,
            self.algorithm_probability[state_set],
            self.event_updates[state_set],
            self.algorithm_costs(state_set),
            active,
        )

    def update_organization(self, state_set: int, tasks: np.ndarray) -> None:
        """Step 3: update every conflict set the chosen derivations passed through."""
        self.production_cost[state_set] = self._production_costs(state_set)
        self.config.scheme.update(
            self.layout.conflict_sets,
            self.production_probability[state_set],
            self.conflict_updates[state_set],
            self.production_cost[state_set],
            self.layout.task_passes[tasks].T,
        )

    def step_table(
        self, state: int, reliability: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        """One iteration against Bernoulli outcomes, ``reliability[row, 1]`` in ``state``.

        Returns the task index chosen by each run. With numba installed and Fu's scheme with the
        recursive mean, the iteration runs compiled (:mod:`im_drake.accelerated`) on the same draws.
        """
        state_set = self.state_set(state)
        events = self.layout.events
        probability = self.algorithm_probability[state_set]
        # One call to the generator per iteration: the task's uniform, then two per event per round.
        draws = rng.random((1 + 2 * self.layout.max_occurrences, *self._event_shape), np.float32)
        if self._kernel is not None:
            tasks = np.empty(self.runs, dtype=np.int64)
            self._kernel(
                draws,
                probability,
                self.reliability[state_set],
                self.weight[state_set],
                self.observations[state_set],
                self.event_updates[state_set],
                self.production_probability[state_set],
                self.conflict_updates[state_set],
                self.production_cost[state_set],
                reliability[:, 0],
                self._cost_offset[:, 0],
                *self._sparse_task_cost,
                self.config.estimator.forgetting,
                self.config.propagation == "expected",
                *self._kernel_layout,
                tasks,
            )
            return tasks
        tasks = self.sample_tasks(state_set, draws[0, 0])
        occurrences = self.layout.task_event_counts[tasks].T
        for round_ in range(int(occurrences.max())):
            active = occurrences > round_
            executed = events.choose(probability, np.where(active, draws[1 + 2 * round_], 3.0))
            successes = events.spread(draws[2 + 2 * round_]) < reliability
            self.learn_from(state_set, active, executed, successes)
        self.update_organization(state_set, tasks)
        return tasks

    def step_environment(
        self,
        state: int,
        environment: Environment,
        rngs: Sequence[np.random.Generator],
    ) -> tuple[np.ndarray, list[Execution]]:
        """One iteration against any environment, event by event in task order.

        ``rngs[r]`` is run r's generator: it samples the run's decisions and is handed to the
        environment's episode, so a run's numbers do not depend on how runs are spread over
        workers. Returns the chosen tasks and every executed algorithm with its outcome.
        """
        state_set = self.state_set(state)
        layout = self.layout
        tasks = self.sample_tasks(state_set, np.array([rng.random() for rng in rngs]))
        contexts = [
            environment.start_episode(state, layout.tasks[d], rng)
            for d, rng in zip(tasks, rngs, strict=True)
        ]
        executions: list[Execution] = []
        sequences = layout.task_sequences[tasks]
        for position in range(sequences.shape[1]):
            active = np.zeros((len(layout.events.sizes), self.runs), dtype=bool)
            executed = np.zeros((len(layout.events.owner), self.runs), dtype=bool)
            successes = np.zeros_like(executed)
            for run in np.flatnonzero(sequences[:, position] >= 0):
                k = sequences[run, position]
                event = layout.event(k)
                rows = layout.block_starts[: len(event.algorithms)] + k
                cumulative = np.cumsum(self.algorithm_probability[state_set, rows, run])
                slot = min(int((rngs[run].random() >= cumulative).sum()), len(rows) - 1)
                name = event.algorithms[slot].name
                outcome = execute_safely(environment, state, event.id, name, contexts[run])
                executions.append(Execution(int(run), event.id, name, outcome))
                active[k, run] = True
                executed[rows[slot], run] = True
                successes[rows[slot], run] = outcome.success
            self.learn_from(state_set, active, executed, successes)
        self.update_organization(state_set, tasks)
        return tasks, executions

    # -- what is recorded ----------------------------------------------------------------------

    def state_arrays(self) -> tuple[np.ndarray, ...]:
        """The learned state in internal row order, as :meth:`arrange` takes it."""
        return (
            self.algorithm_probability,
            self.reliability,
            self.production_probability,
            self.production_cost,
        )

    def arrange(
        self,
        algorithm_probability: np.ndarray,
        reliability: np.ndarray,
        production_probability: np.ndarray,
        production_cost: np.ndarray,
    ) -> np.ndarray:
        """Stack state arrays ``[..., row, run]`` into ``[..., quantity, set, alternative, run]``.

        Quantity 0 is the probability, 1 the estimated J. Alternatives are all algorithms in file
        order (event by event), then all productions in file order. Leading axes (e.g. iterations)
        are kept.
        """
        algorithms, productions = self.layout.algorithm_rows, self.layout.production_rows
        probability = np.concatenate(
            [
                algorithm_probability[..., algorithms, :],
                production_probability[..., productions, :],
            ],
            axis=-2,
        )
        cost = np.concatenate(
            [
                self._cost_offset[algorithms] - reliability[..., algorithms, :],
                production_cost[..., productions, :],
            ],
            axis=-2,
        )
        return np.stack([probability, cost], axis=-4)

    def snapshot(self) -> np.ndarray:
        """Probability and estimated J of each alternative ``[quantity, set, alternative, run]``."""
        return self.arrange(*self.state_arrays())

    def learned(self) -> tuple[np.ndarray, np.ndarray]:
        """Reliability estimates and observation counts ``[set, algorithm, run]`` (algorithms
        automaton by automaton, in file order)."""
        rows = self.layout.algorithm_rows
        return self.reliability[:, rows], self.observations[:, rows]

    def moments(self) -> np.ndarray:
        """Sums over runs of :meth:`snapshot` and of its square: ``[moment, quantity, set, alt]``.

        Computed without building the snapshot (the hot path of large vectorised experiments):
        an algorithm's J is ``c - R`` with ``c = 1 + rho C``, so its moments follow from R's.
        """
        runs = self.runs
        offset = 1.0 + self._rho_cost[:, 0]

        def sums(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return values.sum(axis=-1), np.einsum("sar,sar->sa", values, values)

        p_sum, p_square = sums(self.algorithm_probability)
        r_sum, r_square = sums(self.reliability)
        j_sum = runs * offset - r_sum
        j_square = runs * offset**2 - 2.0 * offset * r_sum + r_square
        q_sum, q_square = sums(self.production_probability)
        c_sum, c_square = sums(self.production_cost)
        algorithms, productions = self.layout.algorithm_rows, self.layout.production_rows

        def joined(algorithm_part: np.ndarray, production_part: np.ndarray) -> np.ndarray:
            return np.concatenate(
                [algorithm_part[:, algorithms], production_part[:, productions]], axis=1
            )

        return np.array(
            [
                [joined(p_sum, q_sum), joined(j_sum, c_sum)],
                [joined(p_square, q_square), joined(j_square, c_square)],
            ]
        )

"""The batched learner of any :mod:`im_drake.schemes` scheme, with automata keyed by context.

One :class:`Learner` holds ``runs`` independent machines (for every environment state when the
state is observed, one shared set otherwise). One iteration, for every run:

1. the scheme plans: it picks a task (Fu: by walking the grammar with the production
   probabilities; Thompson: the task of least sampled J);
2. for each position of the task in order: the automaton serving the occurrence is looked up from
   the event and, for an event with a context, the algorithm its source occurrence ran; the scheme
   chooses an algorithm, the environment executes it, the scheme observes the outcome;
3. the scheme finishes the iteration (Fu: updates the conflict sets the derivation passed).

Against the table environment all runs advance together, the outcomes drawn from the uniforms the
caller passes (so that several schemes can be run on the same environment random numbers: a
success is ``u < R``, with one uniform per (iteration, position, run)); against any other
environment (Drake) one call per occurrence. See docs/design.md, "Learning schemes".
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from im_drake.environment import Environment, Execution, execute_safely
from im_drake.hierarchy import Hierarchy, Keying, Propagation, hierarchy_of
from im_drake.machine import Machine
from im_drake.schemes import Fu, Observation, Prior, Scheme


@dataclass(frozen=True)
class PriorBelief:
    """Model-based reliabilities to start from: ``reliability[(event, algorithm, state, context
    value)]`` (context value ``""`` for events without a context) with ``strength[same key]``
    pseudo-observations. Keys it leaves out get no prior."""

    reliability: Mapping[tuple[str, str, int, str], float]
    strength: Mapping[tuple[str, str, int, str], float]
    source: str = ""
    """Where the belief came from (a file name), for the records."""


@dataclass(frozen=True)
class Footprint:
    """The sizes of a learner's records, known from its machine and settings before any learner
    is built (the memory checks of the commands use them)."""

    state_bytes_per_run: int
    """Bytes per run of :meth:`Learner.state_arrays` (float64)."""
    snapshot_shape: tuple[int, int, int]
    """``[quantity, set, alternative]`` of :meth:`Learner.snapshot` (without its run axis)."""

    @classmethod
    def of(
        cls, machine: Machine, scheme: Scheme, keying: Keying = "context", observed: bool = False
    ) -> Footprint:
        h = hierarchy_of(machine, keying)
        sets = len(machine.states) if observed else 1
        A, S = h.valid.shape
        P, M = h.production_valid.shape
        deciding = len(scheme.rule(h).deciding_automata)
        floats = sets * (2 * A * S + 2 * P * M + deciding * S)
        width = int(h.sizes.sum()) + len(h.production_set)
        return cls(state_bytes_per_run=8 * floats, snapshot_shape=(2, sets, width))


class Learner:
    """``runs`` independent learning machines for one machine, advanced together."""

    def __init__(
        self,
        machine: Machine,
        runs: int,
        *,
        scheme: Scheme | None = None,
        keying: Keying = "context",
        observed: bool = False,
        forgetting: float = 1.0,
        propagation: Propagation = "best",
        prior: PriorBelief | None = None,
        prior_state: int = 0,
        compiled: bool = True,
    ) -> None:
        if runs < 1:
            raise ValueError(f"runs must be >= 1, got {runs}")
        self.machine = machine
        self.runs = runs
        self.observed = observed
        self.hierarchy = h = hierarchy_of(machine, keying)
        self.scheme = scheme if scheme is not None else Fu()
        self.sets = len(machine.states) if observed else 1
        A, S = h.valid.shape
        self.observations = np.zeros((self.sets, A, S, runs))
        self._columns = np.arange(runs)
        states = range(self.sets) if observed else [prior_state]
        self.scheme.bind(
            h,
            self.sets,
            runs,
            None if prior is None else prior_arrays(h, prior, list(states)),
            forgetting,
            propagation,
        )
        self._kernel = self.scheme.fast_path(self.observations) if compiled else None
        """The scheme's compiled table iteration (experiments' protocol), or None."""

    def state_set(self, state: int) -> int:
        return state if self.observed else 0

    # -- one iteration ---------------------------------------------------------------------------

    def step_table(
        self,
        state: int,
        truth: np.ndarray,
        rng: np.random.Generator,
        uniforms: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """One iteration against Bernoulli outcomes: ``truth[event, context, slot]`` in ``state``.

        The random numbers, two protocols:

        - ``uniforms`` None (experiments): one call to ``rng`` draws the iteration's uniforms,
          ``[1 + 2 * rounds, automaton, run]`` (32-bit): row 0 the task's, then per round ``r``
          (the ``r``-th occurrence of an automaton in the task) row ``1 + 2r`` its choice's and
          ``2 + 2r`` its outcome's, a success where the uniform is below R; a scheme that samples
          otherwise (Thompson's posteriors) draws from ``rng`` after. With Fu's scheme and no
          deciding position the compiled kernel of :mod:`im_drake.accelerated` runs the same
          iteration on the same draws (``Fu.compiled``).
        - ``uniforms[position, run]`` (comparisons, :mod:`im_drake.compare`): the environment's,
          shared by the schemes compared; the scheme's choices come from ``rng``.

        Returns the task of every run and the slot executed at each position ``[position, run]``
        (-1 after the task's end).
        """
        h, scheme, q = self.hierarchy, self.scheme, self.state_set(state)
        columns = self._columns
        draws = None
        if uniforms is None:
            draws = rng.random((1 + 2 * h.rounds, len(h.automata), self.runs), np.float32)
            if self._kernel is not None:
                return self._kernel.step(q, truth, draws)
        tasks = scheme.plan(q, rng, None if draws is None else draws[0, 0])
        slots = np.full((h.length, self.runs), -1)
        seen = np.zeros((len(h.automata), self.runs), dtype=np.int64) if draws is not None else None
        for position in range(h.length):
            event, alive, automaton, context = h.occurrence(tasks, position, slots)
            if not alive.any():
                break
            if draws is None:
                slot = scheme.choose(q, position, automaton, alive, rng)
                outcome = uniforms[position]
            else:
                served = np.where(alive, seen[automaton, columns], 0)  # 0 after the end
                row = h.draw_row[automaton]
                choice = draws[1 + 2 * served, row, columns]
                slot = scheme.choose(q, position, automaton, alive, rng, choice)
                outcome = draws[2 + 2 * served, row, columns]
                seen[automaton[alive], columns[alive]] += 1
            success = outcome < truth[np.maximum(event, 0), context, slot]
            slots[position] = np.where(alive, slot, -1)
            self._observe(q, automaton, slot, success, alive)
        scheme.finish(q, tasks)
        return tasks, slots

    def _observe(
        self,
        q: int,
        automaton: np.ndarray,
        slot: np.ndarray,
        success: np.ndarray,
        alive: np.ndarray,
    ) -> None:
        counts = self.observations[q]
        counts[automaton[alive], slot[alive], self._columns[alive]] += 1.0
        self.scheme.observe(Observation(q, automaton, slot, success.astype(float), alive, counts))

    def step_environment(
        self,
        state: int,
        environment: Environment,
        rngs: Sequence[np.random.Generator],
    ) -> tuple[np.ndarray, np.ndarray, list[Execution]]:
        """One iteration against any environment, event by event in task order.

        ``rngs[r]`` is handed to run r's episode; the scheme's choices are drawn from ``rngs[0]``
        (one run per learner, as the experiments run it, keeps a run's numbers independent of how
        runs are spread over workers). Returns the tasks, the slot executed at each position
        ``[position, run]`` (-1 after the end) and every executed algorithm with its outcome.
        """
        h, scheme, q = self.hierarchy, self.scheme, self.state_set(state)
        rng = rngs[0]
        tasks = scheme.plan(q, rng)
        contexts = [
            environment.start_episode(state, h.tasks[d], run_rng)
            for d, run_rng in zip(tasks, rngs, strict=True)
        ]
        slots = np.full((h.length, self.runs), -1)
        executions: list[Execution] = []
        events = self.machine.events
        for position in range(h.length):
            event, alive, automaton, _ = h.occurrence(tasks, position, slots)
            if not alive.any():
                break
            slot = scheme.choose(q, position, automaton, alive, rng)
            success = np.zeros(self.runs, dtype=bool)
            for run in np.flatnonzero(alive):
                spec = events[event[run]]
                name = spec.algorithms[slot[run]].name
                outcome = execute_safely(environment, state, spec.id, name, contexts[run])
                executions.append(Execution(int(run), spec.id, name, outcome))
                success[run] = outcome.success
            slots[position] = np.where(alive, slot, -1)
            self._observe(q, automaton, slot, success, alive)
        scheme.finish(q, tasks)
        return tasks, slots, executions

    # -- what is recorded ------------------------------------------------------------------------

    def state_arrays(self) -> tuple[np.ndarray, ...]:
        """The learned state, as :meth:`arrange` takes it."""
        scheme = self.scheme
        return (
            scheme.probability(),
            scheme.estimate(),
            scheme.production_probability(),
            scheme.production_cost(),
            scheme.alternative_cost(),
        )

    def arrange(
        self,
        probability: np.ndarray,
        estimate: np.ndarray,
        production_probability: np.ndarray,
        production_cost: np.ndarray,
        alternative_cost: np.ndarray,
    ) -> np.ndarray:
        """Stack state arrays into ``[..., quantity, set, alternative, run]``: quantity 0 the
        probability, 1 the estimated J; alternatives every automaton's algorithms in file order,
        then every production in file order (:meth:`Hierarchy.alternatives`).

        An algorithm's estimated J is its own ``1 - R + rho C``, except for an algorithm of a
        deciding automaton: the least estimated J of the designs through it (``alternative_cost``
        ``[..., set, deciding automaton, slot, run]``, docs/design.md)."""
        h = self.hierarchy
        automaton, slot = h.flat_index()
        offset = (1.0 + h.weighted_cost[automaton, slot])[:, None]
        ps, pk = h.production_set, h.production_slot
        p = np.concatenate(
            [probability[..., automaton, slot, :], production_probability[..., ps, pk, :]],
            axis=-2,
        )
        own = offset - estimate[..., automaton, slot, :]
        rule = self.scheme.h  # the scheme's (the local rule's rates no algorithm by designs)
        deciding = np.flatnonzero(rule.deciding[automaton])
        if deciding.size:
            index = np.searchsorted(rule.deciding_automata, automaton[deciding])
            own[..., deciding, :] = alternative_cost[..., index, slot[deciding], :]
        j = np.concatenate([own, production_cost[..., ps, pk, :]], axis=-2)
        return np.stack([p, j], axis=-4)

    def snapshot(self) -> np.ndarray:
        """Probability and estimated J of each alternative ``[quantity, set, alternative, run]``."""
        return self.arrange(*self.state_arrays())

    def moments(self) -> np.ndarray:
        """Sums over runs of :meth:`snapshot` and of its square ``[moment, quantity, set, alt]``."""
        values = self.snapshot()
        return np.stack([values.sum(axis=-1), np.square(values).sum(axis=-1)])

    def learned(self) -> tuple[np.ndarray, np.ndarray]:
        """Reliability estimates and observation counts ``[set, algorithm, run]`` (the recorded
        algorithm alternatives, in order)."""
        automaton, slot = self.hierarchy.flat_index()
        return (
            self.scheme.estimate()[:, automaton, slot],
            self.observations[:, automaton, slot],
        )

    def recommended(self, q: int) -> tuple[np.ndarray, np.ndarray]:
        """The design each run recommends in set ``q``: the design of least estimated J by the
        rule of docs/design.md ("Decisions for what follows"), point estimates, as ``(task [run],
        slot [position, run])``."""
        return self.scheme.estimated(q).recommended()


def prior_arrays(hierarchy: Hierarchy, prior: PriorBelief, states: list[int]) -> Prior:
    """The prior of every (set, automaton, slot): the mean over the context values (and tasks)
    the automaton pools of the belief's reliabilities, with the mean strength."""
    machine = hierarchy.machine
    events = machine.events
    A, S = hierarchy.valid.shape
    mean = np.zeros((len(states), A, S))
    strength = np.zeros((len(states), A, S))
    pooled: list[set[int]] = [set() for _ in range(A)]
    T, L, _ = hierarchy.automaton_of.shape
    for d in range(T):
        for position in range(L):
            if hierarchy.event_of[d, position] < 0:
                continue
            for slot in range(S):
                pooled[hierarchy.automaton_of[d, position, slot]].add(
                    int(hierarchy.context_of[d, position, slot])
                )
    for i, automaton in enumerate(hierarchy.automata):
        event = events[automaton.event]
        values = [event.context_values[c] for c in sorted(pooled[i])]
        for j, algorithm in enumerate(event.algorithms):
            for s, state in enumerate(states):
                keys = [(event.id, algorithm.name, state, v) for v in values]
                known = [k for k in keys if k in prior.reliability]
                if known:
                    mean[s, i, j] = np.mean([prior.reliability[k] for k in known])
                    strength[s, i, j] = np.mean([prior.strength[k] for k in known])
    return Prior(mean=mean, strength=strength)

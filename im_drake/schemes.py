"""Learning schemes behind one interface: how a batch of HLSAs chooses, and learns from outcomes.

One class per scheme (as SMPyBandits has one class per policy), each vectorised over independent
runs on the dense arrays of a :class:`~im_drake.hierarchy.Hierarchy`. A scheme sees, per
iteration: the environment state set, then for each event occurrence the automaton that serves it,
the alternative executed and its outcome, and the observation counts (the engine,
:class:`~im_drake.learner.Learner`, calls :meth:`Scheme.plan`, then :meth:`Scheme.choose` and
:meth:`Scheme.observe` per occurrence, then :meth:`Scheme.finish`).

- Probability schemes keep explicit action probabilities and the recursive reliability estimate:
  :class:`Fu` (the paper's stochastic approximation, gain ``1/(N+2)``) and :class:`Pursuit`
  (constant gain).
- Posterior schemes keep a Beta posterior per (state set, automaton, algorithm): :class:`Thompson`
  (sample reliabilities, take the task and algorithms of least sampled J through the same
  propagation), :class:`KLUCB` (the same with optimistic Kullback-Leibler upper confidence
  reliabilities), :class:`ESCB` (KL-UCB's algorithms, each task rated with one confidence bound
  on its whole product of reliabilities), :class:`DiscountedThompson` (posteriors discounted
  toward the prior every iteration, for a state change the machine is not told of),
  :class:`DiscountedKLUCB` (the same with KL-UCB's bounds), :class:`SlidingKLUCB` (KL-UCB on the
  outcomes of a sliding window of iterations) and :class:`ChangeDetectionThompson` (a two-sided
  Bernoulli CUSUM per algorithm that restarts its posterior when it fires).

What ``probability`` means for each (recorded in ``curves.csv``): for probability schemes the
automaton's action probability; for posterior schemes the probability that the alternative is the
least-J one of its automaton (or conflict set) under the draw the policy acted on at that
iteration, i.e. 1 for the alternative the policy takes when its automaton is reached. Averaged
over runs it estimates the posterior probability of being the least-J alternative without bias
(docs/design.md, "Learning schemes").
"""

from __future__ import annotations

import typing
from abc import ABC, abstractmethod
from dataclasses import dataclass, fields, replace
from typing import ClassVar

import numpy as np
from scipy.special import betaln, expit

from im_drake.accelerated import CompiledIteration, compiled
from im_drake.hierarchy import Decisions, Hierarchy
from im_drake.kl_bounds import escb_upper, kl_upper
from im_drake.workspace import Workspace


@dataclass(frozen=True)
class Observation:
    """One position of an iteration, per run: the automaton that served the occurrence, the slot
    executed, its outcome (1.0 success, 0.0 failure), whether the run had an occurrence there, and
    the state set's observation counts ``[automaton, slot, run]`` (this observation included)."""

    q: int
    automaton: np.ndarray
    slot: np.ndarray
    success: np.ndarray
    alive: np.ndarray
    counts: np.ndarray

    def executed(self) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(q, automaton, slot, success, run)`` of the runs that had an occurrence."""
        runs = np.flatnonzero(self.alive)
        return self.q, self.automaton[runs], self.slot[runs], self.success[runs], runs


@dataclass
class Prior:
    """Model-informed Beta priors: ``mean[set, automaton, slot]`` reliabilities with ``strength``
    pseudo-observations each (0 where the model says nothing). Probability schemes start their
    estimate at ``mean`` with weight ``strength``; posterior schemes add ``strength * mean``
    successes and ``strength * (1 - mean)`` failures to their uniform Beta(1, 1)."""

    mean: np.ndarray
    strength: np.ndarray


class Scheme(ABC):
    """A learning scheme for a batch of runs. Subclasses are dataclasses of their parameters."""

    name: ClassVar[str]
    """The name ``--scheme`` selects it by."""
    probabilistic: ClassVar[bool] = False
    """True for schemes with explicit action probabilities (they honour ``propagation``)."""

    def bind(
        self,
        hierarchy: Hierarchy,
        sets: int,
        runs: int,
        prior: Prior | None,
        forgetting: float = 1.0,
        propagation: str = "best",
    ) -> None:
        """Allocate the scheme's state for ``sets`` automata sets of ``runs`` runs."""
        self.h = hierarchy = self.rule(hierarchy)
        self.sets = sets
        self.runs = runs
        self.forgetting = forgetting
        self.propagation = propagation
        A, S = hierarchy.valid.shape
        N, M = hierarchy.production_valid.shape
        self._columns = np.arange(runs)
        self._work = Workspace()
        """Work arrays of the plan and the learning steps (reused every iteration)."""
        self._estimate_work = [Workspace() for _ in range(sets)]
        """Work arrays of each set's point-estimate decisions (cached until the next outcome)."""
        self._production_probability = np.empty((sets, N, M, runs))
        self._production_probability[...] = hierarchy.initial_production_probability[:, :, None]
        self._production_cost = np.zeros((sets, N, M, runs))
        self._decisions: list[Decisions | None] = [None] * sets
        self._stale = np.ones(sets, dtype=bool)
        self._allocate(prior)
        for q in range(sets):
            self._update_production_cost(q)

    @abstractmethod
    def _allocate(self, prior: Prior | None) -> None: ...

    @abstractmethod
    def plan(
        self, q: int, rng: np.random.Generator, uniform: np.ndarray | None = None
    ) -> np.ndarray:
        """Start an iteration in set ``q``: the task index of every run. ``uniform[run]``: the
        uniform a probability scheme samples its task with (else drawn from ``rng``)."""

    @abstractmethod
    def choose(
        self,
        q: int,
        position: int,
        automaton: np.ndarray,
        alive: np.ndarray,
        rng: np.random.Generator,
        uniform: np.ndarray | None = None,
    ) -> np.ndarray:
        """The slot each run executes at ``position`` of its task, served by ``automaton[run]``
        (read only where ``alive``). ``uniform[run]``: the uniform a probability scheme samples
        its algorithm with (else drawn from ``rng``)."""

    @abstractmethod
    def observe(self, seen: Observation) -> None:
        """Learn from one position of the iteration: the executed alternatives and outcomes."""

    def finish(self, q: int, tasks: np.ndarray) -> None:
        """End of the iteration: the Organization level learns (by default, nothing: the
        production costs are recomputed from the estimates when asked for)."""
        self._stale[q] = True

    def fast_path(self, observations: np.ndarray) -> CompiledIteration | None:
        """A compiled table iteration of this scheme (the same numbers, faster), or None: the
        learner then runs the numpy iteration. ``observations[set, automaton, slot, run]`` are
        the learner's counts, updated by it."""
        return None

    @abstractmethod
    def estimate(self, q: int | None = None) -> np.ndarray:
        """Point estimate of every reliability ``[set, automaton, slot, run]`` (of set ``q``
        alone, ``[automaton, slot, run]``, when given)."""

    @abstractmethod
    def probability(self) -> np.ndarray:
        """Action probability of every algorithm ``[set, automaton, slot, run]`` (module doc)."""

    def production_probability(self) -> np.ndarray:
        """``[set, conflict set, slot, run]``."""
        return self._production_probability

    def production_cost(self) -> np.ndarray:
        """Estimated J of every production ``[set, conflict set, slot, run]``."""
        for q in np.flatnonzero(self._stale):
            self._update_production_cost(int(q))
        return self._production_cost

    def estimated(self, q: int) -> Decisions:
        """The decisions of the point estimates in set ``q`` (cached until the next outcome):
        every task's, production's and deciding algorithm's estimated J, and the design each run
        recommends."""
        if self._stale[q] or self._decisions[q] is None:
            self._update_production_cost(q)
        return self._decisions[q]

    def alternative_cost(self) -> np.ndarray:
        """Estimated J of every algorithm of a deciding automaton ``[set, deciding automaton,
        slot, run]``: the least estimated J of the designs through it
        (:meth:`Decisions.alternative_cost`)."""
        if not len(self.h.deciding_automata):
            return np.zeros((self.sets, 0, self.h.slots, self.runs))
        return np.stack([self.estimated(q).alternative_cost() for q in range(self.sets)])

    def _update_production_cost(self, q: int) -> None:
        work = self._estimate_work[q]
        self._decisions[q] = decisions = self._decide(q, self.estimate(q), work)
        self.h.production_costs(decisions.task_cost, out=self._production_cost[q], work=work)
        self._stale[q] = False

    def _decide(self, q: int, values: np.ndarray, work: Workspace | None = None) -> Decisions:
        """The decisions of ``values[automaton, slot, run]`` (the point estimates, or a scheme's
        index) in set ``q``, by the scheme's propagation rule; with ``work`` in its buffers."""
        weights = self.probability()[q] if self.propagation == "expected" else None
        return self.h.decide(values, weights, work=work)

    def rule(self, hierarchy: Hierarchy) -> Hierarchy:
        """The hierarchy the scheme decides on: ``hierarchy`` (the decision rule of
        docs/design.md), or its :meth:`~Hierarchy.without_decisions` for the local rule."""
        return hierarchy

    def fresh(self) -> Scheme:
        """A new scheme of the same parameters, not yet bound to a hierarchy."""
        return replace(self)  # type: ignore[type-var]

    @property
    def spec(self) -> str:
        """The scheme as ``--scheme`` writes it, its parameters that differ from their defaults
        included: ``thompson``, ``pursuit:gain=0.1``."""
        values = [
            f"{f.name}={_written(getattr(self, f.name))}"
            for f in fields(self)  # type: ignore[arg-type]
            if getattr(self, f.name) != f.default
        ]
        return self.name + (":" + ",".join(values) if values else "")

    def _require_flag(self, parameter: str) -> None:
        """A flag: ``True``/``False`` (``1``/``0`` as well, as ``--scheme`` writes them)."""
        self._require(parameter, getattr(self, parameter) in (False, True), "0 or 1")

    def _require(self, parameter: str, valid: bool, rule: str) -> None:
        """Raise :class:`ValueError` naming the scheme, ``parameter`` and its ``rule`` unless the
        value is ``valid`` (the parameters are checked when the scheme is made)."""
        if not valid:
            value = getattr(self, parameter)
            raise ValueError(f"{self.name}: {parameter} must be {rule}, got {value!r}")


def _written(value: object) -> str:
    """A parameter's value as ``--scheme`` writes it: a flag as 1 or 0."""
    return str(int(value)) if isinstance(value, bool) else repr(value)


def _least(cost: np.ndarray, axis: int) -> np.ndarray:
    """1 on every least entry along ``axis`` (ties all marked), shared equally: Fu's lambda."""
    least = (cost <= cost.min(axis=axis, keepdims=True)).astype(float)
    return least / least.sum(axis=axis, keepdims=True)


# ---------------------------------------------------------------------------------------------
# Probability schemes


class ProbabilityScheme(Scheme):
    """Explicit action probabilities updated toward the least estimated J (Fu's ``lambda``), and
    the recursive mean of the successes with forgetting factor ``beta`` (paper eq. 2)."""

    probabilistic = True

    @abstractmethod
    def step(self, updates: np.ndarray) -> np.ndarray:
        """The step size of an automaton that has had ``updates`` updates so far."""

    def _allocate(self, prior: Prior | None) -> None:
        h, sets, runs = self.h, self.sets, self.runs
        A, S = h.valid.shape
        self._probability = np.empty((sets, A, S, runs))
        self._probability[...] = (h.valid / h.sizes[:, None])[None, :, :, None]
        self._updates = np.zeros((sets, A, runs))
        self._conflict_updates = np.zeros((sets, len(h.conflict_sizes), runs))
        self._estimate = np.zeros((sets, A, S, runs))
        self._weight = np.zeros((sets, A, S, runs))
        if prior is not None:
            self._estimate[...] = prior.mean[..., None]
            self._weight[...] = prior.strength[..., None]

    def estimate(self, q: int | None = None) -> np.ndarray:
        return self._estimate if q is None else self._estimate[q]

    def probability(self) -> np.ndarray:
        return self._probability

    def plan(
        self, q: int, rng: np.random.Generator, uniform: np.ndarray | None = None
    ) -> np.ndarray:
        task_probability = self.h.task_probability(self._production_probability[q])
        cumulative = np.cumsum(task_probability, axis=0)
        u = rng.random(self.runs) if uniform is None else uniform
        return np.minimum((u * cumulative[-1] >= cumulative).sum(axis=0), len(cumulative) - 1)

    def choose(
        self,
        q: int,
        position: int,
        automaton: np.ndarray,
        alive: np.ndarray,
        rng: np.random.Generator,
        uniform: np.ndarray | None = None,
    ) -> np.ndarray:
        p = self._probability[q, automaton, :, self._columns]  # [run, slot]
        cumulative = np.cumsum(p, axis=1)
        u = (rng.random(self.runs) if uniform is None else uniform)[:, None]
        slot = (u >= cumulative).sum(axis=1)
        return np.minimum(slot, self.h.sizes[automaton] - 1)

    def observe(self, seen: Observation) -> None:
        q, k, j, z, runs = seen.executed()
        weight = self._weight[q, k, j, runs] * self.forgetting + 1.0
        self._weight[q, k, j, runs] = weight
        estimate = self._estimate[q, k, j, runs]
        self._estimate[q, k, j, runs] = estimate + (z - estimate) / weight
        self._stale[q] = True
        h = self.h
        cost = h.cost_offset[k] - self._estimate[q, k, :, runs]  # [run, slot]: 1 + rho C - R
        deciding = h.deciding[k]
        if deciding.any():  # rated by the best design through each of its algorithms
            through = self._decide(q, self._estimate[q], self._work).alternative_cost()
            index = np.searchsorted(h.deciding_automata, k[deciding])
            cost[deciding] = through[index, :, runs[deciding]]
        p = self._probability[q, k, :, runs]
        step = self.step(self._updates[q, k, runs])[:, None]
        self._probability[q, k, :, runs] = p + step * (_least(cost, 1) - p)
        self._updates[q, k, runs] += 1

    def fast_path(self, observations: np.ndarray) -> CompiledIteration | None:
        """Fu's and pursuit's compiled iteration (:mod:`im_drake.accelerated`) where it applies
        (numba installed, no deciding position); a subclass keeps the numpy iteration."""
        if type(self) not in (Fu, Pursuit):
            return None
        return compiled(self.h, self, observations)

    def finish(self, q: int, tasks: np.ndarray) -> None:
        self._update_production_cost(q)
        h = self.h
        cost = self._production_cost[q] + np.where(h.production_valid, 0.0, np.inf)[:, :, None]
        active = h.passes[tasks].T  # [conflict set, run]
        p = self._production_probability[q]
        step = self.step(self._conflict_updates[q]) * active
        p += step[:, None, :] * (_least(cost, 1) - p)
        self._conflict_updates[q] += active


@dataclass
class Fu(ProbabilityScheme):
    """Fu's stochastic-approximation scheme (paper eq. 3-4) in its implicit form: ``p(N+1) = p(N)
    + (lambda - p(N)) / (N+2)``, ``lambda`` 1 on the least estimated J (ties share it)."""

    name: ClassVar[str] = "fu"

    def step(self, updates: np.ndarray) -> np.ndarray:
        return 1.0 / (updates + 2.0)


@dataclass
class Pursuit(ProbabilityScheme):
    """A pursuit automaton: the probabilities move a constant fraction ``gain`` toward the
    alternative of least estimated J every update, so they keep following the estimates."""

    name: ClassVar[str] = "pursuit"
    gain: float = 0.05

    def __post_init__(self) -> None:
        self._require("gain", 0.0 < self.gain <= 1.0, "in (0, 1]")

    def step(self, updates: np.ndarray) -> np.ndarray:
        return np.full_like(updates, self.gain)


# ---------------------------------------------------------------------------------------------
# Posterior schemes


@dataclass
class PosteriorScheme(Scheme):
    """Beta posteriors per (set, automaton, algorithm); each iteration an *index* reliability per
    algorithm (a sample, or an upper confidence bound) rates every design (docs/design.md,
    "Decisions for what follows") and the policy executes the design of least J."""

    base: float = 1.0
    """Pseudo-successes and pseudo-failures of the uninformed prior, ``Beta(base, base)``."""
    trust: float = 0.7
    """With a model-informed prior: its weight in the robust prior ``trust Beta(model) + (1 -
    trust) Beta(base, base)``; the posterior moves the weight to the uninformed part when the
    outcomes contradict the model (1: the model prior alone)."""
    local: bool = False
    """1: the previous, local rule (every automaton, a context source too, at its own least J as
    the task is walked), for comparison: ``benchmarks/bench_learners.py`` prints it beside the
    rule."""

    def __post_init__(self) -> None:
        self._require("base", 0.0 < self.base <= 100.0, "in (0, 100]")
        self._require("trust", 0.0 < self.trust <= 1.0, "in (0, 1]")
        self._require_flag("local")

    def rule(self, hierarchy: Hierarchy) -> Hierarchy:
        return hierarchy.without_decisions() if self.local else hierarchy

    def _allocate(self, prior: Prior | None) -> None:
        h, sets, runs = self.h, self.sets, self.runs
        A, S = h.valid.shape
        self._prior_successes = np.full((sets, A, S, 1), float(self.base))
        self._prior_failures = np.full((sets, A, S, 1), float(self.base))
        self._mixed = prior is not None and self.trust < 1.0 and bool((prior.strength > 0).any())
        if prior is not None:
            self._prior_successes = self._prior_successes + (prior.strength * prior.mean)[..., None]
            self._prior_failures = (
                self._prior_failures + (prior.strength * (1.0 - prior.mean))[..., None]
            )
            informed = (prior.strength > 0)[..., None]
            self._log_odds = np.where(
                informed,
                np.log(self.trust / (1.0 - self.trust)) if self.trust < 1.0 else np.inf,
                -np.inf,
            )
            self._prior_norm = betaln(self._prior_successes, self._prior_failures) - betaln(
                self.base, self.base
            )
        self._successes = np.repeat(self._prior_successes, runs, axis=-1)
        self._failures = np.repeat(self._prior_failures, runs, axis=-1)
        self._choice = np.zeros((sets, A, S, runs))
        self._choice[...] = (h.valid / h.sizes[:, None])[None, :, :, None]
        self._planned = np.zeros((h.length, runs), dtype=int)
        self._iterations = np.zeros(sets)

    @abstractmethod
    def index(self, q: int, rng: np.random.Generator) -> np.ndarray:
        """The reliability each algorithm is rated with now ``[automaton, slot, run]``."""

    def model_weight(self, q: int | slice = slice(None)) -> np.ndarray:
        """Posterior weight of the model-informed part of the robust prior, per algorithm (0
        where there is no model prior): the prior odds ``trust / (1 - trust)`` times the ratio of
        the outcomes' marginal likelihoods under the two parts."""
        successes, failures = self._successes[q], self._failures[q]
        data_s = successes - self._prior_successes[q]
        data_f = failures - self._prior_failures[q]
        log_ratio = (
            betaln(successes, failures)
            - betaln(self.base + data_s, self.base + data_f)
            - self._prior_norm[q]
        )
        return expit(self._log_odds[q] + log_ratio)

    def posterior_parts(
        self, q: int | slice = slice(None)
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(weight, a, b, a0, b0)``: the robust posterior ``weight Beta(a, b) + (1 - weight)
        Beta(a0, b0)`` of every algorithm (weight 1 without a mixture)."""
        successes, failures = self._successes[q], self._failures[q]
        if not self._mixed:
            one = np.ones_like(successes)
            return one, successes, failures, successes, failures
        data_s = successes - self._prior_successes[q]
        data_f = failures - self._prior_failures[q]
        weight = self.model_weight(q)
        return weight, successes, failures, self.base + data_s, self.base + data_f

    def estimate(self, q: int | None = None) -> np.ndarray:
        where = slice(None) if q is None else q
        if not self._mixed:  # the posterior mean, in a buffer of its own per set
            successes = self._successes[where]
            mean = self._estimate_work[0 if q is None else q]("mean", successes.shape)
            np.add(successes, self._failures[where], out=mean)
            return np.divide(successes, mean, out=mean)
        weight, a, b, a0, b0 = self.posterior_parts(where)
        return weight * a / (a + b) + (1.0 - weight) * a0 / (a0 + b0)

    def probability(self) -> np.ndarray:
        return self._choice

    def plan(
        self, q: int, rng: np.random.Generator, uniform: np.ndarray | None = None
    ) -> np.ndarray:
        self._iterations[q] += 1
        h = self.h
        decisions = self.rate(q, self._decide(q, self.index(q, rng), self._work))
        best = decisions.best.copy()
        if len(h.deciding_automata):  # a deciding automaton's least-J algorithm: by its designs
            best[h.deciding_automata] = np.argmin(decisions.alternative_cost(), axis=1)
        choice = self._choice[q]
        choice[...] = 0.0
        np.put_along_axis(choice, best[:, None, :], 1.0, axis=1)
        production_cost = h.production_costs(decisions.task_cost, work=self._work)
        production_choice = self._production_probability[q]
        production_choice[...] = 0.0
        np.put_along_axis(
            production_choice, np.argmin(production_cost, axis=1)[:, None, :], 1.0, axis=1
        )
        tasks, self._planned = decisions.recommended()
        return tasks

    def rate(self, q: int, decisions: Decisions) -> Decisions:
        """The decisions the plan takes, from those of the algorithms' index reliabilities: by
        default each design rated with the product of its indexes."""
        return decisions

    def choose(
        self,
        q: int,
        position: int,
        automaton: np.ndarray,
        alive: np.ndarray,
        rng: np.random.Generator,
        uniform: np.ndarray | None = None,
    ) -> np.ndarray:
        return self._planned[position]

    def observe(self, seen: Observation) -> None:
        q, k, j, z, runs = seen.executed()
        self._successes[q, k, j, runs] += z
        self._failures[q, k, j, runs] += 1.0 - z

    def _toward_prior(self, q: int, gamma: float) -> None:
        """Move every posterior of set ``q`` a fraction ``1 - gamma`` back toward its prior: the
        outcomes' weight is multiplied by ``gamma`` (discounting)."""
        prior_s, prior_f = self._prior_successes[q], self._prior_failures[q]
        self._successes[q] = gamma * self._successes[q] + (1.0 - gamma) * prior_s
        self._failures[q] = gamma * self._failures[q] + (1.0 - gamma) * prior_f


@dataclass
class Thompson(PosteriorScheme):
    """Thompson sampling over the hierarchy: every iteration samples each reliability from its
    Beta posterior and takes the task and algorithms of least sampled J through the propagation
    (combinatorial Thompson sampling with probabilistically triggered arms)."""

    name: ClassVar[str] = "thompson"
    optimistic: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        self._require_flag("optimistic")

    def index(self, q: int, rng: np.random.Generator) -> np.ndarray:
        sample = np.zeros(self._successes.shape[1:])
        valid = self.h.valid
        weight, a, b, a0, b0 = (part[valid] for part in self.posterior_parts(q))
        if self._mixed:
            model = rng.random(weight.shape) < weight
            a, b = np.where(model, a, a0), np.where(model, b, b0)
        sample[valid] = rng.beta(a, b)
        if self.optimistic:
            sample[valid] = np.maximum(sample[valid], a / (a + b))
        return sample


@dataclass
class KLUCB(PosteriorScheme):
    """KL-UCB (optimistic): each algorithm is rated with the upper confidence reliability
    ``max{x : n KL(p, x) <= log h + c log log h}`` of its posterior mean ``p`` over ``n`` (prior
    and real) observations. ``plus = 1`` (default): KL-UCB+ of Garivier and Cappe, ``h = t / n``
    with ``t`` the iterations in the state set so far (less exploration of well-known
    algorithms); ``plus = 0``: KL-UCB, ``h = t``."""

    name: ClassVar[str] = "klucb"
    c: float = 0.0
    plus: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        self._require("c", 0.0 <= self.c <= 10.0, "in [0, 10]")
        self._require_flag("plus")

    def mean_count(self, q: int) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and number of (prior and real) observations of every algorithm
        ``[automaton, slot, run]``; with a robust prior, the mixture's."""
        if self._mixed:
            weight, a, b, a0, b0 = self.posterior_parts(q)
            count = weight * (a + b) + (1.0 - weight) * (a0 + b0)
            return weight * a / (a + b) + (1.0 - weight) * a0 / (a0 + b0), count
        shape = self._successes.shape[1:]
        count = np.add(self._successes[q], self._failures[q], out=self._work("count", shape))
        return np.divide(self._successes[q], count, out=self._work("mean", shape)), count

    def elapsed(self, q: int) -> float:
        """The iteration count ``t`` of the bound in set ``q``: the iterations so far."""
        return float(self._iterations[q])

    def confidence_level(self, q: int, count: np.ndarray) -> np.ndarray:
        """KL-UCB's ``log h + c log log h`` in set ``q`` for bounds over ``count`` observations."""
        t = max(self.elapsed(q), 2.0)
        level = self._work("level", count.shape)
        if self.plus:
            np.maximum(np.divide(t, count, out=level), 1.0, out=level)
        else:
            level.fill(t)
        np.log(level, out=level)
        if self.c:
            extra = np.log(np.maximum(level, 1.0, out=self._work("level.c", count.shape)))
            extra *= self.c
            level += extra
        return level

    def indexed(self) -> np.ndarray:
        """The algorithms ``[automaton, slot]`` that :meth:`index` rates (the others get 0)."""
        return self.h.valid

    def index(self, q: int, rng: np.random.Generator) -> np.ndarray:
        work = self._work
        A, S, runs = self._successes.shape[1:]
        rated = np.flatnonzero(self.indexed())
        mean, count = (
            np.take(part.reshape(A * S, runs), rated, axis=0, out=work(name, (len(rated), runs)))
            for part, name in zip(self.mean_count(q), ("index.mean", "index.count"), strict=True)
        )
        index = work("index", (A, S, runs))
        index.fill(0.0)
        index.reshape(A * S, runs)[rated] = kl_upper(
            mean, count, self.confidence_level(q, count), work=work
        )
        return index


@dataclass
class ESCB(KLUCB):
    """KL-UCB with a task-level confidence bound (ESCB-KL of Combes et al., 2015, for a product
    of reliabilities): each automaton takes the algorithm of best KL-UCB index, as in
    :class:`KLUCB`; each task is rated with the optimistic reliability of the design it would
    execute, ``max prod x_i`` over its distinct (automaton, algorithm) factors subject to one
    shared budget ``sum_i n_i KL(p_i, x_i) <= log h`` (``h = t / min_i n_i`` with ``plus = 1``),
    instead of the product of one bound per factor: the uncertain primitives of a task share one
    confidence budget instead of taking one each."""

    name: ClassVar[str] = "escb"

    def _allocate(self, prior: Prior | None) -> None:
        super()._allocate(prior)
        h = self.h
        self._choices = h.valid & (h.sizes > 1)[:, None]
        rows = len(h.row_task)
        self._multiplier = np.zeros((self.sets, rows, self.runs))
        # One factor per distinct automaton of a design row (at its first occurrence), weighted
        # by how often it occurs there: a row's automata do not depend on the run.
        automata = h.row_automaton
        self._factor = automata >= 0
        self._weight = self._factor.astype(float)
        for later in range(1, h.length):
            repeat = self._factor[:, :later] & (automata[:, :later] == automata[:, later, None])
            self._weight[:, :later] += repeat
            self._factor[:, later] &= ~repeat.any(axis=1)
        self._weight *= self._factor

    def indexed(self) -> np.ndarray:
        """Only where an automaton has a choice to make: the designs are rated by :meth:`rate`,
        not by the indexes."""
        return self._choices

    def rate(self, q: int, decisions: Decisions) -> Decisions:
        h = self.h
        slot = np.maximum(decisions.row_slots(), 0)  # [row, position, run]
        k = np.maximum(h.row_automaton, 0)[:, :, None]
        runs = np.arange(self.runs)[None, None, :]
        mean, count = self.mean_count(q)
        factor = self._factor[:, :, None]
        n = np.where(factor, count[k, slot, runs], 0.0)
        least = np.where(factor, n, np.inf).min(axis=1)
        level = self.confidence_level(q, np.where(np.isfinite(least), least, 1.0))
        weight = np.broadcast_to(self._weight[:, None, :], (*least.shape, h.length))
        log_r, self._multiplier[q] = escb_upper(
            np.moveaxis(mean[k, slot, runs], 1, -1),
            np.moveaxis(n, 1, -1),
            level,
            self._multiplier[q],
            weight,
        )
        cost = (self._weight[:, :, None] * h.weighted_cost[k, slot]).sum(axis=1)
        return Decisions(h, decisions.values, decisions.best, 1.0 - np.exp(log_r) + cost)


@dataclass
class DiscountedThompson(Thompson):
    """Discounted Thompson sampling: before each iteration every posterior of the state set moves
    a fraction ``1 - discount`` back toward its prior, so that old outcomes fade (an effective
    memory of about ``1 / (1 - discount)`` iterations) and a change the machine is not told of is
    tracked."""

    name: ClassVar[str] = "discounted-thompson"
    discount: float = 0.99
    per_arm: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        self._require("discount", 0.0 < self.discount <= 1.0, "in (0, 1]")
        self._require_flag("per_arm")

    def plan(
        self, q: int, rng: np.random.Generator, uniform: np.ndarray | None = None
    ) -> np.ndarray:
        if not self.per_arm:
            self._toward_prior(q, self.discount)
        return super().plan(q, rng)

    def observe(self, seen: Observation) -> None:
        if self.per_arm:
            q, k, j, _, runs = seen.executed()
            index = (q, k, j, runs)
            gamma = self.discount
            prior_s = np.broadcast_to(self._prior_successes, self._successes.shape)[index]
            prior_f = np.broadcast_to(self._prior_failures, self._failures.shape)[index]
            self._successes[index] = gamma * self._successes[index] + (1.0 - gamma) * prior_s
            self._failures[index] = gamma * self._failures[index] + (1.0 - gamma) * prior_f
        super().observe(seen)


@dataclass
class DiscountedKLUCB(KLUCB):
    """Discounted KL-UCB (D-klUCB, Garivier and Moulines, 2011): before each iteration every
    posterior of the state set moves a fraction ``1 - discount`` back toward its prior and the
    iteration count ``t`` is discounted alike, so that old outcomes fade and the confidence bounds
    of algorithms the policy stopped executing widen again."""

    name: ClassVar[str] = "discounted-klucb"
    discount: float = 0.99

    def __post_init__(self) -> None:
        super().__post_init__()
        self._require("discount", 0.0 < self.discount <= 1.0, "in (0, 1]")

    def plan(
        self, q: int, rng: np.random.Generator, uniform: np.ndarray | None = None
    ) -> np.ndarray:
        self._toward_prior(q, self.discount)
        self._iterations[q] *= self.discount
        return super().plan(q, rng)


@dataclass
class SlidingKLUCB(KLUCB):
    """Sliding-window KL-UCB (SW-klUCB, Garivier and Moulines, 2011): the posteriors hold the
    prior and the outcomes of the state set's last ``window`` iterations only, and the iteration
    count ``t`` of the bound is at most ``window``. An outcome leaves the statistics entirely once
    it is ``window`` iterations old, so ``window`` iterations after a change the machine is not
    told of, every estimate is of the new state alone (discounting keeps a fading share of the old
    one for ever). Memory: one 32-bit integer per (iteration of the window, position, run)."""

    name: ClassVar[str] = "sliding-klucb"
    window: int = 300

    def __post_init__(self) -> None:
        super().__post_init__()
        self._require("window", 1 <= self.window <= 1_000_000, "in [1, 1000000]")

    def _allocate(self, prior: Prior | None) -> None:
        super()._allocate(prior)
        # Every outcome in the window: 2 * (automaton * slots + slot) + success, -1 for none.
        entries = 2 * self.h.valid.size
        dtype = np.int32 if entries < np.iinfo(np.int32).max else np.int64
        self._kept = np.full((self.sets, self.window, self.h.length, self.runs), -1, dtype)
        self._position = np.zeros(self.sets, dtype=int)

    def plan(
        self, q: int, rng: np.random.Generator, uniform: np.ndarray | None = None
    ) -> np.ndarray:
        row = self._kept[q, int(self._iterations[q]) % self.window]
        slots = self.h.valid.shape[1]
        for kept in row:  # the outcomes of iteration t - window, one position at a time
            runs = np.flatnonzero(kept >= 0)
            if runs.size == 0:
                break
            entry, success = np.divmod(kept[runs], 2)
            automaton, slot = np.divmod(entry, slots)
            self._successes[q, automaton, slot, runs] -= success
            self._failures[q, automaton, slot, runs] -= 1 - success
        row[...] = -1
        self._position[q] = 0
        return super().plan(q, rng)

    def observe(self, seen: Observation) -> None:
        q, k, j, z, runs = seen.executed()
        row = (int(self._iterations[q]) - 1) % self.window
        entry = 2 * (k * self.h.valid.shape[1] + j) + z.astype(self._kept.dtype)
        self._kept[q, row, self._position[q], runs] = entry
        self._position[q] += 1
        super().observe(seen)

    def elapsed(self, q: int) -> float:
        """The iterations of set ``q`` the window holds."""
        return float(min(self._iterations[q], self.window))


@dataclass
class ChangeDetectionThompson(Thompson):
    """Thompson sampling with change detection: each algorithm's outcomes since its last restart
    feed a two-sided Bernoulli CUSUM around the mean of its first ``warmup`` outcomes, with drift
    ``drift``; when either side exceeds ``threshold`` the algorithm's posterior restarts from its
    prior (a local restart, as in CUSUM-UCB)."""

    name: ClassVar[str] = "cd-thompson"
    warmup: int = 20
    drift: float = 0.05
    threshold: float = 4.0

    def __post_init__(self) -> None:
        super().__post_init__()
        self._require("warmup", self.warmup >= 1, ">= 1")
        self._require("drift", 0.0 <= self.drift < 1.0, "in [0, 1)")
        self._require("threshold", self.threshold > 0.0, "> 0")

    def _allocate(self, prior: Prior | None) -> None:
        super()._allocate(prior)
        shape = self._successes.shape
        self._seen = np.zeros(shape)
        self._reference = np.zeros(shape)
        self._upper = np.zeros(shape)
        self._lower = np.zeros(shape)
        self.restarts = np.zeros(shape)
        """How many times each algorithm's posterior restarted."""

    def observe(self, seen: Observation) -> None:
        super().observe(seen)
        q, k, j, z, runs = seen.executed()
        shape = self._seen.shape
        flat = np.ravel_multi_index((q, k, j, runs), shape)
        seen_all, reference_all = self._seen.reshape(-1), self._reference.reshape(-1)
        upper_all, lower_all = self._upper.reshape(-1), self._lower.reshape(-1)
        seen = seen_all[flat] + 1.0
        warming = seen <= self.warmup
        reference = reference_all[flat]
        reference = np.where(warming, reference + (z - reference) / seen, reference)
        upper = np.where(
            warming, 0.0, np.maximum(0.0, upper_all[flat] + z - reference - self.drift)
        )
        lower = np.where(
            warming, 0.0, np.maximum(0.0, lower_all[flat] + reference - z - self.drift)
        )
        alarm = (upper > self.threshold) | (lower > self.threshold)
        upper_all[flat] = np.where(alarm, 0.0, upper)
        lower_all[flat] = np.where(alarm, 0.0, lower)
        seen_all[flat] = np.where(alarm, 0.0, seen)
        reference_all[flat] = np.where(alarm, 0.0, reference)
        if alarm.any():
            fired = flat[alarm]
            successes, failures = self._successes.reshape(-1), self._failures.reshape(-1)
            successes[fired] = np.broadcast_to(self._prior_successes, shape).reshape(-1)[fired]
            failures[fired] = np.broadcast_to(self._prior_failures, shape).reshape(-1)[fired]
            self.restarts.reshape(-1)[fired] += 1.0


SCHEMES: dict[str, type[Scheme]] = {
    cls.name: cls
    for cls in (
        Fu,
        Pursuit,
        Thompson,
        KLUCB,
        ESCB,
        DiscountedThompson,
        DiscountedKLUCB,
        SlidingKLUCB,
        ChangeDetectionThompson,
    )
}
"""Every scheme, by the name ``--scheme`` selects it by."""


def _parameter_value(scheme: str, key: str, kind: type, text: str) -> bool | int | float:
    """``text`` read as the parameter's declared type: a flag (``bool``: 0, 1, true or false), a
    whole number (``int``) or a finite number (``float``)."""
    if kind is bool:
        flags = {"0": False, "1": True, "false": False, "true": True}
        if text.lower() not in flags:
            raise ValueError(f"scheme {scheme!r}: parameter {key} is a flag: 0 or 1, got {text!r}")
        return flags[text.lower()]
    try:
        value = int(text) if kind is int else float(text)
    except ValueError:
        what = "a whole number" if kind is int else "a number"
        raise ValueError(
            f"scheme {scheme!r}: parameter {key} must be {what}, got {text!r}"
        ) from None
    if isinstance(value, float) and not np.isfinite(value):
        raise ValueError(f"scheme {scheme!r}: parameter {key} must be finite, got {text!r}")
    return value


def parse_scheme(spec: str) -> Scheme:
    """A scheme from ``NAME[:PARAM=VALUE,...]``, e.g. ``thompson``, ``pursuit:gain=0.1``.

    Raises :class:`ValueError` naming the unknown scheme or parameter, or the bad value.
    """
    name, _, rest = spec.strip().partition(":")
    if name not in SCHEMES:
        raise ValueError(f"unknown scheme {name!r}: choose one of {', '.join(SCHEMES)}")
    cls = SCHEMES[name]
    known = {f.name: f for f in fields(cls)}  # type: ignore[arg-type]
    types = typing.get_type_hints(cls)
    values: dict[str, object] = {}
    for item in filter(None, (part.strip() for part in rest.split(","))):
        key, equals, text = item.partition("=")
        key = key.strip()
        if key not in known:
            listed = ", ".join(known) or "none"
            raise ValueError(
                f"scheme {name!r}: unknown parameter {key!r} (parameters: {listed}); write "
                f"{name}:PARAM=VALUE"
            )
        if key in values:
            raise ValueError(f"scheme {name!r}: parameter {key} is given twice; give it once")
        if not equals:
            raise ValueError(
                f"scheme {name!r}: parameter {key} has no value; write {name}:{key}=VALUE"
            )
        values[key] = _parameter_value(name, key, types[key], text.strip())
    return cls(**values)  # type: ignore[call-arg]

"""The compiled iteration (im_drake.accelerated): on the same draws the numba kernel gives the numpy
iteration's machines, on the shipped and on random machines; without numba the numpy iteration runs,
with the same numbers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from im_drake.design import conditional_reliabilities
from im_drake.experiment import ExperimentSettings, run_experiment
from im_drake.learner import Learner
from im_drake.machine import Machine
from im_drake.machine_file import load_machine
from im_drake.schemes import parse_scheme
from tests.strategies import context_machines, machines

MACHINE = load_machine()


def learned_pair(
    machine: Machine, runs: int, iterations: int, scheme: str, **options
) -> tuple[Learner, Learner, list, list]:
    """The same learner compiled and not, stepped on the same generator seeds (the experiments'
    draws), states alternating; their tasks and slots per iteration."""
    compiled = Learner(machine, runs, scheme=parse_scheme(scheme), **options)
    plain = Learner(machine, runs, scheme=parse_scheme(scheme), compiled=False, **options)
    states = len(machine.states)
    truth = np.stack(
        [compiled.hierarchy.truth(conditional_reliabilities(machine, s)) for s in range(states)]
    )
    records = []
    for learner in (compiled, plain):
        rng = np.random.default_rng(7)
        steps = []
        for t in range(iterations):
            state = (t * states) // iterations
            steps.append(learner.step_table(state, truth[state], rng))
        records.append(steps)
    return compiled, plain, records[0], records[1]


def assert_same_machines(compiled: Learner, plain: Learner, first: list, second: list) -> None:
    assert compiled._kernel is not None and plain._kernel is None
    for (tasks_a, slots_a), (tasks_b, slots_b) in zip(first, second, strict=True):
        np.testing.assert_array_equal(tasks_a, tasks_b)
        np.testing.assert_array_equal(slots_a, slots_b)
    np.testing.assert_array_equal(compiled.observations, plain.observations)
    a, b = compiled.scheme, plain.scheme
    np.testing.assert_array_equal(a._updates, b._updates)
    np.testing.assert_array_equal(a._conflict_updates, b._conflict_updates)
    for x, y in zip(compiled.state_arrays(), plain.state_arrays(), strict=True):
        np.testing.assert_array_equal(x, y)  # the same expressions in the same order


@pytest.mark.parametrize(
    ("scheme", "observed", "propagation", "keying", "forgetting"),
    [
        ("fu", False, "best", "event", 0.95),
        ("fu", True, "best", "event", 1.0),
        ("fu", True, "expected", "event", 0.9),
        ("fu", False, "best", "task", 1.0),
        ("fu", True, "expected", "task", 0.95),
        ("pursuit:gain=0.1", False, "best", "event", 0.9),
    ],
)
def test_compiled_iteration_is_the_numpy_iteration(
    scheme: str, observed: bool, propagation: str, keying: str, forgetting: float
) -> None:
    """The numba kernel and the numpy iteration, on the same draws, give the same machines."""
    pytest.importorskip("numba")
    assert_same_machines(
        *learned_pair(
            MACHINE,
            40,
            300,
            scheme,
            observed=observed,
            propagation=propagation,
            keying=keying,
            forgetting=forgetting,
        )
    )


def test_without_numba_the_numpy_iteration_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    """im_drake needs only numpy: with numba absent the learner runs its numpy iteration, and the
    experiment's numbers are the same."""
    import im_drake.accelerated

    settings = ExperimentSettings(runs=5, iterations=50, seed=3)
    with_numba = run_experiment(MACHINE, settings).mean
    monkeypatch.setattr(im_drake.accelerated, "numba", None)
    assert settings.make_learner(MACHINE, 5)._kernel is None
    np.testing.assert_array_equal(run_experiment(MACHINE, settings).mean, with_numba)


@settings(
    max_examples=15, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(
    machine=machines() | context_machines(),
    observed=st.booleans(),
    propagation=st.sampled_from(["best", "expected"]),
    keying=st.sampled_from(["event", "task", "context"]),
    scheme=st.sampled_from(["fu", "pursuit"]),
)
def test_compiled_iteration_is_the_numpy_iteration_on_random_machines(
    machine, observed: bool, propagation: str, keying: str, scheme: str
) -> None:
    """Any grammar and event layout (repeated events, one-algorithm events, one state, any rho,
    contexts that change only the truth, and contexts whose source decides a later automaton)."""
    pytest.importorskip("numba")
    assert_same_machines(
        *learned_pair(
            machine,
            6,
            40,
            scheme,
            observed=observed,
            propagation=propagation,
            keying=keying,
            forgetting=0.9,
        )
    )

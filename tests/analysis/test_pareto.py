"""The reliability-cost Pareto front (analysis.pareto) against the enumerated designs."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from matplotlib.figure import Figure

from analysis.model_checking import (
    pareto_front,
    plot_pareto_front,
)
from im_drake.design import (
    enumerate_designs,
)
from im_drake.machine import Machine
from im_drake.machine_file import load_machine
from systems.grab_strut.primitive_specs import LIGHTS_OFF, LIGHTS_ON
from tests.analysis.learned_machines import (
    assert_front_consistent,
)
from tests.strategies import context_machines

pytestmark = pytest.mark.drake

RANDOM = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ---------------------------------------------------------------------------------------------
# Pareto front


@pytest.mark.parametrize("state", [LIGHTS_ON, LIGHTS_OFF])
@pytest.mark.parametrize("name", ["grab-strut", "grab-strut-drake-table"])
def test_pareto_front_matches_enumeration(name: str, state: int) -> None:
    assert_front_consistent(load_machine(name), state)


def test_pareto_front_of_lights_on(grab_strut: Machine, drake_table: Machine) -> None:
    front = pareto_front(grab_strut, LIGHTS_ON)
    assert front.cost.tolist() == pytest.approx([0.3, 0.7, 0.9])
    assert front.reliability.tolist() == pytest.approx(
        [0.4 * 0.95**2 * 0.65, 0.85 * 0.95**3, 0.95**4]
    )
    assert front.max_reliability(0.1) == -math.inf
    # With contexts: the prior's best grasp, then stereo's (each in its own context).
    drake = pareto_front(drake_table, LIGHTS_ON)
    assert drake.cost.tolist() == pytest.approx([0.3, 0.4, 0.7, 0.9])
    assert drake.reliability.tolist() == pytest.approx([0.11, 0.57, 0.83 * 0.94, 0.93 * 0.94])


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(machine=context_machines(), data=st.data())
def test_pareto_front_on_random_machines_with_contexts(
    machine: Machine, data: st.DataObject
) -> None:
    assert_front_consistent(machine, data.draw(st.integers(0, len(machine.states) - 1)))


def test_plot_marks_the_optimal_design(grab_strut: Machine) -> None:
    designs = enumerate_designs(grab_strut, LIGHTS_ON)
    ax = Figure().add_subplot()
    returned = plot_pareto_front(pareto_front(grab_strut, LIGHTS_ON), designs, grab_strut.rho, ax)
    assert returned is ax
    assert [t.get_text() for t in ax.texts] == ["e3(M0) e4 e1(PI) e2(MSD4) e4 e1(PI)"]
    assert any("J = 0.971" in t.get_text() for t in ax.get_legend().get_texts())

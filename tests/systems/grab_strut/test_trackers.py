"""The typed registries of Grab-Strut's algorithms (systems.grab_strut.trackers,
systems.grab_strut.stereo): e1's trackers (TRACKERS) and e3's stereo algorithms (STEREO_ALGORITHMS)
are where the station, the primitives' specs and the analysis read them, so a new one is one line
there."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from analysis.grab_strut import arm_reliability
from systems.grab_strut.controllers import JointPD, JointPDGains
from systems.grab_strut.primitive_specs import PRIMITIVES
from systems.grab_strut.puma560 import ArmDynamicsSample
from systems.grab_strut.scenario import GrabStrutScenario
from systems.grab_strut.scene import StrutPose
from systems.grab_strut.station import Episode, build_station
from systems.grab_strut.stereo import STEREO_ALGORITHMS, StereoParams
from systems.grab_strut.trackers import TRACKERS, LinearLaw, Tracker, tracker

pytestmark = pytest.mark.drake

STIFF = JointPDGains(kp=tuple(2.0 * k for k in JointPDGains().kp), kd=JointPDGains().kd)
"""A PD twice as stiff: a new tracker built from the existing LeafSystem."""
STIFF_PD = Tracker(
    "PD2",
    lambda parameters: JointPD(STIFF),
    lambda parameters: LinearLaw(np.array(STIFF.kp[:6]), np.array(STIFF.kd[:6])),
)


def test_the_machine_s_e1_and_e3_algorithms_are_the_registries() -> None:
    assert PRIMITIVES["e1"] == tuple(TRACKERS) == ("PD", "PI")
    assert PRIMITIVES["e3"] == tuple(STEREO_ALGORITHMS) == ("M0", "M1")
    with pytest.raises(ValueError, match="unknown tracker 'PID'; expected one of PD, PI"):
        tracker("PID")


def test_each_tracker_s_law_is_its_gains() -> None:
    parameters = GrabStrutScenario().station
    pd, pi = TRACKERS["PD"].law(parameters), TRACKERS["PI"].law(parameters)
    np.testing.assert_array_equal(pd.kp, parameters.pd_gains.kp[:6])
    np.testing.assert_array_equal(pi.ki, parameters.pi_gains.ki[:6])
    assert pd.ki is None
    scenario = GrabStrutScenario()
    assert arm_reliability.settles_statically(scenario, "PD")
    assert not arm_reliability.settles_statically(scenario, "PI")


def test_a_new_tracker_is_one_registry_entry_for_the_station_and_the_model(monkeypatch) -> None:
    trackers = {**TRACKERS, STIFF_PD.name: STIFF_PD}
    station = build_station(trackers=trackers)
    state = station.start_episode(
        Episode(StrutPose(0.55, -0.15, 0.315, np.pi / 2), ArmDynamicsSample(), 5000.0)
    )
    goal = station.palm_pose(state)
    goal[2, 3] -= 0.02
    plan = station.plan_move(state, goal)
    soft, stiff = (station.move(state, plan, name).position_error for name in ("PD", "PD2"))
    # A static gravity error, inversely proportional to the stiffness (to first order).
    assert stiff == pytest.approx(soft / 2.0, rel=0.1)
    monkeypatch.setattr("systems.grab_strut.trackers.TRACKERS", trackers)
    kp, _, ki = arm_reliability._gains(GrabStrutScenario(), "PD2")
    np.testing.assert_array_equal(kp, STIFF.kp[:6])
    assert ki is None


def test_a_stereo_algorithm_averages_the_frames_of_its_field() -> None:
    params = StereoParams(frames_m0=4, frames_m1=9)
    assert [params.frames(name) for name in STEREO_ALGORITHMS] == [4, 9]
    assert params.cost("M1") == pytest.approx(9 * params.cost_per_frame)
    with pytest.raises(ValueError, match="unknown stereo algorithm 'M2'; expected one of"):
        params.frames("M2")
    for field in STEREO_ALGORITHMS.values():
        with pytest.raises(ValueError, match=field):
            dataclasses.replace(params, **{field: 0})

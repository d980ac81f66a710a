"""The Grab-Strut scenario (systems.grab_strut.scenario): the stereo rig derived from the scene and
the placement (above the placement area's centre, the strut's size, the middle yaw), derived again
when a scenario file moves the scene, kept as a file's [stereo] gives it."""

from __future__ import annotations

from dataclasses import replace

import pytest

from systems.grab_strut.scenario import (
    GrabStrutScenario,
    scenario_from_overrides,
    stereo_params_for,
)
from systems.grab_strut.scene import (
    SceneParameters,
    StrutParameters,
    StrutPlacement,
    TableParameters,
)
from systems.scenario_files import ScenarioError

pytestmark = pytest.mark.drake

SCENE = SceneParameters(
    table=TableParameters(top_center=(0.5, -0.2), top_height=0.25),
    strut=StrutParameters(radius=0.02, length=0.4),
)
PLACEMENT = StrutPlacement(x_range=(-0.04, 0.08), y_range=(-0.1, 0.2), yaw_range=(0.2, 1.0))
"""A scene and a placement whose ranges are not symmetric, so that their middles show."""


def test_the_rig_looks_down_at_the_middle_of_the_placement_area() -> None:
    stereo = stereo_params_for(SCENE, PLACEMENT, baseline_m=0.25)
    assert stereo.nominal_strut_center_W == pytest.approx((0.52, -0.15, 0.27))
    assert stereo.nominal_strut_yaw_rad == pytest.approx(0.6)
    assert (stereo.strut_radius_m, stereo.strut_length_m) == (0.02, 0.4)
    assert stereo.baseline_m == 0.25  # an override passes through


def test_the_default_scenario_derives_its_rig_from_its_scene() -> None:
    scenario = GrabStrutScenario()
    assert scenario.stereo == stereo_params_for(
        scenario.station.scene, scenario.randomness.placement
    )
    given = stereo_params_for(SCENE, PLACEMENT)
    assert GrabStrutScenario(stereo=given).stereo is given


def test_a_scenario_file_moving_the_table_moves_the_rig_unless_it_gives_the_rig() -> None:
    moved = scenario_from_overrides({"station": {"scene": {"table": {"top_height": 0.4}}}}, "f")
    assert moved.station.scene.table.top_height == 0.4
    radius = moved.station.scene.strut.radius
    assert moved.stereo.nominal_strut_center_W[2] == pytest.approx(0.4 + radius)
    given = scenario_from_overrides(
        {"station": {"scene": {"table": {"top_height": 0.4}}}, "stereo": {"baseline_m": 0.2}}, "f"
    )
    default = GrabStrutScenario().stereo
    assert given.stereo == replace(default, baseline_m=0.2)  # the file's rig, not re-derived


def test_a_scene_whose_derived_rig_is_impossible_is_refused_naming_the_file() -> None:
    with pytest.raises(ScenarioError) as raised:
        scenario_from_overrides({"station": {"scene": {"strut": {"radius": -0.01}}}}, "s.toml")
    assert str(raised.value) == (
        "s.toml: the stereo rig of this scene: StereoParams.strut_radius_m must be positive, got "
        "-0.01"
    )

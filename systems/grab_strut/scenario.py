"""The Grab-Strut scenario: every spec and every random distribution of the Drake case study.

One :class:`GrabStrutScenario` holds what the primitives (``systems``) simulate and what the
model-based analysis (``analysis``) predicts from, so that the two always use the same numbers:

========================  =====================================================================
spec / distribution       default (where it lives)
========================  =====================================================================
eps1 (e1)                 palm position error < 0.019 m at the end of the motion window
                          (``move.eps1``; window = plan duration + 0.5 s)
eps2 (e2, e5)             |mean contact force - 10 N| < 0.6 N over the last 0.5 s of a 2.3 s
                          grasp window: 1.0 s approach + 1.3 s hold (``grasp.eps2``,
                          ``grasp.desired_force``, ``grasp.approach_time``, ``grasp.hold_time``)
e2 admittances            MSD1..MSD4: M = 1 kg, B = 150 N·s/m, K = 250, 1200, 2200, 5000 N/m
                          (``systems.grab_strut.controllers.MSD_ADMITTANCES``)
eps3 (e3)                 strut centre error within +-2 / +-2 / +-5 mm (x, y, z) and yaw error
                          within 17.5 mrad (``stereo.eps3_*``)
e4                        the straight line is planned: IK finds every sample within the joint
                          limits (``station.planner``)
strut pose                centre uniform in +-0.08 m x +-0.12 m around the table-top centre, yaw
                          uniform in pi/2 +- 0.5 rad (``randomness.placement``)
prior pose error          Gaussian, 5 mm per horizontal axis, 0.05 rad yaw (``prior``)
pixel noise               Gaussian, 0.71 px (lights on), 1.01 px (lights off) (``stereo``)
manipulator fluctuation   factors uniform per episode: link masses 1 +- 0.10, gripper mass
                          1 +- 0.10 (the wrist sensor's tare stays nominal: a force bias uniform
                          in +-0.94 N), joint viscous friction 1 +- 0.30
                          (``randomness.manipulator``)
contact stiffness         uniform in [4750, 5250] N/m; the grasp preloads against 5000 N/m
                          (``station.contact``)
========================  =====================================================================

The e0 pseudo-event "use-prior-pose" has no spec of its own: it hands the prior to the grasp,
which then succeeds or fails from the error that the prior really leaves.

What decides a grasp (measured; see ``systems.grab_strut.station.GraspParameters``). With k the
episode's pad stiffness, e the estimate's horizontal error across the strut's axis, h = r + R -
F_des/5000 the planned height of the pad centre over the axis (r + R = 20 mm) and d = sqrt(e² + h²),
the position grasp's steady-state error is P = k (r + R - d) h / d - F_des: the pad-stiffness error
(uniform in +-0.5 N) plus the crest loss (about -k e² / (2 (r + R)), -3 N at e = 5 mm). The
admittance MSDi settles at (K P - k b) / (K + k), b the wrist-sensor bias of the gripper mass:
the soft ones are hurt by b, the stiff ones by the crest. e5's PI has no force loop: at the end of
the window its integral has not yet removed the arm's deflection under the contact load and its
force is 0.5 +- 0.24 N short of P (MSD4 inherits about 0.1 N of that deficit; MSD1..MSD3 have
settled). After stereo (M0/M1, e of 0.2-0.4 mm) the crest loss is negligible and the order is
MSD4 > MSD3 > MSD2 > MSD1 > e5; after the prior (e of 5 mm) it is MSD1 > ... > MSD4 > e5; an
estimate more than about 8.5 mm off lets MSD1 slide off the strut's flank (no force at all).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from systems.grab_strut.scene import PriorPoseError, SceneParameters, StrutPlacement
from systems.grab_strut.station_parameters import (
    EpisodeRandomness,
    GraspParameters,
    MoveParameters,
    StationParameters,
)
from systems.grab_strut.stereo import StereoParams
from systems.scenario_files import ScenarioError, overridden, read_overrides


def stereo_params_for(
    scene: SceneParameters, placement: StrutPlacement, **overrides: object
) -> StereoParams:
    """Stereo parameters whose rig looks down at this scene's strut: cameras above the centre of
    the placement area, the strut's size, the middle of the yaw range as the nominal yaw."""
    cx, cy = scene.table.top_center
    x_mid = cx + sum(placement.x_range) / 2
    y_mid = cy + sum(placement.y_range) / 2
    return StereoParams(
        nominal_strut_center_W=(x_mid, y_mid, scene.table.top_height + scene.strut.radius),
        nominal_strut_yaw_rad=sum(placement.yaw_range) / 2,
        strut_radius_m=scene.strut.radius,
        strut_length_m=scene.strut.length,
        **overrides,
    )


@dataclass(frozen=True)
class GrabStrutScenario:
    """The Drake Grab-Strut case study's parameters (see the module docstring for the values)."""

    station: StationParameters = field(default_factory=StationParameters)
    randomness: EpisodeRandomness = field(default_factory=EpisodeRandomness)
    prior: PriorPoseError = field(default_factory=PriorPoseError)
    stereo: StereoParams | None = None
    move: MoveParameters = field(default_factory=MoveParameters)
    grasp: GraspParameters = field(default_factory=GraspParameters)
    pregrasp_height: float = 0.05
    """Height (m) of the pre-grasp palm pose above the grasp pose, along the approach axis."""
    lift_height: float = 0.10
    """Height (m) the palm rises after the grasp."""

    def __post_init__(self) -> None:
        if self.stereo is None:
            stereo = stereo_params_for(self.station.scene, self.randomness.placement)
            object.__setattr__(self, "stereo", stereo)


def load_scenario(path: str | Path) -> GrabStrutScenario:
    """The default scenario with the overrides of the TOML file ``path``.

    The file's tables and keys are the fields of :class:`GrabStrutScenario`, nested as the
    dataclasses are, e.g. ``[station.contact]`` ``stiffness_range = [4000.0, 6000.0]`` or
    ``[grasp]`` ``eps2 = 1.0``. A number replaces a number (finite; a whole number where the
    field is one), a list a tuple of the same length. The stereo rig is derived from the scene
    and the placement unless ``[stereo]`` is given. Raises :class:`ScenarioError`.
    """
    return scenario_from_overrides(read_overrides(path), str(path))


def scenario_from_overrides(overrides: Mapping[str, Any], source: str) -> GrabStrutScenario:
    """The default scenario with ``overrides`` (nested mappings of field names; see
    :func:`load_scenario`); ``source`` names the file in errors."""
    scenario = overridden(GrabStrutScenario(), overrides, source)
    if "stereo" not in overrides:  # re-derived from the new scene and placement
        try:
            scenario = dataclasses.replace(scenario, stereo=None)
        except ValueError as error:
            raise ScenarioError(f"{source}: the stereo rig of this scene: {error}") from None
    return scenario

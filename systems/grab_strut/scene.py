"""The Grab-Strut scene: a table in front of the PUMA 560 and a strut lying on it.

World frame W: z up, origin on the floor at the arm's base. The strut is a solid cylinder with its
own frame S at its centre and z_S along its axis; it lies on the table top, so its axis is
horizontal and its centre is one radius above the top. It is held by a fixture: its body is a
free body of the plant with gravity disabled and no force applied to it, so it stays exactly where
the episode puts it (the pad contact of ``systems.grab_strut.contact`` acts on the gripper only).
Once grasped, the strut is carried as the tool's payload (its inertia added to the tool body's); its
own body stays drawn in the fixture.

Poses are sampled from a seeded ``numpy.random.Generator`` passed in; nothing here uses global
random state.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RigidBody

from systems.grab_strut.puma560 import ArmHandles, GripperParameters, Puma560Parameters, add_puma560


@dataclass(frozen=True)
class TableParameters:
    """A box table: centre of its top face (x, y) and height (m, world), and its size (m)."""

    top_center: tuple[float, float] = (0.55, -0.15)
    top_height: float = 0.30
    size: tuple[float, float, float] = (0.5, 0.8, 0.04)


@dataclass(frozen=True)
class StrutParameters:
    """The strut: a solid cylinder of ``radius`` and ``length`` (m) and ``mass`` (kg)."""

    radius: float = 0.015
    length: float = 0.30
    mass: float = 0.4


@dataclass(frozen=True)
class StrutPose:
    """Where a strut lies: its centre (m, world) and the yaw (rad) of its axis about z_W.

    The axis direction is (cos yaw, sin yaw, 0); yaw and yaw + pi describe the same strut.
    """

    x: float
    y: float
    z: float
    yaw: float

    def transform(self) -> RigidTransform:
        """X_WS: the strut frame (z_S along the axis) in the world."""
        rotation = RotationMatrix.MakeZRotation(self.yaw) @ RotationMatrix.MakeYRotation(np.pi / 2)
        return RigidTransform(rotation, np.array([self.x, self.y, self.z]))


@dataclass(frozen=True)
class StrutPlacement:
    """Where a strut is placed: centre offsets from the table-top centre (m) and yaw (rad).

    The centre is uniform in the rectangle ``x_range`` × ``y_range`` around the table-top centre
    and the yaw uniform in ``yaw_range``; the strut lies on the top (z = top + radius).
    """

    x_range: tuple[float, float] = (-0.08, 0.08)
    y_range: tuple[float, float] = (-0.12, 0.12)
    yaw_range: tuple[float, float] = (np.pi / 2 - 0.5, np.pi / 2 + 0.5)


@dataclass(frozen=True)
class PriorPoseError:
    """Standard deviations of the a-priori strut pose error: horizontal position (m, each of x and
    y) and yaw (rad), Gaussian and independent. The height needs no prior: the strut lies on the
    table, whose height is known."""

    sigma_xy: float = 0.005
    sigma_yaw: float = 0.05


@dataclass(frozen=True)
class SceneParameters:
    """Everything the plant is built from."""

    arm: Puma560Parameters = field(default_factory=Puma560Parameters)
    gripper: GripperParameters = field(default_factory=GripperParameters)
    table: TableParameters = field(default_factory=TableParameters)
    strut: StrutParameters = field(default_factory=StrutParameters)


def sample_strut_pose(
    rng: np.random.Generator, scene: SceneParameters, placement: StrutPlacement
) -> StrutPose:
    """A true strut pose, uniform in ``placement``, lying on the table of ``scene``."""
    cx, cy = scene.table.top_center
    return StrutPose(
        x=float(cx + rng.uniform(*placement.x_range)),
        y=float(cy + rng.uniform(*placement.y_range)),
        z=scene.table.top_height + scene.strut.radius,
        yaw=float(rng.uniform(*placement.yaw_range)),
    )


def sample_prior_pose(
    rng: np.random.Generator, true_pose: StrutPose, error: PriorPoseError
) -> StrutPose:
    """The a-priori pose estimate: the true pose plus a Gaussian error drawn from ``error``."""
    dx, dy = rng.normal(0.0, error.sigma_xy, size=2)
    return StrutPose(
        x=true_pose.x + float(dx),
        y=true_pose.y + float(dy),
        z=true_pose.z,
        yaw=true_pose.yaw + float(rng.normal(0.0, error.sigma_yaw)),
    )


def _table_sdf(table: TableParameters) -> str:
    """Model ``table``: link ``table_top`` whose frame is at the centre of the top face."""
    lx, ly, lz = table.size
    return (
        '<?xml version="1.0"?><sdf version="1.9">'
        '<model name="table"><link name="table_top">'
        f'<visual name="top"><pose>0 0 {-lz / 2:.17g} 0 0 0</pose><geometry><box><size>'
        f"{lx:.17g} {ly:.17g} {lz:.17g}</size></box></geometry>"
        "<material><diffuse>0.55 0.4 0.25 1</diffuse></material></visual></link></model></sdf>"
    )


def _strut_sdf(strut: StrutParameters) -> str:
    """Model ``strut``: a solid cylinder with its frame at the centre, z along the axis."""
    inertia_axis = strut.mass * (3 * strut.radius**2 + strut.length**2) / 12.0
    inertia_roll = strut.mass * strut.radius**2 / 2.0
    return (
        '<?xml version="1.0"?><sdf version="1.9">'
        '<model name="strut"><link name="strut"><inertial><mass>'
        f"{strut.mass:.17g}</mass><inertia><ixx>{inertia_axis:.17g}</ixx>"
        f"<iyy>{inertia_axis:.17g}</iyy><izz>{inertia_roll:.17g}</izz><ixy>0</ixy><ixz>0</ixz>"
        '<iyz>0</iyz></inertia></inertial><visual name="cylinder"><geometry><cylinder>'
        f"<radius>{strut.radius:.17g}</radius><length>{strut.length:.17g}</length></cylinder>"
        "</geometry><material><diffuse>0.8 0.1 0.1 1</diffuse></material></visual></link></model>"
        "</sdf>"
    )


@dataclass
class SceneHandles:
    """The scene's parts inside a plant: the arm's handles and the strut body."""

    arm: ArmHandles
    strut: RigidBody
    parameters: SceneParameters


def add_grab_strut_scene(plant: MultibodyPlant, scene: SceneParameters) -> SceneHandles:
    """Add the arm, the table (welded) and the fixture-held strut to ``plant`` (not finalized)."""
    arm = add_puma560(plant, scene.arm, scene.gripper)
    parser = Parser(plant)
    (table_instance,) = parser.AddModelsFromString(_table_sdf(scene.table), "sdf")
    (strut_instance,) = parser.AddModelsFromString(_strut_sdf(scene.strut), "sdf")
    cx, cy = scene.table.top_center
    plant.WeldFrames(
        plant.world_frame(),
        plant.GetFrameByName("table_top", table_instance),
        RigidTransform(np.array([cx, cy, scene.table.top_height])),
    )
    plant.set_gravity_enabled(strut_instance, False)
    return SceneHandles(
        arm=arm, strut=plant.GetBodyByName("strut", strut_instance), parameters=scene
    )

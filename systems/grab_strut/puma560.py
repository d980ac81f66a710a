"""The PUMA 560 with a parallel gripper, written as SDF from its standard DH and dynamic parameters.

Kinematics and dynamics follow Corke's Robotics Toolbox ``Puma560`` model (standard DH, Armstrong's
link masses, centres of mass and inertias, motor inertia ``Jm``, gear ratio ``G`` and motor
viscous friction ``B``; Corke & Armstrong-Helouvry, ICRA 1994). Units are SI (m, rad, kg, kg·m²,
N·m, N·m·s/rad). Frame ``link{i}`` is the standard DH frame i; ``link0`` is the base frame B, which
is welded to the world at :attr:`Puma560Parameters.base_position` (no rotation).

Standard DH in SDF: link i's pose relative to link i-1 is ``"a_i 0 d_i alpha_i 0 0"``, i.e.
Tz(d)·Tx(a)·Rx(alpha), and joint i sits at the frame of link i-1 with axis z, so that
X_{i-1,i}(q) = Rz(q_i)·Tz(d_i)·Tx(a_i)·Rx(alpha_i): exactly the DH product.

Two departures from the toolbox tables, both needed for a physically valid model:

- **Link 3 inertia.** Armstrong's central inertia (0.066, 0.086, 0.0125) kg·m² breaks the triangle
  inequality (0.066 + 0.0125 < 0.086). Drake would warn once and replace the whole inertia by a
  sphere, silently changing the mass matrix. We raise Izz to 0.020, the smallest value for which
  Ixx + Izz >= Iyy, and keep Ixx and Iyy.
- **Link 1 mass.** The tables give m1 = 0 and a central inertia (0, 0.35, 0). We use a tiny mass
  (:data:`LINK1_MASS`, 1 g, centre of mass on the joint-1 axis) and Ixx = Izz = 0.175, the equal
  pair that just satisfies Ixx + Izz >= Iyy = 0.35. Link 1 only ever rotates about its y axis (the
  joint-1 axis), so neither the tiny mass nor Ixx, Izz enter the dynamics; Iyy = 0.35 is kept.

Motors: every arm joint carries ``drake:rotor_inertia`` = Jm and ``drake:gear_ratio`` = |G|
(reflected inertia Jm·G²), and a viscous joint damping B·G² (the motor viscous friction reflected
to the joint). The toolbox's Coulomb friction Tc is not modelled: Drake joints have no Coulomb
friction, and a smoothed one would make the ODE stiff.

Joint limits (the toolbox's) are kept in :class:`DHLink` and enforced by the planner, not written
into the SDF: the continuous plant this project simulates cannot enforce them.

The base height d1 = 0.672 m is the Python toolbox's (mounting surface to shoulder axis); the
MATLAB toolbox uses d1 = 0. ``QN`` keeps the toolbox's q3 = pi, which lies outside the toolbox's
joint-3 range [-225°, 45°]; its equivalent -pi lies inside.

The gripper: a tool body (wrist force/torque sensor, flange, palm and a hemispherical rubber pad)
welded to link 6 by the joint ``wrist_weld`` (its reaction force is the wrist force measurement,
see ``systems.grab_strut.contact``) and two prismatic fingers that slide along the tool x axis. The
pad's tip, at z_T = ``tool_length`` on the tool axis of the tool frame T (= link-6 frame), is the
palm centre P: the tool centre point of every end-effector pose below; +z_T is the approach axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from math import pi

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (
    ModelInstanceIndex,
    PrismaticJoint,
    RevoluteJoint,
    RigidBody,
    SpatialInertia,
    WeldJoint,
)
from pydrake.systems.framework import Context

DEG = pi / 180.0
LINK1_MASS = 1e-3
"""Mass (kg) given to link 1, massless in the tables (see the module docstring)."""

QN = np.array([0.0, pi / 4, pi, 0.0, pi / 4, 0.0])
"""The toolbox's nominal configuration qn (rad)."""

ARM_JOINT_NAMES = tuple(f"joint{i}" for i in range(1, 7))
FINGER_JOINT_NAMES = ("finger_left_slide", "finger_right_slide")


@dataclass(frozen=True)
class DHLink:
    """One PUMA link: standard DH geometry, rigid-body inertia and its joint's motor.

    ``com`` (m) and the central principal moments ``inertia`` = (Ixx, Iyy, Izz) (kg·m²) are in the
    link's DH frame. ``rotor_inertia`` Jm (kg·m²), ``gear_ratio`` G and ``motor_viscous_friction``
    B (N·m·s/rad) are at the motor side, as in the toolbox; ``q_limits`` (rad) bound the joint.
    """

    a: float
    d: float
    alpha: float
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float]
    rotor_inertia: float
    gear_ratio: float
    motor_viscous_friction: float
    q_limits: tuple[float, float]

    @property
    def joint_damping(self) -> float:
        """Viscous friction reflected to the joint, B·G² (N·m·s/rad)."""
        return self.motor_viscous_friction * self.gear_ratio**2


PUMA560_LINKS: tuple[DHLink, ...] = (
    DHLink(
        0.0,
        0.672,
        pi / 2,
        LINK1_MASS,
        (0.0, 0.0, 0.0),
        (0.175, 0.35, 0.175),
        200e-6,
        -62.6111,
        1.48e-3,
        (-160 * DEG, 160 * DEG),
    ),
    DHLink(
        0.4318,
        0.0,
        0.0,
        17.4,
        (-0.3638, 0.006, 0.2275),
        (0.13, 0.524, 0.539),
        200e-6,
        107.815,
        0.817e-3,
        (-45 * DEG, 225 * DEG),
    ),
    DHLink(
        0.0203,
        0.15005,
        -pi / 2,
        4.8,
        (-0.0203, -0.0141, 0.070),
        (0.066, 0.086, 0.020),
        200e-6,
        -53.7063,
        1.38e-3,
        (-225 * DEG, 45 * DEG),
    ),
    DHLink(
        0.0,
        0.4318,
        pi / 2,
        0.82,
        (0.0, 0.019, 0.0),
        (1.8e-3, 1.3e-3, 1.8e-3),
        33e-6,
        76.0364,
        71.2e-6,
        (-110 * DEG, 170 * DEG),
    ),
    DHLink(
        0.0,
        0.0,
        -pi / 2,
        0.34,
        (0.0, 0.0, 0.0),
        (0.3e-3, 0.4e-3, 0.3e-3),
        33e-6,
        71.923,
        82.6e-6,
        (-100 * DEG, 100 * DEG),
    ),
    DHLink(
        0.0,
        0.0,
        0.0,
        0.09,
        (0.0, 0.0, 0.032),
        (0.15e-3, 0.15e-3, 0.04e-3),
        33e-6,
        76.686,
        36.7e-6,
        (-266 * DEG, 266 * DEG),
    ),
)
"""Corke's ``Puma560`` links with the link-1 and link-3 fixes of the module docstring."""


@dataclass(frozen=True)
class Puma560Parameters:
    """The arm: its six links and where its base frame B sits in the world W (m)."""

    links: tuple[DHLink, ...] = PUMA560_LINKS
    base_position: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def q_lower(self) -> np.ndarray:
        return np.array([link.q_limits[0] for link in self.links])

    @property
    def q_upper(self) -> np.ndarray:
        return np.array([link.q_limits[1] for link in self.links])


@dataclass(frozen=True)
class GripperParameters:
    """A parallel gripper: tool body (sensor, flange, palm, pad) and two sliding fingers.

    Lengths in m, masses in kg, in the tool frame T (= the link-6 frame). The tool body is a
    cylinder of ``tool_radius`` from the flange (z_T = 0) to the palm face, a palm plate of
    half-extents ``palm_half_extents`` (x_T, y_T), and a rubber pad, a hemisphere of
    ``pad_radius`` on the palm whose tip, at z_T = ``tool_length``, is the palm centre P (the
    tool centre point). Each finger is a box of ``finger_size`` (x, y, z) hanging from the palm
    face, whose inner face is at x_T = ±q (q = the finger joint position, the half-opening).
    ``finger_damping`` is the slides' viscous damping (N·s/m).
    """

    tool_mass: float = 0.8
    tool_length: float = 0.10
    tool_radius: float = 0.035
    palm_half_extents: tuple[float, float] = (0.055, 0.025)
    pad_radius: float = 0.005
    finger_mass: float = 0.08
    finger_size: tuple[float, float, float] = (0.01, 0.02, 0.03)
    finger_damping: float = 2.0

    @property
    def palm_face(self) -> float:
        """z_T of the palm face (m), where the pad and the fingers are mounted."""
        return self.tool_length - self.pad_radius

    @property
    def subtree_mass(self) -> float:
        """Mass outboard of the wrist weld (tool + both fingers), kg."""
        return self.tool_mass + 2.0 * self.finger_mass


@dataclass(frozen=True)
class ManipulatorFluctuation:
    """Per-episode fluctuation of the arm's dynamic parameters (relative half-widths).

    Every factor is drawn uniformly in [1 - r, 1 + r]: each link's mass (links 2..6, whole inertia
    scaled with it), the gripper's mass (tool and fingers together: the wrist sensor's gravity
    compensation keeps using the nominal mass), and each joint's viscous friction.
    """

    link_mass: float = 0.10
    gripper_mass: float = 0.10
    joint_friction: float = 0.30


@dataclass(frozen=True)
class ArmDynamicsSample:
    """One draw of :class:`ManipulatorFluctuation`: multiplicative factors on the nominal values."""

    link_mass_scale: tuple[float, ...] = (1.0,) * 6
    gripper_mass_scale: float = 1.0
    joint_friction_scale: tuple[float, ...] = (1.0,) * 6


def sample_arm_dynamics(
    rng: np.random.Generator, fluctuation: ManipulatorFluctuation
) -> ArmDynamicsSample:
    """Draw one set of mass and friction factors (link 1, massless in the tables, stays 1)."""
    link_scale = 1.0 + fluctuation.link_mass * rng.uniform(-1.0, 1.0, size=6)
    link_scale[0] = 1.0
    return ArmDynamicsSample(
        link_mass_scale=tuple(float(s) for s in link_scale),
        gripper_mass_scale=float(1.0 + fluctuation.gripper_mass * rng.uniform(-1.0, 1.0)),
        joint_friction_scale=tuple(
            float(s) for s in 1.0 + fluctuation.joint_friction * rng.uniform(-1.0, 1.0, size=6)
        ),
    )


# --------------------------------------------------------------------------- kinematics (numpy)


def dh_transform(a: float, d: float, alpha: float, theta: float) -> np.ndarray:
    """Standard DH link transform Rz(theta)·Tz(d)·Tx(a)·Rx(alpha) as a 4×4 matrix."""
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


_Vector3 = tuple[float, float, float]


def _dh_chain(q: np.ndarray, arm: Puma560Parameters) -> list[tuple[_Vector3, ...]]:
    """Frames 0..6 of the DH product at ``q`` (rad), each as its axes and origin in W,
    (x, y, z, p) (m).

    Scalar arithmetic: for 3-vectors it is several times faster than numpy's per-call cost,
    and the controllers evaluate the palm Jacobian at every derivative. With the axes of frame
    i-1 as columns, Rz(θ)·Rx(α) gives x_i = cθ x + sθ y, w = -sθ x + cθ y, y_i = cα w + sα z,
    z_i = -sα w + cα z, and Tz(d)·Tx(a) the origin p_i = p + d z + a x_i.
    """
    x, y, z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
    p = tuple(float(c) for c in arm.base_position)
    frames = [(x, y, z, p)]
    for link, theta in zip(arm.links, np.asarray(q, dtype=float).tolist(), strict=True):
        ct, st = math.cos(theta), math.sin(theta)
        ca, sa = math.cos(link.alpha), math.sin(link.alpha)
        a, d = link.a, link.d
        x_new = (ct * x[0] + st * y[0], ct * x[1] + st * y[1], ct * x[2] + st * y[2])
        w = (ct * y[0] - st * x[0], ct * y[1] - st * x[1], ct * y[2] - st * x[2])
        y_new = (ca * w[0] + sa * z[0], ca * w[1] + sa * z[1], ca * w[2] + sa * z[2])
        z_new = (ca * z[0] - sa * w[0], ca * z[1] - sa * w[1], ca * z[2] - sa * w[2])
        p = (
            p[0] + d * z[0] + a * x_new[0],
            p[1] + d * z[1] + a * x_new[1],
            p[2] + d * z[2] + a * x_new[2],
        )
        x, y, z = x_new, y_new, z_new
        frames.append((x, y, z, p))
    return frames


def link_frames_in_world(q: np.ndarray, arm: Puma560Parameters) -> list[np.ndarray]:
    """X_W,link_i (4×4) for i = 0..6 at joint angles ``q`` (rad): the DH product from the base."""
    frames = np.zeros((7, 4, 4))
    frames[:, :3, :] = np.array(_dh_chain(q, arm)).transpose(0, 2, 1)
    frames[:, 3, 3] = 1.0
    return list(frames)


def palm_pose(q: np.ndarray, arm: Puma560Parameters, gripper: GripperParameters) -> np.ndarray:
    """X_WP (4×4): the palm centre P, axes parallel to the tool frame (z = approach axis)."""
    x, y, z, p = _dh_chain(q, arm)[-1]
    length = gripper.tool_length
    frame = np.eye(4)
    frame[:3, :4] = np.array(
        [x, y, z, (p[0] + length * z[0], p[1] + length * z[1], p[2] + length * z[2])]
    ).T
    return frame


def palm_jacobian(q: np.ndarray, arm: Puma560Parameters, gripper: GripperParameters) -> np.ndarray:
    """Geometric Jacobian (6×6) of the palm: [angular; translational] velocity in W per q̇.

    Column i is [z_i; z_i × (p_palm - p_i)] with z_i, p_i the axis and origin of DH frame i
    (joint i + 1 turns about z_i).
    """
    frames = _dh_chain(q, arm)
    _, _, z6, p6 = frames[-1]
    length = gripper.tool_length
    palm = (p6[0] + length * z6[0], p6[1] + length * z6[1], p6[2] + length * z6[2])
    columns = []
    for _, _, z, p in frames[:-1]:
        r0, r1, r2 = palm[0] - p[0], palm[1] - p[1], palm[2] - p[2]
        columns.append(
            (z[0], z[1], z[2], z[1] * r2 - z[2] * r1, z[2] * r0 - z[0] * r2, z[0] * r1 - z[1] * r0)
        )
    return np.array(columns).T


# --------------------------------------------------------------------------- SDF


def _pose(x: np.ndarray, rotation: RotationMatrix | None = None) -> str:
    rpy = RollPitchYaw(rotation).vector() if rotation is not None else np.zeros(3)
    return " ".join(f"{v:.17g}" for v in (*x, *rpy))


def _inertial(mass: float, com: tuple[float, float, float], moments: tuple[float, ...]) -> str:
    ixx, iyy, izz = moments
    return (
        f"<inertial><pose>{_pose(np.array(com))}</pose><mass>{mass:.17g}</mass><inertia>"
        f"<ixx>{ixx:.17g}</ixx><iyy>{iyy:.17g}</iyy><izz>{izz:.17g}</izz>"
        "<ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>"
    )


def _segment_visual(name: str, start: np.ndarray, end: np.ndarray, radius: float, rgba: str) -> str:
    """A cylinder from ``start`` to ``end`` (link-frame coordinates); empty if degenerate."""
    length = float(np.linalg.norm(end - start))
    if length < 1e-6:
        return ""
    rotation = RotationMatrix.MakeFromOneVector((end - start) / length, 2)
    return (
        f'<visual name="{name}"><pose>{_pose((start + end) / 2, rotation)}</pose><geometry>'
        f"<cylinder><radius>{radius}</radius><length>{length:.17g}</length></cylinder></geometry>"
        f"<material><diffuse>{rgba}</diffuse></material></visual>"
    )


def _box_visual(name: str, center: tuple[float, ...], size: tuple[float, ...], rgba: str) -> str:
    return (
        f'<visual name="{name}"><pose>{_pose(np.array(center))}</pose><geometry><box><size>'
        f"{' '.join(f'{s:.17g}' for s in size)}</size></box></geometry>"
        f"<material><diffuse>{rgba}</diffuse></material></visual>"
    )


def _link_visuals(i: int, link: DHLink) -> str:
    """Cylinders along link i's d (joint-i axis) and a (common normal) segments, in frame i."""
    previous_origin = -np.array([link.a, link.d * np.sin(link.alpha), link.d * np.cos(link.alpha)])
    corner = np.array([-link.a, 0.0, 0.0])
    radius = 0.06 if i <= 3 else 0.035
    rgba = "0.75 0.75 0.78 1"
    return (
        _segment_visual(f"link{i}_d", previous_origin, corner, radius, rgba)
        + _segment_visual(f"link{i}_a", corner, np.zeros(3), radius, rgba)
        + _segment_visual(
            f"link{i}_axis",
            np.array([0, 0, -radius]),
            np.array([0, 0, radius]),
            radius * 1.1,
            "0.3 0.3 0.35 1",
        )
    )


def _gripper_sdf(gripper: GripperParameters) -> str:
    tool_inertia = SpatialInertia.SolidCylinderWithMassAboutEnd(
        gripper.tool_mass, gripper.tool_radius, gripper.tool_length, [0.0, 0.0, 1.0]
    )
    moments = np.diag(
        tool_inertia.CalcRotationalInertia()
        .ShiftToCenterOfMass(gripper.tool_mass, tool_inertia.get_com())
        .CopyToFullMatrix3()
    )
    px, py = gripper.palm_half_extents
    fx, fy, fz = gripper.finger_size
    face = gripper.palm_face
    finger_moments = tuple(
        gripper.finger_mass * (b**2 + c**2) / 12.0 for b, c in ((fy, fz), (fx, fz), (fx, fy))
    )
    tool = (
        '<link name="tool"><pose relative_to="link6">0 0 0 0 0 0</pose>'
        + _inertial(gripper.tool_mass, tuple(tool_inertia.get_com()), tuple(moments))
        + _segment_visual(
            "sensor_and_flange",
            np.zeros(3),
            np.array([0, 0, face - 0.01]),
            gripper.tool_radius,
            "0.2 0.2 0.25 1",
        )
        + _box_visual("palm", (0, 0, face - 0.005), (2 * px, 2 * py, 0.01), "0.1 0.1 0.1 1")
        + f'<visual name="pad"><pose>0 0 {face:.17g} 0 0 0</pose><geometry><sphere><radius>'
        f"{gripper.pad_radius:.17g}</radius></sphere></geometry>"
        "<material><diffuse>0.9 0.6 0.1 1</diffuse></material></visual>"
        "</link>"
        '<joint name="wrist_weld" type="fixed"><parent>link6</parent><child>tool</child></joint>'
    )
    fingers = ""
    for name, sign in (("finger_left", 1.0), ("finger_right", -1.0)):
        fingers += (
            f'<link name="{name}"><pose relative_to="tool">0 0 {face:.17g} 0 0 0</pose>'
            + _inertial(gripper.finger_mass, (sign * fx / 2, 0.0, fz / 2), finger_moments)
            + _box_visual(f"{name}_box", (sign * fx / 2, 0, fz / 2), (fx, fy, fz), "0.1 0.1 0.1 1")
            + "</link>"
            f'<joint name="{name}_slide" type="prismatic"><parent>tool</parent>'
            f'<child>{name}</child><pose relative_to="tool">0 0 {face:.17g} 0 0 0</pose>'
            f"<axis><xyz>{sign:g} 0 0</xyz><dynamics>"
            f"<damping>{gripper.finger_damping:.17g}</damping></dynamics></axis></joint>"
        )
    return tool + fingers


def puma560_sdf(arm: Puma560Parameters, gripper: GripperParameters) -> str:
    """The SDF text of model ``puma560``: link0 (base) .. link6, the tool and the two fingers."""
    parts = [
        '<?xml version="1.0"?><sdf version="1.9" xmlns:drake="http://drake.mit.edu">',
        '<model name="puma560">',
        '<link name="link0">'
        + _segment_visual(
            "pedestal_foot", np.zeros(3), np.array([0, 0, 0.05]), 0.15, "0.3 0.3 0.35 1"
        )
        + "</link>",
    ]
    for i, link in enumerate(arm.links, start=1):
        parts.append(
            f'<link name="link{i}"><pose relative_to="link{i - 1}">'
            f"{link.a:.17g} 0 {link.d:.17g} {link.alpha:.17g} 0 0</pose>"
            + _inertial(link.mass, link.com, link.inertia)
            + _link_visuals(i, link)
            + "</link>"
        )
        parts.append(
            f'<joint name="joint{i}" type="revolute"><parent>link{i - 1}</parent>'
            f'<child>link{i}</child><pose relative_to="link{i - 1}">0 0 0 0 0 0</pose>'
            f"<axis><xyz>0 0 1</xyz><dynamics>"
            f"<damping>{link.joint_damping:.17g}</damping></dynamics></axis>"
            f"<drake:rotor_inertia>{link.rotor_inertia:.17g}</drake:rotor_inertia>"
            f"<drake:gear_ratio>{abs(link.gear_ratio):.17g}</drake:gear_ratio></joint>"
        )
    parts.append(_gripper_sdf(gripper))
    parts.append("</model></sdf>")
    return "".join(parts)


# --------------------------------------------------------------------------- plant handles


@dataclass
class ArmHandles:
    """The arm and gripper inside a plant: filled by :func:`add_puma560` (model instance) and,
    once the plant is finalized, :func:`complete_arm_handles` (joints, bodies, nominal inertias
    about each body's origin, in its frame)."""

    arm: Puma560Parameters
    gripper: GripperParameters
    model_instance: ModelInstanceIndex
    arm_joints: list[RevoluteJoint] = field(default_factory=list)
    finger_joints: list[PrismaticJoint] = field(default_factory=list)
    links: list[RigidBody] = field(default_factory=list)
    tool: RigidBody | None = None
    fingers: list[RigidBody] = field(default_factory=list)
    wrist_weld: WeldJoint | None = None
    nominal_link_inertias: list[SpatialInertia] = field(default_factory=list)
    nominal_tool_inertia: SpatialInertia | None = None
    nominal_finger_inertias: list[SpatialInertia] = field(default_factory=list)

    @property
    def actuated_joints(self) -> list[RevoluteJoint | PrismaticJoint]:
        """Arm joints 1..6 then the two finger slides: the order of every joint-space vector."""
        return self.arm_joints + self.finger_joints


def add_puma560(
    plant: MultibodyPlant, arm: Puma560Parameters, gripper: GripperParameters
) -> ArmHandles:
    """Parse the arm + gripper SDF into ``plant`` (not finalized) and weld link0 to the world.

    Call :func:`complete_arm_handles` after ``plant.Finalize()``.
    """
    (instance,) = Parser(plant).AddModelsFromString(puma560_sdf(arm, gripper), "sdf")
    plant.WeldFrames(
        plant.world_frame(),
        plant.GetFrameByName("link0", instance),
        RigidTransform(np.array(arm.base_position, dtype=float)),
    )
    return ArmHandles(arm=arm, gripper=gripper, model_instance=instance)


def complete_arm_handles(plant: MultibodyPlant, handles: ArmHandles) -> ArmHandles:
    """Fill the joint/body handles and remember the nominal inertias (``plant`` finalized)."""
    instance = handles.model_instance
    handles.arm_joints = [plant.GetJointByName(n, instance) for n in ARM_JOINT_NAMES]
    handles.finger_joints = [plant.GetJointByName(n, instance) for n in FINGER_JOINT_NAMES]
    handles.links = [plant.GetBodyByName(f"link{i}", instance) for i in range(1, 7)]
    handles.tool = plant.GetBodyByName("tool", instance)
    handles.fingers = [plant.GetBodyByName(n, instance) for n in ("finger_left", "finger_right")]
    handles.wrist_weld = plant.GetJointByName("wrist_weld", instance)
    handles.nominal_link_inertias = [b.default_spatial_inertia() for b in handles.links]
    handles.nominal_tool_inertia = handles.tool.default_spatial_inertia()
    handles.nominal_finger_inertias = [b.default_spatial_inertia() for b in handles.fingers]
    return handles


def _scaled(inertia: SpatialInertia, scale: float) -> SpatialInertia:
    """The same body made ``scale`` times denser: mass and rotational inertia scale together."""
    return SpatialInertia(inertia.get_mass() * scale, inertia.get_com(), inertia.get_unit_inertia())


def tool_inertia(
    handles: ArmHandles, gripper_mass_scale: float, payload: SpatialInertia | None = None
) -> SpatialInertia:
    """The tool body's spatial inertia (about the tool origin, tool frame): the nominal one made
    ``gripper_mass_scale`` times heavier, plus a rigidly held ``payload`` given the same way."""
    inertia = _scaled(handles.nominal_tool_inertia, gripper_mass_scale)
    if payload is not None:
        inertia += payload
    return inertia


def apply_arm_dynamics(
    plant_context: Context, handles: ArmHandles, sample: ArmDynamicsSample
) -> None:
    """Write one :class:`ArmDynamicsSample` into ``plant_context`` (masses, joint damping)."""
    for body, nominal, scale in zip(
        handles.links, handles.nominal_link_inertias, sample.link_mass_scale, strict=True
    ):
        body.SetSpatialInertiaInBodyFrame(plant_context, _scaled(nominal, scale))
    handles.tool.SetSpatialInertiaInBodyFrame(
        plant_context, tool_inertia(handles, sample.gripper_mass_scale)
    )
    for body, nominal in zip(handles.fingers, handles.nominal_finger_inertias, strict=True):
        body.SetSpatialInertiaInBodyFrame(
            plant_context, _scaled(nominal, sample.gripper_mass_scale)
        )
    for joint, link, scale in zip(
        handles.arm_joints, handles.arm.links, sample.joint_friction_scale, strict=True
    ):
        joint.SetDamping(plant_context, link.joint_damping * scale)

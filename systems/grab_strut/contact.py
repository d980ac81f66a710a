"""Pad–strut contact as a unilateral spring–damper, and the wrist force measurement.

The contact is a LeafSystem rather than Drake's contact solver: its stiffness is exactly the stated
one (the analytic force predictions of PAC use it), and it lets the whole episode run on a
continuous plant. Only the gripper's pad against the strut is modelled; fingers, table and the
rest of the arm touch nothing.

Geometry: the pad is a sphere of radius R (``GripperParameters.pad_radius``) whose tip is the palm
centre P, so its centre is C = P - R·z_T. The strut is a capsule of radius r around its axis
segment (centre c, unit axis a, half-length L/2), i.e. the cylinder with rounded ends. With A the
point of the axis segment nearest C, ρ = |C - A| and n = (C - A)/ρ, the penetration is
depth = r + R - ρ. When depth > 0 the strut pushes the tool with f·n,
f = max(0, k·depth + d·depth_rate), applied at the pad's point C - R·n. Off the strut's crest the
normal n tilts away from the approach axis, and the crest is where the surface is highest: a
lateral pose error lowers the contact by r + R - sqrt((r + R)² - e²). The strut is held by its
fixture, so no force is applied to it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from systems.grab_strut.scene import SceneHandles


@dataclass(frozen=True)
class ContactStiffnessRange:
    """The pad–strut contact: stiffness interval (N/m, uniform per episode) and damping (N·s/m).

    The pad's damping is fixed; its stiffness is what the grasp does not know exactly. The
    nominal value (the interval's centre) is what the position grasps preload against: the
    preload depth F_des / k_nom gives the force k·F_des / k_nom, so a position grasp's
    steady-state force error is uniform in ±F_des·(half-width / k_nom) (±0.5 N at 10 N with the
    default ±5 %), of which an admittance keeps the share K / (K + k).
    """

    stiffness_range: tuple[float, float] = (4750.0, 5250.0)
    damping: float = 50.0

    def __post_init__(self) -> None:
        low, high = self.stiffness_range
        if not 0.0 < low <= high:
            raise ValueError(
                f"stiffness_range must be [low, high] N/m with 0 < low <= high, got "
                f"{list(self.stiffness_range)}"
            )
        if not self.damping >= 0.0:
            raise ValueError(f"damping must be >= 0 N·s/m, got {self.damping!r}")

    @property
    def nominal_stiffness(self) -> float:
        return 0.5 * (self.stiffness_range[0] + self.stiffness_range[1])


def sample_contact_stiffness(rng: np.random.Generator, contact: ContactStiffnessRange) -> float:
    """One episode's contact stiffness (N/m), uniform in the stated interval."""
    return float(rng.uniform(*contact.stiffness_range))


_ContactSample = tuple[np.ndarray, list[ExternallyAppliedSpatialForce]]
"""The contact at one state: the force f·n of the strut on the tool (N, world) and the spatial
forces that apply it to the tool at the pad's point C - R·n (none when apart)."""

_APART: _ContactSample = (np.zeros(3), [])


class PadStrutContact(LeafSystem):
    """Unilateral spring–damper between the gripper's pad and the strut (module docstring).

    Input ports: ``body_poses`` and ``body_spatial_velocities`` (the plant's outputs).
    Output ports: ``spatial_forces`` (to the plant's applied spatial force input; empty while
    apart) and ``contact_force`` (3, N: the force f·n of the strut on the tool, world frame).
    Numeric parameter: [stiffness k (N/m), damping d (N·s/m)].
    Continuous state (3, N·s): the impulse ∫ f·n dt of the contact force, so that a window's
    mean force is the difference of two readings divided by the window length.
    """

    def __init__(
        self, plant: MultibodyPlant, scene: SceneHandles, stiffness: float, damping: float
    ) -> None:
        super().__init__()
        self._tool_body_index = scene.arm.tool.index()
        self._tool_index = int(self._tool_body_index)
        self._strut_index = int(scene.strut.index())
        gripper = scene.arm.gripper
        self._pad_radius = gripper.pad_radius
        self._pad_center_z = gripper.tool_length - gripper.pad_radius
        """The pad's centre C on the tool's z axis (m, tool frame)."""
        self._contact_distance = scene.parameters.strut.radius + gripper.pad_radius
        self._half_length = scene.parameters.strut.length / 2.0
        self._poses = self.DeclareAbstractInputPort(
            "body_poses", plant.get_body_poses_output_port().Allocate()
        )
        self._velocities = self.DeclareAbstractInputPort(
            "body_spatial_velocities", plant.get_body_spatial_velocities_output_port().Allocate()
        )
        self._parameter_index = self.DeclareNumericParameter(BasicVector([stiffness, damping]))
        self._contact_cache = self.DeclareCacheEntry(
            "pad-strut contact (force, application point)",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(_APART),
                calc=self._calc_contact,
            ),
            {self._poses.ticket(), self._velocities.ticket(), self.all_parameters_ticket()},
        )
        self.DeclareAbstractOutputPort(
            "spatial_forces",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc_spatial_forces,
        )
        self.DeclareVectorOutputPort("contact_force", 3, self._calc_contact_force)
        self.DeclareContinuousState(3)

    def set_contact(self, context, stiffness: float, damping: float) -> None:
        """Set k (N/m) and d (N·s/m) in this system's ``context``."""
        context.get_mutable_numeric_parameter(self._parameter_index).SetFromVector(
            [stiffness, damping]
        )

    def reset_impulse(self, context) -> None:
        """Zero ∫ f·n dt (start of a primitive)."""
        context.get_mutable_continuous_state_vector().SetFromVector(np.zeros(3))

    def impulse(self, context) -> np.ndarray:
        """∫ f·n dt (N·s, world) since the state was last zeroed."""
        return context.get_continuous_state_vector().CopyToVector()

    def _contact(self, context) -> _ContactSample:
        """The contact force and where it acts, from the cache (computed once per state)."""
        return self._contact_cache.Eval(context)

    def _calc_contact(self, context, value) -> None:
        value.set_value(self._compute_contact(context))

    def _compute_contact(self, context) -> _ContactSample:
        """The module docstring's geometry in scalar arithmetic (the per-call cost of numpy's
        3-vector operations exceeds the arithmetic itself; this runs at every derivative)."""
        poses = self._poses.Eval(context)
        (r00, r01, r02, t0), (r10, r11, r12, t1), (r20, r21, r22, t2) = (
            poses[self._tool_index].GetAsMatrix34().tolist()
        )
        (_, _, a0, s0), (_, _, a1, s1), (_, _, a2, s2) = (
            poses[self._strut_index].GetAsMatrix34().tolist()
        )
        reach = self._pad_center_z
        c0, c1, c2 = r02 * reach + t0, r12 * reach + t1, r22 * reach + t2
        half = self._half_length
        along = min(max((c0 - s0) * a0 + (c1 - s1) * a1 + (c2 - s2) * a2, -half), half)
        o0, o1, o2 = c0 - (s0 + along * a0), c1 - (s1 + along * a1), c2 - (s2 + along * a2)
        distance = math.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
        depth = self._contact_distance - distance
        if depth <= 0.0 or distance == 0.0:
            return _APART
        n0, n1, n2 = o0 / distance, o1 / distance, o2 / distance
        radius = self._pad_radius
        x0, x1, x2 = c0 - radius * n0, c1 - radius * n1, c2 - radius * n2
        velocities = self._velocities.Eval(context)
        wt0, wt1, wt2, vt0, vt1, vt2 = velocities[self._tool_index].get_coeffs().tolist()
        ws0, ws1, ws2, vs0, vs1, vs2 = velocities[self._strut_index].get_coeffs().tolist()
        d0, d1, d2 = x0 - t0, x1 - t1, x2 - t2
        e0, e1, e2 = x0 - s0, x1 - s1, x2 - s2
        # v_tool - v_strut at the contact point, each v + ω × (point - body origin).
        u0 = (vt0 + wt1 * d2 - wt2 * d1) - (vs0 + ws1 * e2 - ws2 * e1)
        u1 = (vt1 + wt2 * d0 - wt0 * d2) - (vs1 + ws2 * e0 - ws0 * e2)
        u2 = (vt2 + wt0 * d1 - wt1 * d0) - (vs2 + ws0 * e1 - ws1 * e0)
        depth_rate = -(u0 * n0 + u1 * n1 + u2 * n2)
        stiffness, damping = (
            context.get_numeric_parameter(self._parameter_index).get_value().tolist()
        )
        force = max(0.0, stiffness * depth + damping * depth_rate)
        applied = ExternallyAppliedSpatialForce()
        applied.body_index = self._tool_body_index
        applied.p_BoBq_B = (
            r00 * d0 + r10 * d1 + r20 * d2,
            r01 * d0 + r11 * d1 + r21 * d2,
            r02 * d0 + r12 * d1 + r22 * d2,
        )
        spatial = np.array([0.0, 0.0, 0.0, force * n0, force * n1, force * n2])
        applied.F_Bq_W = SpatialForce(spatial)
        return spatial[3:], [applied]

    def _calc_spatial_forces(self, context, output) -> None:
        output.set_value(self._contact(context)[1])

    def _calc_contact_force(self, context, output) -> None:
        output.SetFromVector(self._contact(context)[0])

    def DoCalcTimeDerivatives(self, context, derivatives) -> None:
        derivatives.SetFromVector(self._contact(context)[0])


class WristForceSensor(LeafSystem):
    """The wrist force/torque sensor's force: what the gripper's environment exerts on it.

    The weld ``wrist_weld`` between link 6 and the tool carries, in the plant's reaction forces,
    F_CJc_Jc: the force of link 6 on the tool subtree (tool + fingers) at the weld frame Jc,
    expressed in Jc. At rest the subtree balances that force, its weight and the contact force, so
    the contact force is -R_WJc·f_CJc - m·g; the sensor compensates gravity with the *nominal*
    subtree mass ``m`` (a real sensor's tare), so a fluctuated gripper mass biases the reading,
    and the subtree's inertial forces appear in it while it accelerates.

    Input ports: ``reaction_forces``, ``body_poses`` (the plant's outputs).
    Output port: ``wrist_force`` (3, N, world frame).
    """

    def __init__(self, plant: MultibodyPlant, scene: SceneHandles) -> None:
        super().__init__()
        weld = scene.arm.wrist_weld
        self._weld_index = int(weld.index())
        self._tool_index = int(scene.arm.tool.index())
        self._R_TJc = weld.frame_on_child().GetFixedPoseInBodyFrame().rotation().matrix()
        gravity = plant.gravity_field().gravity_vector()
        self._nominal_weight = scene.arm.gripper.subtree_mass * gravity
        self._reactions = self.DeclareAbstractInputPort(
            "reaction_forces", plant.get_reaction_forces_output_port().Allocate()
        )
        self._poses = self.DeclareAbstractInputPort(
            "body_poses", plant.get_body_poses_output_port().Allocate()
        )
        self.DeclareVectorOutputPort("wrist_force", 3, self._calc_wrist_force)

    def _calc_wrist_force(self, context, output) -> None:
        reaction = self._reactions.Eval(context)[self._weld_index]
        R_WT = self._poses.Eval(context)[self._tool_index].GetAsMatrix34()[:, :3]
        output.SetFromVector(
            -R_WT @ (self._R_TJc @ reaction.translational()) - self._nominal_weight
        )

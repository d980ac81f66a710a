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

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from systems.scene import SceneHandles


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

    @property
    def nominal_stiffness(self) -> float:
        return 0.5 * (self.stiffness_range[0] + self.stiffness_range[1])


def sample_contact_stiffness(rng: np.random.Generator, contact: ContactStiffnessRange) -> float:
    """One episode's contact stiffness (N/m), uniform in the stated interval."""
    return float(rng.uniform(*contact.stiffness_range))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b for 3-vectors (numpy's cross costs tens of µs per call)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


class PadStrutContact(LeafSystem):
    """Unilateral spring–damper between the gripper's pad and the strut (module docstring).

    Input ports: ``body_poses`` and ``body_spatial_velocities`` (the plant's outputs).
    Output ports: ``spatial_forces`` (to the plant's applied spatial force input) and
    ``contact_force`` (3, N: the force f·n of the strut on the tool, world frame).
    Numeric parameter: [stiffness k (N/m), damping d (N·s/m)].
    Continuous state (3, N·s): the impulse ∫ f·n dt of the contact force, so that a window's
    mean force is the difference of two readings divided by the window length.
    """

    def __init__(
        self, plant: MultibodyPlant, scene: SceneHandles, stiffness: float, damping: float
    ) -> None:
        super().__init__()
        self._tool_index = scene.arm.tool.index()
        self._strut_index = scene.strut.index()
        gripper = scene.arm.gripper
        self._pad_radius = gripper.pad_radius
        self._pad_center_T = np.array([0.0, 0.0, gripper.tool_length - gripper.pad_radius])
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
            "pad-strut contact (f, n, point)",
            ValueProducer(
                allocate=lambda: AbstractValue.Make((0.0, np.zeros(3), np.zeros(3))),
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

    def _contact(self, context) -> tuple[float, np.ndarray, np.ndarray]:
        """(f, unit normal n in W, application point in W); f = 0 when not touching."""
        return self._contact_cache.Eval(context)

    def _calc_contact(self, context, value) -> None:
        value.set_value(self._compute_contact(context))

    def _compute_contact(self, context) -> tuple[float, np.ndarray, np.ndarray]:
        poses = self._poses.Eval(context)
        X_WT = poses[self._tool_index]
        X_WS = poses[self._strut_index]
        pad_center = X_WT.multiply(self._pad_center_T)
        axis = X_WS.rotation().matrix()[:, 2]
        along = np.clip(
            float((pad_center - X_WS.translation()) @ axis), -self._half_length, self._half_length
        )
        axis_point = X_WS.translation() + along * axis
        offset = pad_center - axis_point
        distance = float(np.sqrt(offset @ offset))
        depth = self._contact_distance - distance
        if depth <= 0.0 or distance == 0.0:
            return 0.0, np.array([0.0, 0.0, 1.0]), pad_center
        normal = offset / distance
        point = pad_center - self._pad_radius * normal
        velocities = self._velocities.Eval(context)
        V_WT = velocities[self._tool_index]
        V_WS = velocities[self._strut_index]
        v_tool = V_WT.translational() + _cross(V_WT.rotational(), point - X_WT.translation())
        v_strut = V_WS.translational() + _cross(V_WS.rotational(), point - X_WS.translation())
        depth_rate = -float((v_tool - v_strut) @ normal)
        stiffness, damping = context.get_numeric_parameter(self._parameter_index).value()
        return max(0.0, stiffness * depth + damping * depth_rate), normal, point

    def _calc_spatial_forces(self, context, output) -> None:
        force, n, point = self._contact(context)
        X_WT = self._poses.Eval(context)[self._tool_index]
        applied = ExternallyAppliedSpatialForce()
        applied.body_index = self._tool_index
        applied.p_BoBq_B = X_WT.inverse().multiply(point)
        applied.F_Bq_W = SpatialForce(np.zeros(3), force * n)
        output.set_value([applied])

    def _calc_contact_force(self, context, output) -> None:
        force, n, _ = self._contact(context)
        output.SetFromVector(force * n)

    def DoCalcTimeDerivatives(self, context, derivatives) -> None:
        force, n, _ = self._contact(context)
        derivatives.get_mutable_vector().SetFromVector(force * n)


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
        self._tool_index = scene.arm.tool.index()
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
        R_WT = self._poses.Eval(context)[self._tool_index].rotation().matrix()
        R_WJc = R_WT @ self._R_TJc
        output.SetFromVector(-R_WJc @ reaction.translational() - self._nominal_weight)

"""Controller LeafSystems of the Grab-Strut primitives, their parameters and the reference source.

Joint-space vectors are ordered as :attr:`systems.grab_strut.puma560.ArmHandles.actuated_joints`:
the six arm joints (rad, N·m) then the two finger slides (m, N). A state vector is [positions;
velocities].

- :class:`JointPD` and :class:`JointPI` (e1): independent joint trackers with no gravity
  compensation and no cancellation of the arm's dynamics. The PD leaves a gravity-induced
  steady-state error e_ss ≈ (Kp + ∂τ_g/∂q)⁻¹ τ_g(q) (τ_g the gravity load); the PI's integral
  removes it. The PI keeps a velocity-damping term (a pure PI on position is unstable).
- :class:`PositionAccommodationController` (e2, PAC): an admittance
  M x'' + B x' + K x = F_meas - F_des along the approach axis u whose offset x moves the nominal
  palm position to p_nom - x·u; it feeds a joint tracker. :data:`MSD_ADMITTANCES` holds MSD1..MSD4.
- :class:`JointTrajectorySource`: the reference [q_d; v_d](t) from a trajectory kept in the
  context, so one diagram serves every primitive and episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.controllers import PidController
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.trajectories import PiecewisePolynomial

from systems.grab_strut.puma560 import GripperParameters, Puma560Parameters, palm_jacobian

FINGER_KP = (300.0, 300.0)
FINGER_KD = (8.0, 8.0)
"""The finger slides' servo gains (N/m, N·s/m), the same under every arm tracker."""


@dataclass(frozen=True)
class JointPDGains:
    """u = Kp (q_d - q) + Kd (v_d - v), per joint (arm: N·m/rad, N·m·s/rad; fingers: N/m, N·s/m).

    The arm's defaults place the PI's three closed-loop poles of each joint at -ω (triple) for
    a nominal joint inertia m_i (with the reflected rotor inertia): Kp = 3 ω² m, Kd = 3 ω m,
    Ki = ω³ m, with ω = 12 rad/s (joints 1-3, m = 4, 5, 1.2 kg·m²) and 15 rad/s (wrist,
    m = 0.2 kg·m²). The PD uses the same Kp and Kd (damping ratio 0.87).
    """

    kp: tuple[float, ...] = (1728.0, 2160.0, 518.4, 135.0, 135.0, 135.0, *FINGER_KP)
    kd: tuple[float, ...] = (144.0, 180.0, 43.2, 9.0, 9.0, 9.0, *FINGER_KD)


@dataclass(frozen=True)
class JointPIGains:
    """u = Kp e + Ki ∫e dt + Kd (v_d - v), e = q_d - q (Ki in N·m/(rad·s) or N/(m·s))."""

    kp: tuple[float, ...] = JointPDGains.kp
    ki: tuple[float, ...] = (6912.0, 8640.0, 2073.6, 675.0, 675.0, 675.0, 0.0, 0.0)
    kd: tuple[float, ...] = JointPDGains.kd


@dataclass(frozen=True)
class Admittance:
    """The PAC admittance M x'' + B x' + K x = F_meas - F_des (kg, N·s/m, N/m)."""

    mass: float
    damping: float
    stiffness: float


MSD_ADMITTANCES: dict[str, Admittance] = {
    "MSD1": Admittance(mass=1.0, damping=150.0, stiffness=250.0),
    "MSD2": Admittance(mass=1.0, damping=150.0, stiffness=1200.0),
    "MSD3": Admittance(mass=1.0, damping=150.0, stiffness=2200.0),
    "MSD4": Admittance(mass=1.0, damping=150.0, stiffness=5000.0),
}
"""e2's four parameter sets, of increasing stiffness K.

Against the nominal pad stiffness k = 5000 N/m the share of the position error the admittance
keeps, K / (K + k), is 0.05, 0.19, 0.31 and 0.50, and the share of the force-measurement error
the complement: MSD1 trusts the wrist sensor, MSD4 the sensor and the estimated pose equally.
M and B are common: in free space the admittance advances towards the strut at up to F_des / B
(6.7 cm/s at 10 N) with the time constant B / K (0.6 s for MSD1, 0.03 s for MSD4); against a
rigidly held pad the poles of M s² + B s + (K + k) are -56 and -94 /s (MSD1) to -75 ± 66j /s
(MSD4, damping ratio 0.75).

The damping is what lets every admittance settle within the grasp window: the force loop must
also reject the slow mode of the joint PI behind it (its integral removing the arm's deflection
under the contact load). With B = 400 N·s/m the soft admittances rang with that mode (MSD1 still
±0.5 N off its steady state 1.5 s after the approach); with B = 150 N·s/m MSD1..MSD3 are within
about 0.05 N of it 1.3 s after the approach (the default hold). MSD4, whose loop gain k / K is
the lowest, still carries about 0.1 N of the PI's residual deficit then.
"""


class JointPD(LeafSystem):
    """e1 PD tracker: actuation = Kp (q_d - q) + Kd (v_d - v). No gravity compensation.

    Ports: ``estimated_state``, ``desired_state`` in; ``actuation`` out.
    """

    def __init__(self, gains: JointPDGains) -> None:
        super().__init__()
        self._kp = np.asarray(gains.kp, dtype=float)
        self._kd = np.asarray(gains.kd, dtype=float)
        self._n = len(gains.kp)
        self._estimated = self.DeclareVectorInputPort("estimated_state", 2 * self._n)
        self._desired = self.DeclareVectorInputPort("desired_state", 2 * self._n)
        self._actuation = self.DeclareVectorOutputPort("actuation", self._n, self._calc_actuation)

    def get_actuation_output_port(self):
        """The ``actuation`` output (N·m, N)."""
        return self._actuation

    def start_bumpless(self, context, actuation: np.ndarray) -> None:
        """Nothing to set: PD has no state (its first output is its law's, a bump)."""

    def _calc_actuation(self, context, output) -> None:
        error = self._desired.Eval(context) - self._estimated.Eval(context)
        output.SetFromVector(self._kp * error[: self._n] + self._kd * error[self._n :])


class JointPI(PidController):
    """PI tracker with damping (e1 PI; also e5's position grasp and PAC's inner loop):
    actuation = Kp e + Ki z + Kd (v_d - v), ż = e = q_d - q. No gravity compensation.

    Exactly Drake's :class:`~pydrake.systems.controllers.PidController` (its integral state z,
    rad·s or m·s, and this law), which runs the law in C++ at every derivative evaluation.
    Ports: ``estimated_state``, ``desired_state`` in; PidController's ``control`` out, the
    actuation (:meth:`get_actuation_output_port`). Each primitive starts z with
    :meth:`start_bumpless`.
    """

    def __init__(self, gains: JointPIGains) -> None:
        self._kp = np.asarray(gains.kp, dtype=float)
        self._ki = np.asarray(gains.ki, dtype=float)
        self._kd = np.asarray(gains.kd, dtype=float)
        super().__init__(self._kp, self._ki, self._kd)
        self._n = len(gains.kp)

    def get_actuation_output_port(self):
        """The actuation output (N·m, N): PidController's ``control`` port."""
        return self.get_output_port_control()

    def start_bumpless(self, context, actuation: np.ndarray) -> None:
        """Initialise z so that the output continues ``actuation`` (the last applied one).

        Bumpless transfer: z = (u - Kp e - Kd (v_d - v)) / Ki on the joints with Ki > 0 (zero
        elsewhere), evaluated with the inputs already in ``context``. It uses no model of the arm,
        only the actuation that was being applied when this tracker takes over.
        """
        error = self.get_input_port_desired_state().Eval(
            context
        ) - self.get_input_port_estimated_state().Eval(context)
        position_error, velocity_error = error[: self._n], error[self._n :]
        integral = np.zeros(self._n)
        has_integral = self._ki > 0.0
        integral[has_integral] = (
            np.asarray(actuation)[has_integral]
            - self._kp[has_integral] * position_error[has_integral]
            - self._kd[has_integral] * velocity_error[has_integral]
        ) / self._ki[has_integral]
        context.get_mutable_continuous_state_vector().SetFromVector(integral)


@dataclass(frozen=True, eq=False)
class JointTrajectory:
    """A joint-space reference made of blocks of joints (e.g. the arm, the fingers), each a
    trajectory of positions q_d(t) held at its own ends with v_d = 0 there; the desired state is
    [q_d of every block; v_d of every block]."""

    blocks: tuple[PiecewisePolynomial, ...]

    @staticmethod
    def constant(q: np.ndarray) -> JointTrajectory:
        """Hold ``q`` forever."""
        return JointTrajectory((PiecewisePolynomial(np.asarray(q, float)[:, None]),))

    @cached_property
    def _spans(
        self,
    ) -> tuple[tuple[PiecewisePolynomial, float, float, slice, np.ndarray, np.ndarray, bool], ...]:
        """Per block: the trajectory, its start and end (s), its rows in q_d, its values held
        before the start and after the end, and whether it is constant (no motion inside)."""
        spans, row = [], 0
        for block in self.blocks:
            start, end = block.start_time(), block.end_time()
            rows = slice(row, row + block.rows())
            constant = (
                block.get_number_of_segments() == 1 and block.getSegmentPolynomialDegree(0) == 0
            )
            before = block.value(start)[:, 0] if math.isfinite(start) else block.value(0.0)[:, 0]
            after = block.value(end)[:, 0] if math.isfinite(end) else before
            spans.append((block, start, end, rows, before, after, constant))
            row += block.rows()
        return tuple(spans)

    def desired_state(self, t: float) -> np.ndarray:
        """[q_d; v_d] at time ``t`` (s)."""
        spans = self._spans
        size = spans[-1][3].stop
        state = np.zeros(2 * size)
        for block, start, end, rows, before, after, constant in spans:
            if constant:
                state[rows] = before
            elif start < t < end:
                state[rows] = block.value(t)[:, 0]
                state[rows.start + size : rows.stop + size] = block.EvalDerivative(t, 1)[:, 0]
            else:
                state[rows] = before if t <= start else after
        return state


class JointTrajectorySource(LeafSystem):
    """Output ``desired_state`` (2n) from the :class:`JointTrajectory` in its context."""

    def __init__(self, num_joints: int) -> None:
        super().__init__()
        self._trajectory_index = self.DeclareAbstractParameter(
            AbstractValue.Make(JointTrajectory.constant(np.zeros(num_joints)))
        )
        self.DeclareVectorOutputPort(
            "desired_state",
            2 * num_joints,
            self._calc_desired_state,
            prerequisites_of_calc={self.time_ticket(), self.all_parameters_ticket()},
        )

    def set_trajectory(self, context, trajectory: JointTrajectory) -> None:
        context.get_mutable_abstract_parameter(self._trajectory_index).set_value(trajectory)

    def _calc_desired_state(self, context, output) -> None:
        trajectory = context.get_abstract_parameter(self._trajectory_index).get_value()
        output.SetFromVector(trajectory.desired_state(context.get_time()))


class PositionAccommodationController(LeafSystem):
    """e2 PAC: an admittance along the approach axis that shifts the nominal joint reference.

    With x the admittance offset (m, positive = retreat) and u the approach axis (unit, world;
    the palm normal pointing into the strut),

        M x'' + B x' + K x = F_meas - F_des,   F_meas = -wrist_force·u  (compressive, N),

    and the commanded palm position is p_nom - x·u with the nominal orientation: the arm joints'
    reference becomes q_nom + J⁻¹[0; -x u] and v_nom + J⁻¹[0; -x' u], J the palm Jacobian at
    q_nom (the finger references pass through). In steady state, with a joint tracker that
    reaches its reference, an environment of stiffness k_env, a nominal penetration δ and a
    measurement bias b = F_meas - F_true, the force error is
    F - F_des = (K (k_env δ - F_des) - k_env b) / (K + k_env); for δ = b = 0 it is
    -K F_des / (K + k_env).

    Input ports: ``nominal_state`` (2n), ``wrist_force`` (3, N, world).
    Output port: ``desired_state`` (2n); it depends on the state and ``nominal_state`` only,
    which breaks the force feedback loop (no algebraic loop).
    Numeric parameter: [M, B, K, F_des, u_x, u_y, u_z]. Continuous state: [x, x'] (m, m/s).
    """

    def __init__(self, arm: Puma560Parameters, gripper: GripperParameters, num_joints: int) -> None:
        super().__init__()
        self._arm = arm
        self._gripper = gripper
        self._n = num_joints
        self._last_retreat: tuple[tuple[bytes, bytes], np.ndarray] | None = None
        self._nominal = self.DeclareVectorInputPort("nominal_state", 2 * num_joints)
        self._wrist_force = self.DeclareVectorInputPort("wrist_force", 3)
        first = MSD_ADMITTANCES["MSD1"]
        self._parameter_index = self.DeclareNumericParameter(
            BasicVector([first.mass, first.damping, first.stiffness, 0.0, 0.0, 0.0, -1.0])
        )
        self.DeclareContinuousState(2)
        self.DeclareVectorOutputPort(
            "desired_state",
            2 * num_joints,
            self._calc_desired_state,
            prerequisites_of_calc={
                self.all_state_ticket(),
                self.all_parameters_ticket(),
                self._nominal.ticket(),
            },
        )

    def configure(
        self, context, admittance: Admittance, desired_force: float, approach_axis: np.ndarray
    ) -> None:
        """Set the admittance, F_des (N) and u (world) in this system's ``context``."""
        axis = np.asarray(approach_axis, dtype=float)
        axis = axis / np.linalg.norm(axis)
        context.get_mutable_numeric_parameter(self._parameter_index).SetFromVector(
            [admittance.mass, admittance.damping, admittance.stiffness, desired_force, *axis]
        )

    def reset_offset(self, context) -> None:
        """x = x' = 0: the reference starts on the nominal."""
        context.get_mutable_continuous_state_vector().SetFromVector(np.zeros(2))

    def offset(self, context) -> tuple[float, float]:
        """(x, x'): the current retreat offset (m) and its rate (m/s)."""
        x, x_dot = context.get_continuous_state_vector().CopyToVector()
        return float(x), float(x_dot)

    def measured_force(self, context) -> float:
        """F_meas = -wrist_force·u (N)."""
        axis = context.get_numeric_parameter(self._parameter_index).get_value()[4:]
        return float(-self._wrist_force.Eval(context) @ axis)

    def _retreat_direction(self, q_nominal: np.ndarray, axis: np.ndarray) -> np.ndarray:
        """J⁻¹[0; -u] at ``q_nominal``: the arm joints' motion (rad) per metre of retreat x.

        The correction is linear in x, so one solve per nominal configuration serves both x and
        x'; the last one is kept, which spares the solve while the nominal reference holds (the
        whole of a grasp's hold phase). It depends on its arguments only, never on the context.
        """
        key = (q_nominal.tobytes(), axis.tobytes())
        if self._last_retreat is None or self._last_retreat[0] != key:
            jacobian = palm_jacobian(q_nominal, self._arm, self._gripper)
            twist = np.zeros(6)
            twist[3:] = -axis
            self._last_retreat = (key, np.linalg.solve(jacobian, twist))
        return self._last_retreat[1]

    def _calc_desired_state(self, context, output) -> None:
        nominal = self._nominal.Eval(context)
        axis = context.get_numeric_parameter(self._parameter_index).get_value()[4:]
        x, x_dot = context.get_continuous_state().CopyToVector().tolist()
        direction = self._retreat_direction(nominal[:6], axis)
        nominal[:6] += x * direction
        nominal[self._n : self._n + 6] += x_dot * direction
        output.SetFromVector(nominal)

    def DoCalcTimeDerivatives(self, context, derivatives) -> None:
        mass, damping, stiffness, desired_force, u0, u1, u2 = (
            context.get_numeric_parameter(self._parameter_index).get_value().tolist()
        )
        x, x_dot = context.get_continuous_state().CopyToVector().tolist()
        f0, f1, f2 = self._wrist_force.Eval(context).tolist()
        measured_force = -(f0 * u0 + f1 * u1 + f2 * u2)
        x_ddot = (measured_force - desired_force - damping * x_dot - stiffness * x) / mass
        derivatives.SetFromVector([x_dot, x_ddot])

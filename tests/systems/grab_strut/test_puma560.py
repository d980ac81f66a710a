"""The PUMA 560 model (systems.grab_strut.puma560): DH kinematics, the toolbox's gravity load, the
inertias Drake really uses."""

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RotationalInertia, SpatialInertia

from systems.grab_strut.puma560 import (
    PUMA560_LINKS,
    QN,
    GripperParameters,
    ManipulatorFluctuation,
    Puma560Parameters,
    add_puma560,
    complete_arm_handles,
    link_frames_in_world,
    palm_jacobian,
    palm_pose,
    sample_arm_dynamics,
)

pytestmark = pytest.mark.drake

ARM = Puma560Parameters()
GRIPPER = GripperParameters()
TOOLBOX_GRAVITY_AT_QN = np.array([0.0, 31.6399, 6.0351, 0.0, 0.0283, 0.0])
"""Corke's ``p560.gravload(qn)`` (N·m), printed to 4 decimals by the toolbox."""


@pytest.fixture(scope="module")
def arm_plant():
    plant = MultibodyPlant(0.0)
    handles = add_puma560(plant, ARM, GRIPPER)
    plant.Finalize()
    complete_arm_handles(plant, handles)
    return plant, handles


def _set_arm(plant, context, handles, q):
    positions = np.zeros(plant.num_positions())
    for joint, angle in zip(handles.arm_joints, q, strict=True):
        positions[joint.position_start()] = angle
    plant.SetPositions(context, positions)


def _elementary_dh_product(q):
    """The DH product built from elementary rotations and translations (independent of
    the scalar recursion of ``systems.grab_strut.puma560``)."""

    def rot_z(t):
        c, s = np.cos(t), np.sin(t)
        return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])

    def rot_x(t):
        c, s = np.cos(t), np.sin(t)
        return np.array([[1.0, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])

    def trans(x, z):
        m = np.eye(4)
        m[0, 3], m[2, 3] = x, z
        return m

    frames, frame = [], np.eye(4)
    for link, theta in zip(PUMA560_LINKS, q, strict=True):
        frame = frame @ rot_z(theta) @ trans(0.0, link.d) @ trans(link.a, 0.0) @ rot_x(link.alpha)
        frames.append(frame)
    return frames


def test_drake_forward_kinematics_equals_the_dh_product(arm_plant):
    plant, handles = arm_plant
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = rng.uniform(ARM.q_lower, ARM.q_upper)
        _set_arm(plant, context, handles, q)
        expected = _elementary_dh_product(q)
        numpy_frames = link_frames_in_world(q, ARM)[1:]
        for body, frame, numpy_frame in zip(handles.links, expected, numpy_frames, strict=True):
            drake_frame = plant.EvalBodyPoseInWorld(context, body).GetAsMatrix4()
            np.testing.assert_allclose(drake_frame, frame, atol=1e-12)
            np.testing.assert_allclose(numpy_frame, frame, atol=1e-12)


def test_palm_pose_and_jacobian_match_drake(arm_plant):
    from pydrake.multibody.tree import JacobianWrtVariable

    plant, handles = arm_plant
    context = plant.CreateDefaultContext()
    q = np.array([0.3, 0.7, -2.9, 0.4, -0.8, 1.2])
    _set_arm(plant, context, handles, q)
    palm_in_tool = np.array([0.0, 0.0, GRIPPER.tool_length])
    X_WT = plant.EvalBodyPoseInWorld(context, handles.tool)
    np.testing.assert_allclose(
        palm_pose(q, ARM, GRIPPER)[:3, 3], X_WT.multiply(palm_in_tool), atol=1e-12
    )
    jacobian = plant.CalcJacobianSpatialVelocity(
        context,
        JacobianWrtVariable.kV,
        handles.tool.body_frame(),
        palm_in_tool,
        plant.world_frame(),
        plant.world_frame(),
    )
    columns = [joint.velocity_start() for joint in handles.arm_joints]
    np.testing.assert_allclose(palm_jacobian(q, ARM, GRIPPER), jacobian[:, columns], atol=1e-12)


def test_gravity_load_at_qn_is_the_toolboxs(arm_plant):
    """The bare arm (gripper masses zeroed) holds qn with the toolbox's torques (4 decimals)."""
    plant, handles = arm_plant
    context = plant.CreateDefaultContext()
    for body in [handles.tool, *handles.fingers]:
        body.SetSpatialInertiaInBodyFrame(context, SpatialInertia.Zero())
    _set_arm(plant, context, handles, QN)
    gravity = plant.CalcGravityGeneralizedForces(context)
    load = -np.array([gravity[j.velocity_start()] for j in handles.arm_joints])
    np.testing.assert_allclose(load, TOOLBOX_GRAVITY_AT_QN, atol=5e-4)


def test_drake_keeps_the_stated_inertias(arm_plant):
    """Armstrong's link-3 inertia is invalid; ours is valid and Drake uses it unchanged."""
    assert not RotationalInertia(0.066, 0.086, 0.0125).CouldBePhysicallyValid()
    plant, handles = arm_plant
    for body, link in zip(handles.links, PUMA560_LINKS, strict=True):
        inertia = body.default_spatial_inertia()
        assert inertia.get_mass() == pytest.approx(link.mass, rel=1e-12)
        np.testing.assert_allclose(inertia.get_com(), link.com, atol=1e-12)
        central = inertia.CalcRotationalInertia().ShiftToCenterOfMass(
            inertia.get_mass(), inertia.get_com()
        )
        np.testing.assert_allclose(
            central.CopyToFullMatrix3(), np.diag(link.inertia), rtol=1e-9, atol=1e-12
        )
    assert PUMA560_LINKS[2].inertia == (0.066, 0.086, 0.020)


def test_mass_matrix_includes_the_reflected_motor_inertia(arm_plant):
    plant, handles = arm_plant
    context = plant.CreateDefaultContext()
    _set_arm(plant, context, handles, QN)
    with_motors = plant.CalcMassMatrix(context)
    for joint in handles.arm_joints:
        plant.GetJointActuatorByName(joint.name()).SetRotorInertia(context, 0.0)
    without = plant.CalcMassMatrix(context)
    columns = [joint.velocity_start() for joint in handles.arm_joints]
    reflected = np.diag(with_motors - without)[columns]
    expected = [link.rotor_inertia * link.gear_ratio**2 for link in PUMA560_LINKS]
    np.testing.assert_allclose(reflected, expected, rtol=1e-9)


def test_arm_dynamics_fluctuation_stays_in_its_interval():
    fluctuation = ManipulatorFluctuation()
    rng = np.random.default_rng(5)
    for _ in range(200):
        sample = sample_arm_dynamics(rng, fluctuation)
        assert sample.link_mass_scale[0] == 1.0
        assert all(abs(s - 1) <= fluctuation.link_mass for s in sample.link_mass_scale)
        assert abs(sample.gripper_mass_scale - 1) <= fluctuation.gripper_mass
        assert all(abs(s - 1) <= fluctuation.joint_friction for s in sample.joint_friction_scale)

"""e2 PAC and e5 position grasps: steady-state forces against their analytic values."""

import math
from dataclasses import replace

import numpy as np
import pytest

from systems.grab_strut.contact import ContactStiffnessRange, sample_contact_stiffness
from systems.grab_strut.controllers import MSD_ADMITTANCES
from systems.grab_strut.puma560 import ArmDynamicsSample, palm_jacobian
from systems.grab_strut.scene import StrutPose
from systems.grab_strut.station import (
    GRASP_ALGORITHMS,
    Episode,
    EpisodeRandomness,
    GraspParameters,
    MoveParameters,
    StationParameters,
    build_station,
    grasp_palm_pose,
    offset_along_approach,
    sample_episode,
)

pytestmark = pytest.mark.drake

STRUT = StrutPose(0.55, -0.15, 0.315, np.pi / 2)
K_ENV = 5000.0
"""The stated pad stiffness of these tests (N/m)."""
LONG_HOLD = 4.0
"""s: long enough for the joint PI's slowest mode, so that the window measures the steady state."""
FORCE_TOLERANCE = 0.05
"""N: 0.5 % of F_des, the steady-state agreement required from the simulation."""


@pytest.fixture(scope="module")
def station():
    return build_station()


def _at_pregrasp(station, gripper_mass_scale=1.0, stiffness=K_ENV):
    state = station.start_episode(
        Episode(STRUT, ArmDynamicsSample(gripper_mass_scale=gripper_mass_scale), stiffness)
    )
    goal = offset_along_approach(
        grasp_palm_pose(STRUT, station.parameters.scene, station.palm_pose(state)), -0.05
    )
    move = station.move(state, station.plan_move(state, goal), "PI")
    assert move.success
    return move.state


@pytest.mark.parametrize("algorithm", list(MSD_ADMITTANCES))
def test_pac_steady_state_force_error_is_k_fdes_over_k_plus_kenv(station, algorithm):
    """Nominal on the strut's surface (no preload), exact sensor: F - F_des = -K F_des/(K + k)."""
    spec = GraspParameters(preload_stiffness=math.inf, hold_time=LONG_HOLD)
    result = station.grasp(_at_pregrasp(station), STRUT, algorithm, spec)
    stiffness = MSD_ADMITTANCES[algorithm].stiffness
    predicted = -stiffness * spec.desired_force / (stiffness + K_ENV)
    assert result.fault is None
    assert result.simulated_time == pytest.approx(spec.approach_time + spec.hold_time)
    assert result.force_error == pytest.approx(predicted, abs=FORCE_TOLERANCE)
    # The wrist sensor (nominal gripper mass) reads the contact force.
    assert result.measured_force == pytest.approx(result.mean_force, abs=FORCE_TOLERANCE)


def test_wrist_sensor_reads_the_contact_force_vector_at_rest(station):
    """Reaction of the wrist weld, rotated to the world, tool weight removed: it equals the
    pad's contact force once the arm has settled (exactly so at zero acceleration)."""
    spec = GraspParameters(hold_time=LONG_HOLD)
    result = station.grasp(_at_pregrasp(station), STRUT, "MSD3", spec)
    assert result.success
    arm_diagram = station.diagrams["PAC"]
    wrist = arm_diagram.sensor.GetOutputPort("wrist_force").Eval(
        arm_diagram.subsystem_context(arm_diagram.sensor)
    )
    contact = arm_diagram.contact.GetOutputPort("contact_force").Eval(
        arm_diagram.subsystem_context(arm_diagram.contact)
    )
    assert np.linalg.norm(contact) == pytest.approx(spec.desired_force, abs=2.0)
    np.testing.assert_allclose(wrist, contact, atol=0.01)


def test_preload_and_sensor_bias_enter_as_the_analytic_model_says(station):
    """Preload δ0 = F_des / 5000 N/m (the nominal stiffness) against the stiffest pad of the
    stated interval (5250 N/m), a gripper 10 % heavier than the sensor's tare (bias b = -0.1 m g):
    F - F_des = (K (k δ0 - F_des) - k b) / (K + k); the position grasp gives k δ0 - F_des."""
    stiffness = ContactStiffnessRange().stiffness_range[1]
    state = _at_pregrasp(station, gripper_mass_scale=1.1, stiffness=stiffness)
    spec = GraspParameters(hold_time=LONG_HOLD)
    bias = -0.1 * station.parameters.scene.gripper.subtree_mass * 9.81
    position_error = stiffness * station.preload_depth(spec) - spec.desired_force
    for algorithm in ("MSD2", "MSD4", "PI"):
        result = station.grasp(state, STRUT, algorithm, spec)
        if algorithm == "PI":
            predicted = position_error
        else:
            gain = MSD_ADMITTANCES[algorithm].stiffness
            predicted = (gain * position_error - stiffness * bias) / (gain + stiffness)
        assert result.force_error == pytest.approx(predicted, abs=FORCE_TOLERANCE), algorithm
        assert result.measured_force - result.mean_force == pytest.approx(bias, abs=0.02)


def test_in_the_default_window_the_admittances_have_settled_and_the_position_grasp_has_not(
    station,
):
    """e5 has no force loop: its force comes only as fast as the joint PI's integral removes the
    arm's deflection under the contact load, so at the end of the default window it is still
    short of its steady state, while the admittances' force loops have settled (MSD4, a position
    grasp for half, carries a little of the PI's deficit)."""
    state = _at_pregrasp(station)
    window, steady = GraspParameters(), GraspParameters(hold_time=LONG_HOLD)
    for algorithm, tolerance in (("MSD1", 0.05), ("MSD2", 0.05), ("MSD3", 0.05), ("MSD4", 0.15)):
        settled = station.grasp(state, STRUT, algorithm, steady).force_error
        in_window = station.grasp(state, STRUT, algorithm, window).force_error
        assert in_window == pytest.approx(settled, abs=tolerance), algorithm
    settled = station.grasp(state, STRUT, "PI", steady).force_error
    in_window = station.grasp(state, STRUT, "PI", window).force_error
    assert settled == pytest.approx(0.0, abs=FORCE_TOLERANCE)  # k = the nominal stiffness
    assert in_window < settled - 0.3


def test_a_lateral_pose_error_lowers_the_position_grasps_force(station):
    """Off the crest by e the pad meets the round strut lower and at a slant: with h = r + R - δ0
    the pad centre's height over the axis, depth = r + R - sqrt(e² + h²) and the position
    grasp's force along the approach axis is k·depth·h / sqrt(e² + h²)."""
    state = _at_pregrasp(station)
    spec = GraspParameters(hold_time=LONG_HOLD)
    scene = station.parameters.scene
    reach = scene.strut.radius + scene.gripper.pad_radius
    offset = 0.006
    estimate = StrutPose(STRUT.x + offset, STRUT.y, STRUT.z, STRUT.yaw)
    result = station.grasp(state, estimate, "PI", spec)
    height = reach - station.preload_depth(spec)
    distance = math.hypot(offset, height)
    predicted = K_ENV * (reach - distance) * height / distance
    assert result.mean_force == pytest.approx(predicted, abs=FORCE_TOLERANCE)
    assert result.mean_force < 0.8 * spec.desired_force


def test_a_missed_strut_is_a_failed_grasp_with_the_whole_force_missing(station):
    state = _at_pregrasp(station)
    estimate = StrutPose(STRUT.x + 0.05, STRUT.y, STRUT.z, STRUT.yaw)
    spec = GraspParameters()
    result = station.grasp(state, estimate, "MSD4", spec)
    assert result.fault is None and not result.success
    assert result.force_error == pytest.approx(-spec.desired_force, abs=1e-9)
    assert result.state.payload is None


def test_a_grasped_strut_is_carried_and_loads_the_next_move(station):
    """After a successful grasp the strut's weight W sags the PD-held palm by about
    J Kp⁻¹ Jᵀ W (W as a wrench at the palm)."""
    state = _at_pregrasp(station)
    grasp = station.grasp(state, STRUT, "MSD3")
    assert grasp.success, grasp.force_error
    payload = grasp.state.payload
    assert payload is not None
    lift = station.palm_pose(grasp.state)
    lift[2, 3] += 0.15
    plan = station.plan_move(grasp.state, lift)
    settle = MoveParameters(settle_time=3.0)
    carrying = station.move(grasp.state, plan, "PD", settle)
    empty = station.move(replace(grasp.state, payload=None), plan, "PD", settle)
    sag = station.palm_pose(carrying.state)[:3, 3] - station.palm_pose(empty.state)[:3, 3]

    scene = station.parameters.scene
    weight = np.array([0.0, 0.0, -scene.strut.mass * 9.81])
    palm = station.palm_pose(carrying.state)
    lever = palm[:3, :3] @ (payload.translation() - [0.0, 0.0, scene.gripper.tool_length])
    wrench = np.concatenate([np.cross(lever, weight), weight])
    jacobian = palm_jacobian(plan.joint_samples[-1], scene.arm, scene.gripper)
    kp = np.diag(station.parameters.pd_gains.kp[:6])
    predicted = (jacobian @ np.linalg.solve(kp, jacobian.T @ wrench))[3:]
    # Kp alone neglects the gravity stiffness ∂τ_g/∂q (about 8 % of it here): 15 % agreement.
    assert np.linalg.norm(sag - predicted) < 0.15 * np.linalg.norm(predicted)
    assert carrying.position_error > empty.position_error


def test_episodes_are_drawn_from_the_generator_and_the_stated_intervals():
    parameters = StationParameters()
    randomness = EpisodeRandomness()
    first = sample_episode(np.random.default_rng(42), parameters, randomness)
    again = sample_episode(np.random.default_rng(42), parameters, randomness)
    assert first == again
    contact = ContactStiffnessRange()
    rng = np.random.default_rng(1)
    draws = [sample_contact_stiffness(rng, contact) for _ in range(500)]
    assert contact.stiffness_range[0] <= min(draws) and max(draws) <= contact.stiffness_range[1]
    assert set(GRASP_ALGORITHMS) == {"MSD1", "MSD2", "MSD3", "MSD4", "PI"}

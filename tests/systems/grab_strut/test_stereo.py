"""The e3 stereo sensor (systems.grab_strut.stereo): geometry against pydrake, exactness without
noise, 1/N averaging, the Table 1 ordering by Monte Carlo, and the LeafSystem, a wrapper of the same
rig, against the fast path."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    GeometryInstance,
    MakeRenderEngineVtk,
    PerceptionProperties,
    RenderCameraCore,
    RenderEngineVtkParams,
    RenderLabel,
    SceneGraph,
    Sphere,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource
from pydrake.systems.sensors import RgbdSensor
from scipy import stats

from systems.grab_strut.primitive_specs import LIGHTS_OFF, LIGHTS_ON
from systems.grab_strut.stereo import StereoParams, StereoSensor, locate_strut, stereo_rig, yaw_of

pytestmark = pytest.mark.drake

PARAMS = StereoParams()
RIG = stereo_rig(PARAMS)


def _random_pose(rng: np.random.Generator) -> RigidTransform:
    """A strut near its nominal place: +-0.1 m, any yaw, a few degrees of tilt."""
    center = np.asarray(PARAMS.nominal_strut_center_W) + rng.uniform(-0.1, 0.1, size=3)
    roll, pitch = rng.uniform(-0.05, 0.05, size=2)
    return RigidTransform(RollPitchYaw(roll, pitch, rng.uniform(-np.pi, np.pi)), center)


def test_projection_matches_pydrake_camera_math() -> None:
    """Pixels = K (X_WC^-1 p) / z with K from CameraInfo, point by point through pydrake."""
    rng = np.random.default_rng(0)
    points_W = np.asarray(PARAMS.nominal_strut_center_W) + rng.uniform(-0.5, 0.5, size=(20, 3))
    pixels, depths = RIG.project(points_W)
    intrinsics = PARAMS.camera_info().intrinsic_matrix()
    for camera, X_WC in enumerate(PARAMS.camera_poses()):
        for index, point_W in enumerate(points_W):
            point_C = X_WC.inverse().multiply(point_W)
            expected = (intrinsics @ point_C)[:2] / point_C[2]
            np.testing.assert_allclose(pixels[camera, index], expected, atol=1e-9)
            assert depths[camera, index] == pytest.approx(point_C[2])


def test_camera_conventions() -> None:
    """Looking down: the strut centre at range 2 m, +x world to the right (+u), +y world up
    the image (-v), disparity f b / Z."""
    center = np.asarray(PARAMS.nominal_strut_center_W)
    pixels, depths = RIG.project(np.array([center, center + [0.1, 0.0, 0.0], center + [0, 0.1, 0]]))
    np.testing.assert_allclose(depths, PARAMS.range_m)
    disparity = pixels[0, 0, 0] - pixels[1, 0, 0]
    assert disparity == pytest.approx(PARAMS.focal_length_px * PARAMS.baseline_m / PARAMS.range_m)
    assert pixels[0, 1, 0] - pixels[0, 0, 0] == pytest.approx(800.0 * 0.1 / 2.0)
    assert pixels[0, 2, 1] - pixels[0, 0, 1] == pytest.approx(-800.0 * 0.1 / 2.0)


def test_projection_matches_drake_render() -> None:
    """Drake's VTK renderer, same CameraInfo and X_WC: the label-image centroid of a small
    sphere is its projected centre. Column c of a rendered image covers u in [c, c + 1)."""
    centers_W = np.array([[0.70, 0.10, 0.77], [0.45, -0.20, 0.90], [0.62, 0.05, 0.60]])
    builder = DiagramBuilder()
    scene_graph = builder.AddSystem(SceneGraph())
    scene_graph.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    source = scene_graph.RegisterSource("targets")
    for index, center in enumerate(centers_W):
        geometry = scene_graph.RegisterAnchoredGeometry(
            source, GeometryInstance(RigidTransform(center), Sphere(0.02), f"target{index}")
        )
        properties = PerceptionProperties()
        properties.AddProperty("label", "id", RenderLabel(index + 1))
        scene_graph.AssignRole(source, geometry, properties)
    core = RenderCameraCore("vtk", PARAMS.camera_info(), ClippingRange(0.1, 5.0), RigidTransform())
    sensors = []
    for X_WC in PARAMS.camera_poses():
        sensor = builder.AddSystem(
            RgbdSensor(
                scene_graph.world_frame_id(),
                X_WC,
                ColorRenderCamera(core, False),
                DepthRenderCamera(core, DepthRange(0.1, 5.0)),
            )
        )
        builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
        sensors.append(sensor)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    pixels, _ = RIG.project(centers_W)
    for camera, sensor in enumerate(sensors):
        labels = sensor.label_image_output_port().Eval(sensor.GetMyContextFromRoot(context))
        for index in range(len(centers_W)):
            rows, columns = np.nonzero(labels.data[:, :, 0] == index + 1)
            assert rows.size > 100
            centroid = np.array([columns.mean(), rows.mean()]) + 0.5
            np.testing.assert_allclose(centroid, pixels[camera, index], atol=0.1)


@pytest.mark.parametrize("seed", range(5))
def test_zero_noise_estimate_is_exact(seed: int) -> None:
    rng = np.random.default_rng(seed)
    X_WS = _random_pose(rng)
    pixels, _ = RIG.project(RIG.feature_points_W(X_WS))
    center, rotation = RIG.estimate(pixels)
    np.testing.assert_allclose(center, X_WS.translation(), atol=1e-9)
    np.testing.assert_allclose(rotation, X_WS.rotation().matrix(), atol=1e-9)
    noiseless = dataclasses.replace(PARAMS, sigma_px=(0.0, 0.0))
    measurement = locate_strut(X_WS, LIGHTS_OFF, "M0", rng, noiseless)
    assert measurement.success
    np.testing.assert_allclose(measurement.error_mm_mrad, 0.0, atol=1e-6)


def test_error_variance_falls_as_one_over_frames() -> None:
    """N * var(error | N) / var(error | 1) ~ F(n-1, n-1) for Gaussian errors (linearised
    sensor); accepted inside its central 99.8% interval, for the depth and the yaw error."""
    rng = np.random.default_rng(20)
    trials = 4000
    X_WS = PARAMS.nominal_strut_pose()
    single = RIG.monte_carlo_errors(X_WS, LIGHTS_ON, 1, trials, rng)
    low, high = stats.f(trials - 1, trials - 1).ppf([0.001, 0.999])
    for frames in (3, 5, 9):
        averaged = RIG.monte_carlo_errors(X_WS, LIGHTS_ON, frames, trials, rng)
        for component in (2, 3):  # z (mm), yaw (mrad)
            ratio = frames * averaged[:, component].var(ddof=1) / single[:, component].var(ddof=1)
            assert low < ratio < high, (frames, component, ratio)


def _wilson(successes: int, trials: int) -> tuple[float, float]:
    interval = stats.binomtest(successes, trials).proportion_ci(0.999, method="wilson")
    return interval.low, interval.high


def test_reliability_ordering_and_calibration_by_monte_carlo() -> None:
    """M1 beats M0 in both lights states, both are worse with lights off (non-overlapping
    99.9% Wilson intervals), and the values are the calibrated 0.86/0.94 and 0.69/0.81."""
    rng = np.random.default_rng(30)
    trials = 5000
    targets = {("M0", 0): 0.86, ("M1", 0): 0.94, ("M0", 1): 0.69, ("M1", 1): 0.81}
    intervals = {}
    for (algorithm, lights), target in targets.items():
        errors = RIG.monte_carlo_errors(
            PARAMS.nominal_strut_pose(), lights, PARAMS.frames(algorithm), trials, rng
        )
        successes = int(RIG.meets_spec(errors).sum())
        assert successes / trials == pytest.approx(target, abs=0.03)
        intervals[algorithm, lights] = _wilson(successes, trials)
    for lights in (LIGHTS_ON, LIGHTS_OFF):
        assert intervals["M1", lights][0] > intervals["M0", lights][1]
    for algorithm in ("M0", "M1"):
        assert intervals[algorithm, LIGHTS_ON][0] > intervals[algorithm, LIGHTS_OFF][1]


def test_reported_covariance_matches_the_spread_of_the_estimates() -> None:
    """The sensor's first-order covariance against the sample covariance of its errors."""
    rng = np.random.default_rng(40)
    X_WS = _random_pose(rng)
    measurement = locate_strut(X_WS, LIGHTS_OFF, "M1", rng)
    assert measurement.estimate is not None
    scale = np.diag([1e3, 1e3, 1e3, 1e3])  # m, rad -> mm, mrad
    reported = scale @ measurement.estimate.covariance @ scale
    errors = RIG.monte_carlo_errors(X_WS, LIGHTS_OFF, PARAMS.frames_m1, 20_000, rng)
    trials = errors.shape[0]
    low, high = stats.chi2(trials - 1).ppf([0.0005, 0.9995]) / (trials - 1)
    ratios = np.var(errors, axis=0, ddof=1) / np.diag(reported)
    # Sampling interval of a variance, widened by 1% for the linearisation.
    assert np.all((low - 0.01 < ratios) & (ratios < high + 0.01)), ratios


def test_measurement_reports_spec_and_cost() -> None:
    rng = np.random.default_rng(50)
    measurement = locate_strut(PARAMS.nominal_strut_pose(), LIGHTS_ON, "M1", rng)
    assert measurement.frames == 5
    assert measurement.cost == pytest.approx(0.5)
    assert measurement.success == (measurement.normalised_error <= 1.0)
    assert measurement.estimate is not None
    pose = measurement.estimate.pose()
    np.testing.assert_allclose(pose.translation(), measurement.estimate.center_W)
    assert measurement.estimate.yaw_rad == pytest.approx(float(yaw_of(pose.rotation().matrix())))


def test_strut_outside_the_images_is_a_fault() -> None:
    far_away = RigidTransform(np.array([5.0, 0.0, 0.77]))
    measurement = locate_strut(far_away, LIGHTS_ON, "M0", np.random.default_rng(0))
    assert not measurement.success
    assert measurement.estimate is None
    assert measurement.fault is not None


def test_invalid_algorithm_and_lights_state() -> None:
    with pytest.raises(ValueError, match="M0"):
        PARAMS.frames("M9")
    with pytest.raises(ValueError, match="lights"):
        PARAMS.sigma(2)
    with pytest.raises(ValueError, match="frames_m0"):
        StereoParams(frames_m0=0)


def _sensor_diagram(X_WS: RigidTransform, lights: int, seed: int):
    """A StereoSensor (M1) fed a constant strut pose and lights state: (sensor, simulator)."""
    builder = DiagramBuilder()
    sensor = builder.AddSystem(StereoSensor(PARAMS, "M1", np.random.default_rng(seed)))
    pose_source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(X_WS)))
    lights_source = builder.AddSystem(ConstantVectorSource([float(lights)]))
    builder.Connect(pose_source.get_output_port(), sensor.GetInputPort("X_WS"))
    builder.Connect(lights_source.get_output_port(), sensor.GetInputPort("lights"))
    return sensor, Simulator(builder.Build())


def test_leaf_system_matches_the_fast_path() -> None:
    """Same seed, same noise stream: after N frames the sensor's estimate is the fast path's,
    exactly; NaN before the first frame; no frame after the N-th."""
    X_WS = _random_pose(np.random.default_rng(60))
    sensor, simulator = _sensor_diagram(X_WS, LIGHTS_OFF, seed=61)
    context = sensor.GetMyContextFromRoot(simulator.get_mutable_context())
    assert np.all(np.isnan(sensor.GetOutputPort("pose_estimate").Eval(context)))

    simulator.AdvanceTo((sensor.frames + 3) * PARAMS.frame_period_s)
    assert sensor.GetOutputPort("frames_averaged").Eval(context)[0] == sensor.frames
    estimate = sensor.GetOutputPort("pose_estimate").Eval(context)
    covariance = sensor.GetOutputPort("pose_covariance").Eval(context).reshape(4, 4)

    reference = locate_strut(X_WS, LIGHTS_OFF, "M1", np.random.default_rng(61))
    assert reference.estimate is not None
    np.testing.assert_array_equal(estimate[:3], reference.estimate.center_W)
    assert estimate[3] == reference.estimate.yaw_rad
    np.testing.assert_allclose(covariance, reference.estimate.covariance, rtol=1e-12)


def test_leaf_system_estimates_from_the_frames_taken_so_far() -> None:
    """After k < N frames the estimate is the rig's from the mean of the first k frames' noise
    (the rig's noise model, drawn from the same Generator)."""
    X_WS = _random_pose(np.random.default_rng(62))
    sensor, simulator = _sensor_diagram(X_WS, LIGHTS_ON, seed=63)
    context = sensor.GetMyContextFromRoot(simulator.get_mutable_context())
    simulator.AdvanceTo(1.5 * PARAMS.frame_period_s)  # frames at t = 0 and one period
    assert sensor.GetOutputPort("frames_averaged").Eval(context)[0] == 2
    sigma = PARAMS.sigma(LIGHTS_ON)
    noise = RIG.frame_noise(sigma, 2, np.random.default_rng(63))
    ideal, depths = RIG.project(RIG.feature_points_W(X_WS))
    expected = RIG.pose_estimate(ideal + noise.mean(axis=0), depths, sigma**2 / 2)
    assert expected is not None
    estimate = sensor.GetOutputPort("pose_estimate").Eval(context)
    np.testing.assert_array_equal(estimate, [*expected.center_W, expected.yaw_rad])


def test_leaf_system_has_no_estimate_of_a_strut_out_of_view() -> None:
    sensor, simulator = _sensor_diagram(RigidTransform([5.0, 0.0, 0.77]), LIGHTS_ON, seed=0)
    context = sensor.GetMyContextFromRoot(simulator.get_mutable_context())
    simulator.AdvanceTo((sensor.frames + 1) * PARAMS.frame_period_s)
    assert sensor.GetOutputPort("frames_averaged").Eval(context)[0] == sensor.frames
    assert np.all(np.isnan(sensor.GetOutputPort("pose_estimate").Eval(context)))
    assert np.all(np.isnan(sensor.GetOutputPort("pose_covariance").Eval(context)))

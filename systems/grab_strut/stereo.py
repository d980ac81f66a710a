"""Event e3, locate-object: a fixed stereo pair in the ceiling estimates the strut's pose.

What is simulated (no rendering in the loop: the pinhole projection of ideal point features is
what a renderer would show of them, at a small fraction of its cost; see ``docs/drake-station.md``,
"The primitives"):

- **Cameras.** Two pinhole cameras in Drake's convention (camera frame C: x right, y down, z
  forward along the optical axis), intrinsics from pydrake ``CameraInfo(width, height, fov_y)``
  with ``fov_y = 2 atan(height / (2 f))`` (principal point (w/2 - 0.5, h/2 - 0.5) as CameraInfo
  sets it; pixel coordinates from the image's upper-left corner), poses ``X_WC`` as
  pydrake ``RigidTransform``. Both look straight down, their optical centres ``baseline_m`` apart
  along world x and ``range_m`` above the strut's nominal centre: a rectified pair.
- **Features.** Points of the strut in its frame S (origin at the centre, x along the axis, z
  normal to the table when the strut lies on it): the two end-face centres ``(+-L/2, 0, 0)`` and
  the silhouette (limb) points ``(s, +-r, 0)`` at ``silhouette_stations`` axial stations from end
  to end. Their centroid is the strut centre. Each feature is an ideal point; the matcher's
  correspondences are correct (left/right and feature identity); its error is pixel noise.
- **Frames.** In every frame each pixel coordinate of each feature in each camera gets i.i.d.
  Gaussian noise of standard deviation ``sigma_px[lights]`` (state 0 = lights on, 1 = off). The
  matcher works on the average of N frames, N = ``frames_m0`` (algorithm M0) or ``frames_m1``
  (M1), so the averaged coordinates carry sigma / sqrt(N). Cost ``cost_per_frame * N``.
- **Estimate.** Linear least-squares triangulation of each feature from its two averaged pixel
  positions, then the least-squares rigid registration (Kabsch) of the feature model onto the
  triangulated points: centre = their centroid, axis = the registered S x axis, yaw =
  ``atan2(axis_y, axis_x)`` in the world frame. The reported covariance of (x, y, z, yaw) is the
  first-order propagation of ``sigma^2 / N`` through this estimator (central differences of the
  estimator itself, evaluated at the estimate: the sensor does not know the truth).
- **Spec eps3** (paper: "error ... inside some tolerance interval [-eps3, eps3]"): a box on the
  error of the centre in world axes, ``|dx|, |dy| <= 2 mm``, ``|dz| <= eps3_position_mm[2]``, and
  on the yaw error, ``|dyaw| <= 17.5 mrad`` (1 deg); the yaw error is taken modulo pi (the strut
  is symmetric end to end). With this geometry depth (world z) is the weak direction, 9 to 13
  times worse than lateral (sigma_z = Z^2 sqrt(2) sigma / (f b sqrt(N M))), and the z bound is
  the one that binds; it is calibrated (5.0 mm) so that the reliabilities come close to Table 1's
  0.85 / 0.95 (lights on, M0 / M1) and 0.70 / 0.80 (lights off); the measured ones are in
  ``docs/results.md``. The x, y and yaw bounds are several standard deviations wide and almost
  never fail.

No Kalman filter: the paper's M0/M1 differ only in the number of frames the matcher averages,
and e3's spec must judge stereo alone (the rough prior is event e0's alternative). Fusing the
prior would blur that difference; sequential filtering of per-frame triangulations with a static
state is the frame average again.

Units: metres and radians in poses and covariances (SI, Drake's), millimetres and milliradians in
the error vector and the spec (the analysis' units). Randomness only from a numpy ``Generator``.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RigidBody
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, EventStatus, LeafSystem
from pydrake.systems.sensors import CameraInfo

# Pose-error components, in this order everywhere: centre error (world x, y, z) and yaw error.
ERROR_COMPONENTS = ("x_mm", "y_mm", "z_mm", "yaw_mrad")
# Central-difference step for the reported covariance (px); the estimator's curvature makes the
# truncation error ~(step / disparity)^2 ~ 1e-10 relative, far below anything that matters.
_JACOBIAN_STEP_PX = 1e-3


STEREO_ALGORITHMS: Mapping[str, str] = {"M0": "frames_m0", "M1": "frames_m1"}
"""e3's algorithms by name: the :class:`StereoParams` field holding the frames each averages (a new
algorithm adds its field and its line here; its cost is ``cost_per_frame`` times its frames)."""


@dataclass(frozen=True)
class StereoParams:
    """Geometry, noise, algorithms and spec of the e3 stereo sensor (see the module docstring).

    Lengths in metres unless the name says otherwise; ``nominal_strut_center_W`` in the world
    frame W (z up). The cameras are placed from the nominal strut pose: ``range_m`` above it,
    ``baseline_m`` apart along W x; move ``nominal_strut_center_W`` to move the whole rig.
    """

    image_width_px: int = 1280
    image_height_px: int = 960
    focal_length_px: float = 800.0
    baseline_m: float = 0.3
    # Distance from the cameras' optical centres down to the nominal strut centre.
    range_m: float = 2.0
    # The strut lying on the table: its nominal centre and yaw (the cameras are placed above it).
    nominal_strut_center_W: tuple[float, float, float] = (0.6, 0.0, 0.77)
    nominal_strut_yaw_rad: float = 0.0
    strut_radius_m: float = 0.02
    strut_length_m: float = 0.40
    silhouette_stations: int = 3
    # Per-frame pixel noise per lights state (0 = on, 1 = off), in pixels.
    sigma_px: tuple[float, float] = (0.71, 1.01)
    frames_m0: int = 3
    frames_m1: int = 5
    cost_per_frame: float = 0.1
    # eps3: half-widths of the error box (centre error in world x, y, z in mm; yaw error in mrad).
    eps3_position_mm: tuple[float, float, float] = (2.0, 2.0, 5.0)
    eps3_yaw_mrad: float = 17.5
    # Frame period of the LeafSystem (s).
    frame_period_s: float = 1.0 / 30.0

    def __post_init__(self) -> None:
        positive = {
            "image_width_px": self.image_width_px,
            "image_height_px": self.image_height_px,
            "focal_length_px": self.focal_length_px,
            "baseline_m": self.baseline_m,
            "range_m": self.range_m,
            "strut_radius_m": self.strut_radius_m,
            "strut_length_m": self.strut_length_m,
            **{field: getattr(self, field) for field in STEREO_ALGORITHMS.values()},
            "eps3_yaw_mrad": self.eps3_yaw_mrad,
            "frame_period_s": self.frame_period_s,
        }
        for name, value in positive.items():
            if not value > 0:
                raise ValueError(f"StereoParams.{name} must be positive, got {value!r}")
        if self.silhouette_stations < 2:
            raise ValueError("StereoParams.silhouette_stations must be at least 2")
        if len(self.sigma_px) != 2 or min(self.sigma_px) < 0:
            raise ValueError("StereoParams.sigma_px needs one non-negative sigma per lights state")
        if len(self.eps3_position_mm) != 3 or min(self.eps3_position_mm) <= 0:
            raise ValueError("StereoParams.eps3_position_mm needs three positive half-widths")

    @property
    def fov_y_rad(self) -> float:
        """Vertical field of view giving ``focal_length_px`` on ``image_height_px`` rows."""
        return float(2.0 * np.arctan(self.image_height_px / (2.0 * self.focal_length_px)))

    def camera_info(self) -> CameraInfo:
        """The cameras' intrinsics (both cameras are identical)."""
        return CameraInfo(self.image_width_px, self.image_height_px, self.fov_y_rad)

    def camera_poses(self) -> tuple[RigidTransform, RigidTransform]:
        """``X_WC`` of the left and right cameras: looking down (C z = -W z, C x = W x)."""
        looking_down = RotationMatrix(np.diag([1.0, -1.0, -1.0]))
        rig_center = np.asarray(self.nominal_strut_center_W) + np.array([0.0, 0.0, self.range_m])
        half_baseline = np.array([0.5 * self.baseline_m, 0.0, 0.0])
        return (
            RigidTransform(looking_down, rig_center - half_baseline),
            RigidTransform(looking_down, rig_center + half_baseline),
        )

    def nominal_strut_pose(self) -> RigidTransform:
        """``X_WS`` of the strut at its nominal place, lying on the table."""
        return RigidTransform(
            RotationMatrix.MakeZRotation(self.nominal_strut_yaw_rad),
            np.asarray(self.nominal_strut_center_W, dtype=float),
        )

    def feature_points_S(self) -> np.ndarray:
        """Feature points in the strut frame S, ``(M, 3)`` in metres, centroid at the origin."""
        half_length = 0.5 * self.strut_length_m
        ends = np.array([[-half_length, 0.0, 0.0], [half_length, 0.0, 0.0]])
        stations = np.linspace(-half_length, half_length, self.silhouette_stations)
        limbs = [[s, side * self.strut_radius_m, 0.0] for s in stations for side in (1.0, -1.0)]
        return np.vstack([ends, np.asarray(limbs)])

    def frames(self, algorithm: str) -> int:
        """Frames averaged by ``algorithm`` (a name of :data:`STEREO_ALGORITHMS`)."""
        if algorithm not in STEREO_ALGORITHMS:
            known = ", ".join(repr(name) for name in STEREO_ALGORITHMS)
            raise ValueError(f"unknown stereo algorithm {algorithm!r}; expected one of {known}")
        return getattr(self, STEREO_ALGORITHMS[algorithm])

    def cost(self, algorithm: str) -> float:
        """The paper's cost C of ``algorithm``: proportional to the frames it averages."""
        return self.cost_per_frame * self.frames(algorithm)

    def sigma(self, lights: int) -> float:
        """Per-frame pixel noise standard deviation (px) in lights state ``lights``, an index of
        ``sigma_px`` (the environment's states,
        :data:`systems.grab_strut.primitive_specs.LIGHTS_STATES`)."""
        if lights not in range(len(self.sigma_px)):
            raise ValueError(f"lights state must be 0 (on) or 1 (off), got {lights!r}")
        return float(self.sigma_px[lights])

    def spec_half_widths(self) -> np.ndarray:
        """eps3 as half-widths of the error box, ``(4,)`` in (mm, mm, mm, mrad)."""
        return np.array([*self.eps3_position_mm, self.eps3_yaw_mrad], dtype=float)


@dataclass(frozen=True)
class StrutPoseEstimate:
    """A stereo estimate of the strut pose, in the world frame W (SI units).

    ``center_W`` (m) and ``axis_W`` (unit vector along the strut, sign from the feature model);
    ``yaw_rad`` = ``atan2(axis_y, axis_x)``; ``covariance`` is the 4x4 first-order covariance of
    (x, y, z [m], yaw [rad]).
    """

    center_W: np.ndarray
    axis_W: np.ndarray
    yaw_rad: float
    covariance: np.ndarray

    def pose(self) -> RigidTransform:
        """``X_WS`` for a strut lying on the table: rotation about world z by the yaw."""
        return RigidTransform(RotationMatrix.MakeZRotation(self.yaw_rad), self.center_W)


@dataclass(frozen=True)
class StereoMeasurement:
    """The outcome of one e3 execution.

    ``error_mm_mrad``: estimate minus truth, ``(4,)`` in (mm, mm, mm, mrad) (see
    ``ERROR_COMPONENTS``); ``normalised_error`` = ``max_i |error_i| / eps3_i`` (<= 1 meets the
    spec); ``success`` is the paper's z. ``fault`` names why no estimate exists (a feature outside
    an image), in which case ``estimate`` is None and the errors are NaN.
    """

    estimate: StrutPoseEstimate | None
    error_mm_mrad: np.ndarray
    normalised_error: float
    success: bool
    frames: int
    cost: float
    fault: str | None = None


class StereoRig:
    """The two cameras and the strut feature model, with the vectorised measurement pipeline.

    Arrays of pixel coordinates have shape ``(..., 2, M, 2)``: camera (left, right), feature,
    (u, v) in pixels. Arrays of points have shape ``(..., M, 3)`` in the world frame (m).
    """

    def __init__(self, params: StereoParams) -> None:
        self.params = params
        self.camera_info = params.camera_info()
        self.intrinsics = np.asarray(self.camera_info.intrinsic_matrix())
        self.X_WC = params.camera_poses()
        X_CW = [pose.inverse() for pose in self.X_WC]
        self._R_CW = np.stack([pose.rotation().matrix() for pose in X_CW])
        self._p_CW = np.stack([pose.translation() for pose in X_CW])
        # Projection matrices P = K [R_CW | p_CW], (2, 3, 4).
        self.projection_matrices = np.einsum(
            "ij,cjk->cik", self.intrinsics, np.concatenate([self._R_CW, self._p_CW[:, :, None]], 2)
        )
        self.features_S = params.feature_points_S()

    @property
    def feature_count(self) -> int:
        """M, the number of strut feature points."""
        return self.features_S.shape[0]

    def feature_points_W(self, X_WS: RigidTransform) -> np.ndarray:
        """The features at strut pose ``X_WS``, ``(M, 3)`` in W."""
        return X_WS.multiply(self.features_S.T).T

    def project(self, points_W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pinhole projection: pixels ``(..., 2, M, 2)``, depths ``(..., 2, M)`` along C z (m)."""
        points_C = np.einsum("cij,...mj->...cmi", self._R_CW, points_W) + self._p_CW[:, None, :]
        depths = points_C[..., 2]
        homogeneous = np.einsum("ij,...j->...i", self.intrinsics, points_C)
        return homogeneous[..., :2] / depths[..., None], depths

    def in_view(self, pixels: np.ndarray, depths: np.ndarray) -> np.ndarray:
        """True where every feature is in front of both cameras and inside both images."""
        width, height = self.camera_info.width(), self.camera_info.height()
        u, v = pixels[..., 0], pixels[..., 1]
        # Pixel coordinates have their origin at the image's upper-left corner: the image spans
        # [0, width] x [0, height] (Drake's renderer draws column c over u in [c, c + 1)).
        visible = (depths > 0) & (u >= 0) & (u <= width) & (v >= 0) & (v <= height)
        return visible.all(axis=(-2, -1))

    def triangulate(self, pixels: np.ndarray) -> np.ndarray:
        """Linear least-squares triangulation of every feature, ``(..., M, 3)`` in W (m).

        Each camera gives two linear equations ``(u P_3 - P_1) X = 0``, ``(v P_3 - P_2) X = 0`` in
        the homogeneous point; the four equations are solved for the inhomogeneous point by
        least squares. Exact for noise-free pixels. The equations' scale is the point's depth in
        each camera, equal in both for this downward-looking rectified pair, so this is also the
        reprojection least-squares solution to first order.
        """
        rows_uv = (
            pixels[..., :, None] * self.projection_matrices[:, None, 2:3, :]
            - self.projection_matrices[:, None, :2, :]
        )  # (..., 2, M, 2, 4): camera, feature, equation, homogeneous column
        equations = np.moveaxis(rows_uv, -4, -3).reshape(
            *pixels.shape[:-3], self.feature_count, 4, 4
        )
        matrix, rhs = equations[..., :3], -equations[..., 3:]
        transposed = np.swapaxes(matrix, -1, -2)
        return np.linalg.solve(transposed @ matrix, transposed @ rhs)[..., 0]

    def register(self, points_W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Kabsch registration of the feature model onto ``points_W``: ``(center, R_WS)``."""
        center = points_W.mean(axis=-2)
        cross_covariance = np.einsum(
            "mi,...mj->...ij", self.features_S, points_W - center[..., None, :]
        )
        u, _, vt = np.linalg.svd(cross_covariance)
        v = np.swapaxes(vt, -1, -2)
        reflection_fix = np.sign(np.linalg.det(v @ np.swapaxes(u, -1, -2)))
        v[..., :, 2] *= reflection_fix[..., None]
        return center, v @ np.swapaxes(u, -1, -2)

    def estimate(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Triangulate and register: centre ``(..., 3)`` (m) and ``R_WS`` ``(..., 3, 3)``."""
        return self.register(self.triangulate(pixels))

    def estimate_covariance(
        self, center: np.ndarray, R_WS: np.ndarray, pixel_variance: float
    ) -> np.ndarray:
        """First-order covariance (4x4; m, rad) of the (centre, yaw) estimated at a pose.

        ``pixel_variance`` (px^2) is that of each averaged pixel coordinate (sigma^2 / N). The
        Jacobian of (centre, yaw) with respect to the pixels is taken by central differences of
        :meth:`estimate` at the noise-free pixels of the pose (``center``, ``R_WS``), all
        perturbations in one batch.
        """
        ideal, _ = self.project(center + self.features_S @ R_WS.T)
        count = ideal.size
        steps = _JACOBIAN_STEP_PX * np.eye(count).reshape(count, *ideal.shape)
        centers, rotations = self.estimate(np.concatenate([ideal + steps, ideal - steps]))
        yaws = yaw_of(rotations)
        d_center = (centers[:count] - centers[count:]) / (2 * _JACOBIAN_STEP_PX)
        d_yaw = _wrap_half_turn(yaws[:count] - yaws[count:]) / (2 * _JACOBIAN_STEP_PX)
        jacobian = np.vstack([d_center.T, d_yaw[None, :]])  # (4, 4M)
        return pixel_variance * jacobian @ jacobian.T

    def pose_error(self, center: np.ndarray, yaw: np.ndarray, X_WS: RigidTransform) -> np.ndarray:
        """Estimate minus truth, ``(..., 4)`` in (mm, mm, mm, mrad); yaw modulo pi."""
        true_axis = X_WS.rotation().matrix()[:, 0]
        true_yaw = np.arctan2(true_axis[1], true_axis[0])
        position_mm = 1e3 * (center - X_WS.translation())
        yaw_mrad = 1e3 * _wrap_half_turn(yaw - true_yaw)
        return np.concatenate([position_mm, np.asarray(yaw_mrad)[..., None]], axis=-1)

    def meets_spec(self, error_mm_mrad: np.ndarray) -> np.ndarray:
        """eps3: True where every error component is within its half-width (NaN fails)."""
        return np.all(np.abs(error_mm_mrad) <= self.params.spec_half_widths(), axis=-1)

    def frame_noise(
        self,
        sigma_px: float,
        frames: int,
        rng: np.random.Generator,
        trials: tuple[int, ...] = (),
    ) -> np.ndarray:
        """The noise model: the pixel noise of ``frames`` frames, ``(*trials, frames, 2, M, 2)``.

        Every frame draws fresh i.i.d. Gaussian noise of ``sigma_px`` (px) for every coordinate
        of every feature in both cameras, in this order from ``rng``.
        """
        return rng.normal(0.0, sigma_px, size=(*trials, frames, 2, self.feature_count, 2))

    def averaged_pixels(
        self,
        X_WS: RigidTransform,
        sigma_px: float,
        frames: int,
        rng: np.random.Generator,
        trials: tuple[int, ...] = (),
    ) -> tuple[np.ndarray, np.ndarray]:
        """Average of ``frames`` noisy frames: pixels ``(*trials, 2, M, 2)`` and depths ``(2, M)``.

        The ideal pixels of ``X_WS`` plus the mean of :meth:`frame_noise`: what the matcher sees.
        """
        ideal, depths = self.project(self.feature_points_W(X_WS))
        noise = self.frame_noise(sigma_px, frames, rng, trials)
        return ideal + noise.mean(axis=-4), depths

    def pose_estimate(
        self, pixels: np.ndarray, depths: np.ndarray, pixel_variance: float
    ) -> StrutPoseEstimate | None:
        """The matcher's estimate from averaged pixels ``(2, M, 2)`` (None when a feature is out
        of an image, ``depths`` ``(2, M)`` in m): triangulation, registration, yaw and the
        first-order covariance for ``pixel_variance`` (px^2) per averaged coordinate."""
        if not self.in_view(pixels, depths):
            return None
        center, rotation = self.estimate(pixels)
        return StrutPoseEstimate(
            center_W=center,
            axis_W=rotation[:, 0],
            yaw_rad=float(yaw_of(rotation)),
            covariance=self.estimate_covariance(center, rotation, pixel_variance),
        )

    def monte_carlo_errors(
        self, X_WS: RigidTransform, lights: int, frames: int, trials: int, rng: np.random.Generator
    ) -> np.ndarray:
        """Pose errors of ``trials`` independent executions, ``(trials, 4)`` in (mm, mm, mm, mrad).

        Vectorised version of :func:`locate_strut` for a fixed true pose (same noise model, same
        estimator; no covariance). NaN rows where a feature leaves an image.
        """
        pixels, depths = self.averaged_pixels(
            X_WS, self.params.sigma(lights), frames, rng, (trials,)
        )
        center, rotation = self.estimate(pixels)
        errors = self.pose_error(center, yaw_of(rotation), X_WS)
        errors[~self.in_view(pixels, depths[None])] = np.nan
        return errors


@functools.lru_cache(maxsize=8)
def stereo_rig(params: StereoParams) -> StereoRig:
    """The (cached) rig of ``params``."""
    return StereoRig(params)


def locate_strut(
    X_WS: RigidTransform,
    lights: int,
    algorithm: str,
    rng: np.random.Generator,
    params: StereoParams | None = None,
) -> StereoMeasurement:
    """Run e3 once (the fast path): N noisy frames, average, triangulate, register, judge eps3.

    ``X_WS`` is the true strut pose, ``lights`` 0 (on) or 1 (off), ``algorithm`` "M0" or "M1".
    About 0.3 ms a call, covariance included.
    """
    params = StereoParams() if params is None else params
    rig = stereo_rig(params)
    frames = params.frames(algorithm)
    sigma = params.sigma(lights)
    pixels, depths = rig.averaged_pixels(X_WS, sigma, frames, rng)
    cost = params.cost(algorithm)
    estimate = rig.pose_estimate(pixels, depths, sigma**2 / frames)
    if estimate is None:
        return StereoMeasurement(
            estimate=None,
            error_mm_mrad=np.full(len(ERROR_COMPONENTS), np.nan),
            normalised_error=float("nan"),
            success=False,
            frames=frames,
            cost=cost,
            fault="a strut feature is outside a camera image",
        )
    error = rig.pose_error(estimate.center_W, estimate.yaw_rad, X_WS)
    return StereoMeasurement(
        estimate=estimate,
        error_mm_mrad=error,
        normalised_error=float(np.max(np.abs(error) / params.spec_half_widths())),
        success=bool(rig.meets_spec(error)),
        frames=frames,
        cost=cost,
    )


class StereoSensor(LeafSystem):
    """The e3 sensor as a Drake system: a thin wrapper over :class:`StereoRig`, one frame per
    period, its estimate the rig's from the average of the frames taken so far.

    Input ports:
      - ``X_WS`` (abstract ``RigidTransform``): the strut's true pose in W.
      - ``lights`` (vector, 1): 0 = on, 1 = off (rounded), read at every frame.
    Output ports (NaN until the first frame, and while a feature is outside an image):
      - ``pose_estimate`` (vector, 4): centre x, y, z (m) and yaw (rad) in W.
      - ``pose_covariance`` (vector, 16): its 4x4 covariance, row-major (m^2, m rad, rad^2).
      - ``frames_averaged`` (vector, 1): frames taken so far (stops at the algorithm's N).

    A frame is taken at every ``frame_period_s`` from t = 0 until N frames are averaged: its noise
    is :meth:`StereoRig.frame_noise`, and the estimate is :meth:`StereoRig.pose_estimate` of the
    ideal pixels plus the noise's running mean, both kept in the discrete state (with the frame
    count and the sum of the frames' noise variances, so that a lights change mid-acquisition is
    accounted for). With the same Generator the N-th frame's estimate is :func:`locate_strut`'s.
    Noise comes from ``rng`` (held by the system: the same system in two contexts shares it).
    """

    def __init__(self, params: StereoParams, algorithm: str, rng: np.random.Generator) -> None:
        super().__init__()
        self._rig = stereo_rig(params)
        self._frames = params.frames(algorithm)
        self._rng = rng
        self._params = params
        self._pixel_count = 4 * self._rig.feature_count
        self._true_pose_port = self.DeclareAbstractInputPort(
            "X_WS", AbstractValue.Make(RigidTransform())
        )
        self._lights_port = self.DeclareVectorInputPort("lights", 1)
        # [noise sum (4M), frames taken, sum of per-frame noise variances (px^2),
        #  estimate (4), covariance (16)]
        self._state_index = self.DeclareDiscreteState(
            np.concatenate([np.zeros(self._pixel_count + 2), np.full(_ESTIMATE_SIZE, np.nan)])
        )
        self.DeclarePeriodicDiscreteUpdateEvent(params.frame_period_s, 0.0, self._take_frame)
        only_state = {self.xd_ticket()}
        estimate_at = self._pixel_count + 2
        for name, start, size in (
            ("frames_averaged", self._pixel_count, 1),
            ("pose_estimate", estimate_at, 4),
            ("pose_covariance", estimate_at + 4, 16),
        ):
            self.DeclareVectorOutputPort(
                name,
                size,
                functools.partial(self._copy_state, start=start, size=size),
                prerequisites_of_calc=only_state,
            )

    @property
    def frames(self) -> int:
        """N, the frames this sensor's algorithm averages."""
        return self._frames

    def _take_frame(self, context: Context, discrete_state: DiscreteValues) -> EventStatus:
        state = context.get_discrete_state(self._state_index).get_value().copy()
        count = self._pixel_count
        if state[count] >= self._frames:
            return EventStatus.DidNothing()
        lights = int(round(float(self._lights_port.Eval(context)[0])))
        sigma = self._params.sigma(lights)
        state[:count] += self._rig.frame_noise(sigma, 1, self._rng)[0].ravel()
        state[count] += 1
        state[count + 1] += sigma**2
        frames = state[count]
        ideal, depths = self._rig.project(
            self._rig.feature_points_W(self._true_pose_port.Eval(context))
        )
        pixels = ideal + state[:count].reshape(ideal.shape) / frames
        estimate = self._rig.pose_estimate(pixels, depths, state[count + 1] / frames**2)
        state[count + 2 :] = (
            np.nan
            if estimate is None
            else np.concatenate(
                [estimate.center_W, [estimate.yaw_rad], estimate.covariance.ravel()]
            )
        )
        discrete_state.set_value(self._state_index, state)
        return EventStatus.Succeeded()

    def _copy_state(self, context: Context, output: BasicVector, start: int, size: int) -> None:
        state = context.get_discrete_state(self._state_index).get_value()
        output.SetFromVector(state[start : start + size])


_ESTIMATE_SIZE = 4 + 16
"""The sensor's estimate (x, y, z, yaw) and its 4x4 covariance, as kept in its state."""


class StereoCameras(LeafSystem):
    """e3's two ceiling cameras as a Drake system: the image of the strut's point features in
    both cameras, as a renderer would show them (no pixel noise: the matcher's frame noise is the
    algorithm's, :meth:`StereoRig.frame_noise`, added by :func:`locate_strut` and
    :class:`StereoSensor`).

    Input port ``body_poses`` (abstract, the plant's body poses in W); output port ``image``
    (vector, 4 M): the pixel coordinates (u, v; px from the image's upper-left corner) of the M
    features in the left then the right camera, ``(2, M, 2)`` row-major.
    """

    def __init__(self, params: StereoParams, plant: MultibodyPlant, strut: RigidBody) -> None:
        super().__init__()
        self._rig = stereo_rig(params)
        self._strut = int(strut.index())
        self._poses = self.DeclareAbstractInputPort(
            "body_poses", plant.get_body_poses_output_port().Allocate()
        )
        self.DeclareVectorOutputPort("image", 4 * self._rig.feature_count, self._calc_image)

    def _calc_image(self, context: Context, output: BasicVector) -> None:
        X_WB = self._poses.Eval(context)[self._strut]
        pixels, _ = self._rig.project(self._rig.feature_points_W(X_WB.multiply(_STEREO_FROM_BODY)))
        output.SetFromVector(pixels.ravel())


_STEREO_FROM_BODY = RigidTransform(RotationMatrix.MakeYRotation(-np.pi / 2))
"""X_BS: the stereo convention's strut frame S (axis along x_S) in the strut body's frame B
(axis along z_B, :meth:`systems.grab_strut.scene.StrutPose.transform`)."""


def yaw_of(R_WS: np.ndarray) -> np.ndarray:
    """Yaw (rad) of the strut axis (the S x column of ``R_WS`` ``(..., 3, 3)``) in W."""
    return np.arctan2(R_WS[..., 1, 0], R_WS[..., 0, 0])


def _wrap_half_turn(angle: np.ndarray) -> np.ndarray:
    """Wrap an angle difference to [-pi/2, pi/2) (rad): an axis is defined modulo pi."""
    return np.mod(np.asarray(angle) + 0.5 * np.pi, np.pi) - 0.5 * np.pi

"""Model-based reliability of e3 (locate-object, stereo M0/M1), from ``StereoParams`` alone.

Reliability is ``R = P(error in eps3)``, the error being (centre x, y, z in mm, yaw in mrad) of
the estimate of :mod:`systems.grab_strut.stereo`; eps3 is the box ``|error_i| <= eps3_i``. Nothing
here reads Table 1: only the camera geometry, the strut's feature model, the pixel noise and N.

Assumptions of the model (each is a property of the simulated sensor, checked by the tests
against its Monte Carlo):

1. Pixel noise is Gaussian, zero mean, i.i.d. over coordinates, features, cameras and frames;
   the matcher averages N frames, so each averaged coordinate has variance ``sigma^2 / N``.
2. Correspondences are correct and features are ideal points (the sensor's own idealisation).
3. The estimator (triangulation, then least-squares rigid registration) is replaced by its
   first-order expansion at the true pose, so the error is Gaussian with covariance
   ``(sigma^2 / N) G G^T``. ``G = J_pose J_tri``: ``J_tri`` per feature is the Jacobian of the
   triangulated point with respect to its four pixel coordinates, ``(A^T A)^-1 A^T`` with ``A``
   the 4x3 Jacobian of the two projections (Hartley & Zisserman's back-propagation; the linear
   triangulation has this first order here because the feature's depth is the same in both
   downward-looking cameras); ``J_pose`` is the linearised registration, centre = mean of the
   points, rotation ``dtheta = H^-1 sum_i q_i x dp_i`` with ``H = sum_i (|q_i|^2 I - q_i q_i^T)``,
   ``q_i`` the feature offsets from the centre. The first-order error is unbiased; the neglected
   terms are of relative size sigma / disparity ~ 1e-3 at 2 m (the analysis notes measured the
   linearised covariance within 1.1 % of the exact one).
4. "Point" reliability is at one true pose (the nominal one unless given); the reliability seen
   over randomised strut poses is the mean of point reliabilities over those poses.

Three numbers per (algorithm, lights state):

- ``gaussian``: the exact probability of the box under assumption 3 (multivariate normal cdf);
- ``chebyshev``: the generalised Chebyshev SDP lower bound, valid for every error law with that
  mean (zero) and covariance, i.e. without assumption 1's Gaussianity;
- ``markov``: ``1 - sum_i var_i / eps3_i^2``, Markov's bound on the ellipsoid inscribed in the
  box (the union of per-axis Chebyshev bounds), closed form and weaker than the SDP.

The distribution-free bounds are **vacuous or nearly so here**: with depth dominating, the box is
close to a 1-D interval of k = eps3_z / sigma_z = 1.0 to 1.9 standard deviations, where a
two-sided Chebyshev bound 1 - 1/k^2 is 0.07 to 0.72. At the nominal pose (diagonal covariance)
the SDP gives exactly the union bound: 0.47 / 0.68 (lights on, M0 / M1) and 0 / 0.36 (off),
against Gaussian values 0.86 / 0.94 and 0.70 / 0.82. Bounds of this kind are informative only for
R above about 0.9 (k above about 3); certifying R >= 0.95 without the Gaussian assumption takes
32 frames with lights on and 65 with lights off, against 6 and 11 for the Gaussian model.

All work is in millimetres and milliradians (CLARABEL fails on badly scaled metre data).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform

from analysis.bounds import (
    ChebyshevBound,
    chebyshev_box_bound,
    gaussian_box_probability,
    markov_ball_bound,
)
from systems.grab_strut.primitive_specs import LIGHTS_STATES, STEREO
from systems.grab_strut.stereo import StereoParams, stereo_rig

ALGORITHMS = STEREO.algorithms
_MM_PER_M = 1e3
_MRAD_PER_RAD = 1e3


@dataclass(frozen=True)
class StereoReliability:
    """Model-based reliability of e3 with ``frames`` averaged frames in a lights state.

    ``algorithm`` is "M0"/"M1", or None for an arbitrary N; ``cost`` = ``cost_per_frame * N``;
    ``covariance_mm_mrad`` the 4x4 error covariance (mm^2, mm mrad, mrad^2); ``gaussian`` the exact
    Gaussian reliability; ``chebyshev`` the distribution-free SDP lower bound; ``markov`` the
    closed-form distribution-free bound. Bounds below the Gaussian value by a wide margin (or 0)
    are vacuous, not wrong: see the module docstring.
    """

    algorithm: str | None
    lights: int
    frames: int
    cost: float
    covariance_mm_mrad: np.ndarray
    gaussian: float
    chebyshev: ChebyshevBound
    markov: float


def pose_error_jacobian(params: StereoParams, X_WS: RigidTransform | None = None) -> np.ndarray:
    """``G``, the (4, 4M) Jacobian of the pose error with respect to the averaged pixels.

    Rows: centre error x, y, z (mm/px) and yaw error (mrad/px), world frame. Columns: pixel
    coordinates in the order of the sensor's pixel arrays ``(camera, feature, u/v)`` flattened.
    Evaluated at the true pose ``X_WS`` (the nominal pose when None); analytic, see assumption 3.
    """
    rig = stereo_rig(params)
    X_WS = params.nominal_strut_pose() if X_WS is None else X_WS
    points_W = rig.feature_points_W(X_WS)
    feature_count = points_W.shape[0]

    # d(u, v)/d(p_W) per camera and feature: (K[:2] - pixel e_z^T) R_CW / depth, shape (2, M, 2, 3).
    projection_jacobians = np.empty((2, feature_count, 2, 3))
    for camera, X_WC in enumerate(rig.X_WC):
        X_CW = X_WC.inverse()
        R_CW = X_CW.rotation().matrix()
        points_C = X_CW.multiply(points_W.T).T
        for feature, point_C in enumerate(points_C):
            depth = point_C[2]
            pixel = (rig.intrinsics @ point_C)[:2] / depth
            d_pixel_d_point_C = (rig.intrinsics[:2] - np.outer(pixel, [0.0, 0.0, 1.0])) / depth
            projection_jacobians[camera, feature] = d_pixel_d_point_C @ R_CW

    # Triangulation: d(p_i)/d(pixels of feature i) = (A^T A)^-1 A^T, A = [left rows; right rows].
    triangulation = np.empty((feature_count, 3, 4))
    for feature in range(feature_count):
        stacked = projection_jacobians[:, feature].reshape(4, 3)
        triangulation[feature] = np.linalg.solve(stacked.T @ stacked, stacked.T)

    # Registration: centre = mean of points; small rotation dtheta = H^-1 sum q_i x dp_i.
    offsets = points_W - points_W.mean(axis=0)
    moment = sum(np.dot(q, q) * np.eye(3) - np.outer(q, q) for q in offsets)
    axis = X_WS.rotation().matrix()[:, 0]
    horizontal_sq = axis[0] ** 2 + axis[1] ** 2
    if horizontal_sq < 1e-12:
        raise ValueError("the yaw of a vertical strut axis is undefined")
    # dyaw = (u_x du_y - u_y du_x) / (u_x^2 + u_y^2) with du = dtheta x u.
    d_yaw_d_theta = (
        np.array([-axis[2] * axis[0], -axis[2] * axis[1], horizontal_sq]) / horizontal_sq
    )
    d_yaw_d_point = np.array([d_yaw_d_theta @ np.linalg.solve(moment, _skew(q)) for q in offsets])

    jacobian = np.zeros((4, 2, feature_count, 2))
    for feature in range(feature_count):
        # Column order of `triangulation[feature]`: (left u, left v, right u, right v).
        d_center = _MM_PER_M * triangulation[feature] / feature_count
        d_yaw = _MRAD_PER_RAD * d_yaw_d_point[feature] @ triangulation[feature]
        jacobian[:3, :, feature, :] = d_center.reshape(3, 2, 2)
        jacobian[3, :, feature, :] = d_yaw.reshape(2, 2)
    return jacobian.reshape(4, -1)


def pose_error_covariance(
    params: StereoParams, lights: int, frames: int, X_WS: RigidTransform | None = None
) -> np.ndarray:
    """Linearised error covariance ``(sigma^2 / N) G G^T`` (4x4; mm^2, mm mrad, mrad^2)."""
    if frames < 1:
        raise ValueError(f"frames must be at least 1, got {frames}")
    jacobian = pose_error_jacobian(params, X_WS)
    return params.sigma(lights) ** 2 / frames * jacobian @ jacobian.T


def gaussian_reliability(
    params: StereoParams, lights: int, frames: int, X_WS: RigidTransform | None = None
) -> float:
    """Exact Gaussian point reliability ``P(|error_i| <= eps3_i for all i)`` with N frames."""
    half_widths = params.spec_half_widths()
    covariance = pose_error_covariance(params, lights, frames, X_WS)
    return gaussian_box_probability(np.zeros(4), covariance, -half_widths, half_widths)


def reliability_for_frames(
    params: StereoParams, lights: int, frames: int, X_WS: RigidTransform | None = None
) -> StereoReliability:
    """Exact Gaussian reliability and both distribution-free bounds with N = ``frames``."""
    return _reliability(params, None, lights, frames, X_WS)


def model_reliability(
    params: StereoParams, algorithm: str, lights: int, X_WS: RigidTransform | None = None
) -> StereoReliability:
    """Model-based reliability of ``algorithm`` ("M0"/"M1") in ``lights`` state (0 on, 1 off)."""
    return _reliability(params, algorithm, lights, params.frames(algorithm), X_WS)


def reliability_table(
    params: StereoParams, X_WS: RigidTransform | None = None
) -> dict[tuple[str, int], StereoReliability]:
    """:func:`model_reliability` for every (algorithm, lights state)."""
    return {
        (algorithm, lights): model_reliability(params, algorithm, lights, X_WS)
        for algorithm in ALGORITHMS
        for lights in LIGHTS_STATES
    }


def reliability_over_poses(
    params: StereoParams, algorithm: str, lights: int, poses: Iterable[RigidTransform]
) -> float:
    """Mean Gaussian point reliability over true poses (e.g. an episode distribution's sample)."""
    frames = params.frames(algorithm)
    values = [gaussian_reliability(params, lights, frames, X_WS) for X_WS in poses]
    if not values:
        raise ValueError("no poses given")
    return float(np.mean(values))


def reliability_curve(
    params: StereoParams, lights: int, frames: Sequence[int], X_WS: RigidTransform | None = None
) -> list[StereoReliability]:
    """Reliability (exact and bounds) and cost against the number of frames averaged."""
    return [reliability_for_frames(params, lights, n, X_WS) for n in frames]


def smallest_frames(
    params: StereoParams,
    lights: int,
    target: float,
    distribution_free: bool = False,
    X_WS: RigidTransform | None = None,
    max_frames: int = 1024,
) -> int | None:
    """Least N whose reliability reaches ``target``, or None if N = ``max_frames`` does not.

    The information-based-complexity reading of the paper's cost: a frame is one information
    operation, so ``cost_per_frame * N`` is the price of an eps3-accurate pose with probability
    ``target``. With ``distribution_free`` the certificate is the Chebyshev SDP bound (valid for
    any noise law with the model's covariance) instead of the Gaussian value; it asks for several
    times more frames. Both are non-decreasing in N (the covariance shrinks as 1/N: Anderson's
    theorem for the Gaussian box, nested moment constraints for the SDP), so N is found by
    doubling and bisection.
    """
    if not 0.0 < target < 1.0:
        raise ValueError(f"target reliability must be in (0, 1), got {target}")

    def reliability(frames: int) -> float:
        if distribution_free:
            covariance = pose_error_covariance(params, lights, frames, X_WS)
            half_widths = params.spec_half_widths()
            bound = chebyshev_box_bound(np.zeros(4), covariance, -half_widths, half_widths)
            return bound.probability_lower_bound
        return gaussian_reliability(params, lights, frames, X_WS)

    return _least_reaching(reliability, target, max_frames)


def _reliability(
    params: StereoParams,
    algorithm: str | None,
    lights: int,
    frames: int,
    X_WS: RigidTransform | None,
) -> StereoReliability:
    half_widths = params.spec_half_widths()
    covariance = pose_error_covariance(params, lights, frames, X_WS)
    zero_mean = np.zeros(4)
    normalised = covariance / np.outer(half_widths, half_widths)
    return StereoReliability(
        algorithm=algorithm,
        lights=lights,
        frames=frames,
        cost=params.cost_per_frame * frames,
        covariance_mm_mrad=covariance,
        gaussian=gaussian_box_probability(zero_mean, covariance, -half_widths, half_widths),
        chebyshev=chebyshev_box_bound(zero_mean, covariance, -half_widths, half_widths),
        # The unit ball of error / eps3 lies inside the box.
        markov=markov_ball_bound(normalised, 1.0),
    )


def _least_reaching(value: Callable[[int], float], target: float, max_frames: int) -> int | None:
    """Least n in [1, max_frames] with value(n) >= target, for a non-decreasing value."""
    high = 1
    while value(high) < target:
        if high >= max_frames:
            return None
        high = min(2 * high, max_frames)
    low = high // 2  # value(low) < target, or low == 0
    while high - low > 1:
        middle = (low + high) // 2
        if value(middle) >= target:
            high = middle
        else:
            low = middle
    return high


def _skew(vector: np.ndarray) -> np.ndarray:
    """The matrix ``[v]x`` with ``[v]x w = v x w``."""
    x, y, z = vector
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])

"""Probability that a random error lies in a safe set: exact Gaussian values and bounds.

The primitives' specifications are safe sets for an error vector ``x`` (a pose error, a force
error): a box or polyhedron ``{x : a_i^T x < b_i}`` or a ball ``{x : ||x|| <= r}``. Given the
error's mean and covariance (from a linearised model), this module gives

- exact probabilities when ``x`` is Gaussian: a box by :func:`gaussian_box_probability`
  (Genz's integration of the multivariate normal cdf), a ball by :func:`gaussian_ball_probability`
  (Imhof's inversion of the generalised chi-square characteristic function);
- the cheap Gaussian bracket of a ball from the largest covariance eigenvalue,
  :func:`gaussian_ball_bracket`;
- distribution-free lower bounds, valid for *every* distribution with that mean and covariance:
  the generalised Chebyshev bound of a polyhedron by semidefinite programming
  (:func:`chebyshev_polyhedron_bound`, Vandenberghe, Boyd & Comanor, "Generalized Chebyshev
  bounds via semidefinite programming", SIAM Review 49(1), 2007) and Markov's bound of a ball
  (:func:`markov_ball_bound`).

Units are the caller's; all functions are invariant to a common change of units except where
numerical conditioning matters, and the SDP whitens its data itself (CLARABEL fails on badly
scaled problems, e.g. metres with sub-millimetre errors). The distribution-free bounds are sharp
over the moment class, which makes them weak: they are vacuous or nearly so whenever the Gaussian
reliability is below about 0.9 (a two-sided 1-D Chebyshev bound reaches 0.9 only at 3.16 standard
deviations, where the Gaussian probability is 0.998).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from scipy import integrate, linalg, special, stats

# Eigenvalues below this fraction of the largest are treated as exact zeros (degenerate axes).
_DEGENERATE_EIGENVALUE_FRACTION = 1e-12


SOLVERS = ((cp.CLARABEL, {}), (cp.SCS, {"eps_abs": 1e-9, "eps_rel": 1e-9}))
"""The conic solvers tried in order: CLARABEL, then SCS at tight tolerances."""


def solve_in_order(
    problem: cp.Problem,
    solvers: tuple[tuple[str, dict], ...] = SOLVERS,
    give_up: tuple[str, ...] = (),
) -> tuple[str, float] | None:
    """Solve ``problem`` with each of ``solvers`` in turn until one reaches an optimal status:
    that solver's name and the seconds its solve took. None if none does, or as soon as one ends
    in a status of ``give_up`` (e.g. infeasible, which another solver would not change)."""
    for solver, options in solvers:
        started = time.perf_counter()
        try:
            problem.solve(solver=solver, **options)
        except cp.SolverError:
            continue
        if problem.status == cp.OPTIMAL:
            return solver, time.perf_counter() - started
        if problem.status in give_up:
            return None
    return None


@dataclass(frozen=True)
class ChebyshevBound:
    """A distribution-free lower bound on ``P(x in C)`` over all laws with a given mean/covariance.

    ``probability_lower_bound`` is ``1 - sum(lambda_i)`` at the SDP optimum (clipped to [0, 1]),
    sharp over the moment class up to the solver tolerance (about 1e-8 here).
    ``solver`` is the cvxpy solver that produced it, ``solve_time_s`` the wall time of the solve.
    """

    probability_lower_bound: float
    solver: str
    solve_time_s: float


class _ChebyshevProgram:
    """The SDP of :func:`chebyshev_polyhedron_bound` in whitened coordinates for ``faces``
    constraints in ``dimension`` variables, compiled once (cvxpy DPP), the unit-norm normals and
    offsets as parameters."""

    def __init__(self, faces: int, dimension: int) -> None:
        self.normals = cp.Parameter((faces, dimension))
        self.offsets = cp.Parameter(faces)
        blocks = [cp.Variable((dimension + 1, dimension + 1), PSD=True) for _ in range(faces)]
        masses = [block[dimension, dimension] for block in blocks]
        constraints = [
            self.normals[i] @ block[:dimension, dimension] >= self.offsets[i] * masses[i]
            for i, block in enumerate(blocks)
        ]
        # Whitened second-moment matrix [[I, 0], [0, 1]] = identity.
        constraints.append(cp.sum(blocks) << np.eye(dimension + 1))
        self.problem = cp.Problem(cp.Maximize(cp.sum(cp.hstack(masses))), constraints)


_CHEBYSHEV_PROGRAMS: dict[tuple[int, int], _ChebyshevProgram] = {}


def _polytope_arguments(
    mean: np.ndarray, covariance: np.ndarray, normals: np.ndarray, offsets: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The arguments of a bound over the polytope ``normals @ x <= offsets`` as float arrays of
    consistent shapes (mean ``(n,)``, covariance ``(n, n)``, normals ``(m, n)``, offsets
    ``(m,)``); a :class:`ValueError` naming the shapes otherwise."""
    mean = np.atleast_1d(np.asarray(mean, dtype=float))
    covariance = np.atleast_2d(np.asarray(covariance, dtype=float))
    normals = np.atleast_2d(np.asarray(normals, dtype=float))
    offsets = np.atleast_1d(np.asarray(offsets, dtype=float))
    dimension = mean.size
    if covariance.shape != (dimension, dimension) or normals.shape != (offsets.size, dimension):
        raise ValueError(
            f"inconsistent shapes: mean {mean.shape}, covariance {covariance.shape}, "
            f"normals {normals.shape}, offsets {offsets.shape}"
        )
    return mean, covariance, normals, offsets


def chebyshev_polyhedron_bound(
    mean: np.ndarray, covariance: np.ndarray, normals: np.ndarray, offsets: np.ndarray
) -> ChebyshevBound:
    """Generalised Chebyshev lower bound on ``P(a_i^T x < b_i for all i)``.

    ``normals`` is the ``(m, n)`` matrix of rows ``a_i``, ``offsets`` the ``(m,)`` vector ``b_i``;
    ``mean`` ``(n,)`` and ``covariance`` ``(n, n)`` (positive definite) are the first two moments
    of ``x``. The SDP of Vandenberghe, Boyd & Comanor (2007) maximises ``sum(lambda_i)`` over
    ``P_i = [[Z_i, z_i], [z_i^T, lambda_i]] >= 0`` with ``a_i^T z_i >= b_i lambda_i`` and
    ``sum(P_i) <= [[S, mean], [mean^T, 1]]``, ``S = covariance + mean mean^T``; its optimum is the
    largest probability of leaving the set, attained by some law with these moments.

    The problem is solved in whitened coordinates ``y = L^-1 (x - mean)`` (``covariance = L L^T``)
    with unit-norm constraint rows, which makes it unit-free and well scaled. CLARABEL first, SCS
    if CLARABEL fails. Raises ``RuntimeError`` if neither reaches an optimal status.
    """
    mean, covariance, normals, offsets = _polytope_arguments(mean, covariance, normals, offsets)
    try:
        cholesky = linalg.cholesky(covariance, lower=True)
    except linalg.LinAlgError as error:
        raise ValueError("the covariance must be positive definite") from error
    whitened_normals = normals @ cholesky
    row_norms = np.linalg.norm(whitened_normals, axis=1)
    whitened_normals /= row_norms[:, None]
    whitened_offsets = (offsets - normals @ mean) / row_norms

    if normals.shape not in _CHEBYSHEV_PROGRAMS:
        _CHEBYSHEV_PROGRAMS[normals.shape] = _ChebyshevProgram(*normals.shape)
    program = _CHEBYSHEV_PROGRAMS[normals.shape]
    program.normals.value = whitened_normals
    program.offsets.value = whitened_offsets
    problem = program.problem
    solved = solve_in_order(problem)
    if solved is not None:
        solver, seconds = solved
        return ChebyshevBound(
            probability_lower_bound=float(np.clip(1.0 - float(problem.value), 0.0, 1.0)),
            solver=solver,
            solve_time_s=seconds,
        )
    raise RuntimeError(f"the Chebyshev SDP was not solved (last status {problem.status!r})")


def chebyshev_box_bound(
    mean: np.ndarray, covariance: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> ChebyshevBound:
    """Generalised Chebyshev lower bound on ``P(lower < x < upper)`` (componentwise box).

    Infinite entries of ``lower``/``upper`` drop that face (e.g. ``lower = -inf`` in 1-D gives
    Cantelli's one-sided bound). See :func:`chebyshev_polyhedron_bound`.
    """
    lower = np.atleast_1d(np.asarray(lower, dtype=float))
    upper = np.atleast_1d(np.asarray(upper, dtype=float))
    identity = np.eye(lower.size)
    upper_faces = np.isfinite(upper)
    lower_faces = np.isfinite(lower)
    normals = np.vstack([identity[upper_faces], -identity[lower_faces]])
    offsets = np.concatenate([upper[upper_faces], -lower[lower_faces]])
    return chebyshev_polyhedron_bound(mean, covariance, normals, offsets)


def markov_ball_bound(
    covariance: np.ndarray, radius: float, mean: np.ndarray | None = None
) -> float:
    """Markov's distribution-free bound ``P(||x|| <= r) >= 1 - E||x||^2 / r^2``, clipped at 0.

    ``E||x||^2 = trace(covariance) + ||mean||^2``. Sharp over the moment class for a centred law
    (a law on the sphere of radius ``r`` and at the origin attains it).
    """
    covariance = np.atleast_2d(np.asarray(covariance, dtype=float))
    mean_norm_sq = 0.0 if mean is None else float(np.sum(np.square(mean)))
    second_moment = float(np.trace(covariance)) + mean_norm_sq
    return max(0.0, 1.0 - second_moment / radius**2)


def gaussian_ball_probability(
    covariance: np.ndarray, radius: float, mean: np.ndarray | None = None
) -> float:
    """Exact ``P(||x|| <= r)`` for ``x ~ N(mean, covariance)``, by Imhof's integral.

    ``||x||^2 = sum_j lambda_j (z_j + delta_j)^2`` (eigen-decomposition of the covariance, ``z``
    standard normal, ``delta_j`` the mean's coordinate over ``sqrt(lambda_j)``) is a generalised
    chi-square. Imhof (Biometrika 48, 1961): ``P(Q > t) = 1/2 + (1/pi) int_0^inf sin(theta(u)) /
    (u rho(u)) du``. The integral is split at ``u = 8 pi``: the head by adaptive quadrature, the
    oscillating tail ``sin(phase(u) - u/2)`` as a Fourier integral (QUADPACK QAWF), which converges
    even for one degree of freedom. Accurate to about 1e-12 against chi-square cdfs. Degenerate
    axes (zero variance) add their squared mean to the norm.
    """
    covariance = np.atleast_2d(np.asarray(covariance, dtype=float))
    dimension = covariance.shape[0]
    mean = np.zeros(dimension) if mean is None else np.atleast_1d(np.asarray(mean, dtype=float))
    eigenvalues, eigenvectors = np.linalg.eigh(covariance)
    largest = float(eigenvalues.max())
    mean_coordinates = eigenvectors.T @ mean
    if largest <= 0.0:
        return float(np.linalg.norm(mean) <= radius)
    random_axes = eigenvalues > _DEGENERATE_EIGENVALUE_FRACTION * largest
    threshold = radius**2 - float(np.sum(mean_coordinates[~random_axes] ** 2))
    if threshold <= 0.0:
        return 0.0
    # Normalise to Q / threshold > 1 so that the integrand is well scaled.
    weights = eigenvalues[random_axes] / threshold
    noncentralities = mean_coordinates[random_axes] ** 2 / eigenvalues[random_axes]

    def phase(u: float) -> float:
        weighted = weights * u
        return 0.5 * float(
            np.sum(np.arctan(weighted) + noncentralities * weighted / (1.0 + weighted**2))
        )

    def amplitude(u: float) -> float:
        weighted_sq = (weights * u) ** 2
        log_rho = 0.25 * np.sum(np.log1p(weighted_sq)) + 0.5 * np.sum(
            noncentralities * weighted_sq / (1.0 + weighted_sq)
        )
        return float(np.exp(-log_rho)) / u

    split = 8.0 * np.pi
    head, _ = integrate.quad(
        lambda u: np.sin(phase(u) - 0.5 * u) * amplitude(u),
        0.0,
        split,
        limit=200,
        epsabs=1e-13,
        epsrel=1e-11,
    )
    # sin(phase - u/2) = sin(phase) cos(u/2) - cos(phase) sin(u/2)
    tail_cos, _ = integrate.quad(
        lambda u: np.sin(phase(u)) * amplitude(u),
        split,
        np.inf,
        weight="cos",
        wvar=0.5,
        epsabs=1e-13,
    )
    tail_sin, _ = integrate.quad(
        lambda u: np.cos(phase(u)) * amplitude(u),
        split,
        np.inf,
        weight="sin",
        wvar=0.5,
        epsabs=1e-13,
    )
    exceedance = 0.5 + (head + tail_cos - tail_sin) / np.pi
    return float(np.clip(1.0 - exceedance, 0.0, 1.0))


def gaussian_ball_bracket(covariance: np.ndarray, radius: float) -> tuple[float, float]:
    """Bracket ``F_chi2_n(r^2/lambda_max) <= P(||x|| <= r) <= F_chi2_1(r^2/lambda_max)``.

    For a centred Gaussian ``x`` in ``n`` dimensions with largest covariance eigenvalue
    ``lambda_max``: every axis is at most as spread as the worst one (lower end), and the ball
    lies inside the slab across the worst axis (upper end). Tight when one axis dominates.
    """
    covariance = np.atleast_2d(np.asarray(covariance, dtype=float))
    largest = float(np.linalg.eigvalsh(covariance).max())
    scaled = radius**2 / largest
    return float(stats.chi2(covariance.shape[0]).cdf(scaled)), float(stats.chi2(1).cdf(scaled))


def gaussian_box_probability(
    mean: np.ndarray,
    covariance: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    rng: np.random.Generator | None = None,
    absolute_error: float = 1e-6,
) -> float:
    """Exact ``P(lower <= x <= upper)`` for ``x ~ N(mean, covariance)`` (to ``absolute_error``).

    In one dimension a difference of normal cdfs; otherwise SciPy's multivariate normal cdf
    (Genz's randomised quasi-Monte Carlo integration), whose randomisation comes from ``rng``
    (a fixed-seed Generator when None, so that repeated calls agree).
    """
    mean = np.atleast_1d(np.asarray(mean, dtype=float))
    covariance = np.atleast_2d(np.asarray(covariance, dtype=float))
    lower = np.atleast_1d(np.asarray(lower, dtype=float))
    upper = np.atleast_1d(np.asarray(upper, dtype=float))
    if mean.size == 1:
        spread = float(np.sqrt(covariance[0, 0]))
        law = stats.norm(mean[0], spread)
        return float(law.cdf(upper[0]) - law.cdf(lower[0]))
    generator = np.random.default_rng(0) if rng is None else rng
    law = stats.multivariate_normal(
        mean, covariance, allow_singular=True, seed=generator, abseps=absolute_error, releps=0.0
    )
    return float(np.clip(law.cdf(upper, lower_limit=lower), 0.0, 1.0))


# Tangent points (standard deviations) of the concave log-measure of a centred interval.
_BOX_TANGENTS = np.concatenate([np.geomspace(0.02, 1.0, 12, endpoint=False), np.linspace(1, 8, 29)])
_BOX_HALF_WIDTH_CAP = 12.0


def _log_interval_measure(t: np.ndarray) -> np.ndarray:
    """h(t) = log P(|z| <= t) = log erf(t / sqrt 2) for z ~ N(0, 1) (concave in t > 0)."""
    return np.log(special.erf(np.asarray(t, dtype=float) / np.sqrt(2.0)))


@dataclass(frozen=True)
class InscribedBoxBound:
    """A lower bound on the Gaussian probability of a polyhedron: the exact measure of a box
    inscribed in it (module docstring of :func:`gaussian_inscribed_box_bound`).

    ``half_widths`` are the box's half-widths in the whitened coordinates of ``basis`` (one of
    "cholesky", "reversed-cholesky", "symmetric"), ``probability`` the product over them of
    ``P(|z| <= t)`` (z standard normal); ``solver`` and ``solve_time_s`` those of the LPs.
    """

    probability: float
    half_widths: np.ndarray
    basis: str
    solver: str
    solve_time_s: float


class _BoxProgram:
    """max sum_j s_j s.t. s_j <= tangent_k(t_j) for every tangent k, |A L| t <= b', 0 <= t <= cap:
    an LP compiled once per shape (cvxpy DPP), the data as parameters."""

    def __init__(self, faces: int, dimension: int) -> None:
        self.coefficients = cp.Parameter((faces, dimension), nonneg=True)
        self.offsets = cp.Parameter(faces)
        self.t = cp.Variable(dimension)
        s = cp.Variable(dimension)
        slopes = np.exp(
            np.log(2.0) + stats.norm.logpdf(_BOX_TANGENTS) - _log_interval_measure(_BOX_TANGENTS)
        )
        values = _log_interval_measure(_BOX_TANGENTS)
        constraints = [
            self.coefficients @ self.t <= self.offsets,
            self.t >= 0.0,
            self.t <= _BOX_HALF_WIDTH_CAP,
        ]
        for value, slope, point in zip(values, slopes, _BOX_TANGENTS, strict=True):
            constraints.append(s <= value + slope * (self.t - point))
        self.problem = cp.Problem(cp.Maximize(cp.sum(s)), constraints)

    def solve(self, coefficients: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, str]:
        self.coefficients.value = coefficients
        self.offsets.value = offsets
        solved = solve_in_order(self.problem, ((cp.CLARABEL, {}), (cp.SCS, {})))
        if solved is not None:
            return np.clip(np.asarray(self.t.value, dtype=float), 0.0, None), solved[0]
        raise RuntimeError(f"the inscribed-box LP was not solved ({self.problem.status!r})")


_BOX_PROGRAMS: dict[tuple[int, int], _BoxProgram] = {}


def _square_roots(covariance: np.ndarray) -> dict[str, np.ndarray]:
    """Three factors L with L L^T = covariance: Cholesky, Cholesky of the reversed order, and the
    symmetric root (the choice moves the box's orientation, not its validity)."""
    reverse = np.arange(covariance.shape[0])[::-1]
    eigenvalues, eigenvectors = np.linalg.eigh(covariance)
    return {
        "cholesky": linalg.cholesky(covariance, lower=True),
        "reversed-cholesky": linalg.cholesky(covariance[np.ix_(reverse, reverse)], lower=True)[
            np.ix_(reverse, reverse)
        ],
        "symmetric": (eigenvectors * np.sqrt(np.maximum(eigenvalues, 0.0))) @ eigenvectors.T,
    }


def gaussian_inscribed_box_bound(
    mean: np.ndarray, covariance: np.ndarray, normals: np.ndarray, offsets: np.ndarray
) -> InscribedBoxBound:
    """Rigorous lower bound on ``P(a_i^T x <= b_i for all i)`` for ``x ~ N(mean, covariance)``.

    With ``x = mean + L y`` (``L L^T = covariance``, ``y`` standard normal), a box
    ``{|y_j| <= t_j}`` lies in the polyhedron exactly when ``sum_j |a_i^T L e_j| t_j <=
    b_i - a_i^T mean`` for every face; its probability is ``prod_j P(|z| <= t_j)`` exactly
    (independent whitened coordinates). The half-widths maximise the log-probability (concave)
    by a cvxpy LP in which ``log P(|z| <= t)`` is replaced by its tangents (an outer
    approximation: it only steers the choice of ``t``; the probability returned is evaluated
    exactly at the chosen box). Three square roots L are tried, the best box kept. The bound is
    0 when the mean is not strictly inside. ``normals`` ``(m, n)``, ``offsets`` ``(m,)``.
    """
    mean, covariance, normals, offsets = _polytope_arguments(mean, covariance, normals, offsets)
    dimension = mean.size
    slack = offsets - normals @ mean
    started = time.perf_counter()
    if np.any(slack <= 0.0):
        return InscribedBoxBound(0.0, np.zeros(dimension), "none", "none", 0.0)
    if normals.shape not in _BOX_PROGRAMS:
        _BOX_PROGRAMS[normals.shape] = _BoxProgram(*normals.shape)
    program = _BOX_PROGRAMS[normals.shape]
    best: InscribedBoxBound | None = None
    for basis, root in _square_roots(covariance).items():
        coefficients = np.abs(normals @ root)
        # Scale each face to unit slack: the LP is then unit-free and well conditioned.
        half_widths, solver = program.solve(coefficients / slack[:, None], np.ones_like(slack))
        # Guard against the solver's tolerance: shrink until the box is inside exactly.
        excess = float(np.max(coefficients @ half_widths / slack))
        if excess > 1.0:
            half_widths = half_widths / excess
        probability = float(np.prod(special.erf(half_widths / np.sqrt(2.0))))
        if best is None or probability > best.probability:
            best = InscribedBoxBound(probability, half_widths, basis, solver, 0.0)
    assert best is not None
    return InscribedBoxBound(
        best.probability, best.half_widths, best.basis, best.solver, time.perf_counter() - started
    )


def gaussian_inscribed_box_bound_of_box(
    mean: np.ndarray, covariance: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> InscribedBoxBound:
    """:func:`gaussian_inscribed_box_bound` of the componentwise box ``lower <= x <= upper``."""
    lower = np.atleast_1d(np.asarray(lower, dtype=float))
    upper = np.atleast_1d(np.asarray(upper, dtype=float))
    identity = np.eye(lower.size)
    return gaussian_inscribed_box_bound(
        mean, covariance, np.vstack([identity, -identity]), np.concatenate([upper, -lower])
    )

"""Model-based reliability of e1 (PD, PI) (analysis.grab_strut.arm_reliability): closed forms,
certificates, and the Drake Monte Carlo."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("cvxpy")

from scipy import optimize  # noqa: E402

from analysis.bounds import gaussian_ball_probability  # noqa: E402
from analysis.grab_strut.arm_reliability import (  # noqa: E402
    ArmModel,
    E1Reliability,
    closed_loop_matrix,
    common_lyapunov_rate,
    decay_rate,
    e1_reliability,
    largest_confidence_ellipsoid,
    mass_factors,
    model_prediction,
    pi_decay_vertices,
    placement_corners,
    steady_state_error,
    window_error,
)
from analysis.grab_strut.path_feasibility import (  # noqa: E402
    PathFeasibility,
    path_feasibility,
    plan_from_home,
    pregrasp_goal,
)
from analysis.monte_carlo import Proportion, monte_carlo, trial_seeds  # noqa: E402
from im_drake.machine import Task  # noqa: E402
from systems.grab_strut.primitives import PrimitiveCase, PrimitiveTrials  # noqa: E402
from systems.grab_strut.puma560 import palm_pose, sample_arm_dynamics  # noqa: E402
from systems.grab_strut.scenario import GrabStrutScenario  # noqa: E402

pytestmark = pytest.mark.drake

AGREEMENT_TOLERANCE = 0.03
"""A small Monte Carlo agrees when the model is within this of it or inside its 95% interval."""
SCENARIO = GrabStrutScenario()
MC_TRIALS = 150
MC_SEED = 7
NO_TASK = Task(productions=(), events=())


@pytest.fixture(scope="module")
def model() -> ArmModel:
    return ArmModel(SCENARIO)


@pytest.fixture(scope="module")
def feasibility() -> PathFeasibility:
    """A coarse quadrature (147 cells): the PD point moves by < 0.01 against 11×11×3 and 9×9×7."""
    return path_feasibility(SCENARIO, cells=(7, 7, 3))


@pytest.fixture(scope="module")
def results(model: ArmModel, feasibility: PathFeasibility) -> dict[str, E1Reliability]:
    return {
        tracker: e1_reliability(tracker, SCENARIO, feasibility, model=model)
        for tracker in ("PD", "PI")
    }


@pytest.fixture(scope="module")
def drake_mc() -> dict[str, Proportion]:
    """150 Drake episodes per tracker over two worker processes."""
    cases = [PrimitiveCase("e1", tracker, 0) for tracker in ("PD", "PI")]
    measured = monte_carlo(PrimitiveTrials, cases, MC_TRIALS, seed=MC_SEED, workers=2)
    return {case.algorithm: measured[case] for case in cases}


# --------------------------------------------------------------------------- closed forms


def test_pendulum_pd_steady_state_is_the_closed_form() -> None:
    """A pendulum at angle q above the horizontal: tau_h = m g l cos q, G = -m g l sin q, so the
    linearised PD error is m g l cos q / (Kp - m g l sin q); the exact equilibrium
    Kp e = m g l cos(q - e) differs from it at second order in e."""
    m, g, length, q, kp, kd, damping = 2.0, 9.81, 0.5, 0.3, 200.0, 20.0, 1.5
    load = m * g * length
    linear = steady_state_error(
        np.array([kp]), np.array([load * math.cos(q)]), np.array([[-load * math.sin(q)]])
    )[0]
    assert linear == pytest.approx(load * math.cos(q) / (kp - load * math.sin(q)), rel=1e-12)
    exact = optimize.brentq(lambda e: kp * e - load * math.cos(q - e), 0.0, 1.0, xtol=1e-15)
    assert 0.0 < abs(linear - exact) <= load / kp * linear**2
    # Its closed loop m l² s² + (Kd + d) s + (Kp + G) = 0.
    matrix = closed_loop_matrix(
        np.array([[m * length**2]]),
        np.array([damping]),
        np.array([[-load * math.sin(q)]]),
        np.array([kp]),
        np.array([kd]),
    )
    roots = np.roots([m * length**2, kd + damping, kp - load * math.sin(q)])
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(matrix)), np.sort_complex(roots))


def test_pi_decay_rate_of_known_third_order_systems() -> None:
    """The gains' design rule Kp = 3 w² m, Kd = 3 w m, Ki = w³ m places (s + w)³: the decay
    rate is w; with damping and gravity stiffness the poles are the cubic's roots."""
    m, omega = 1.2, 12.0
    triple = closed_loop_matrix(
        np.array([[m]]),
        np.zeros(1),
        np.zeros((1, 1)),
        np.array([3 * omega**2 * m]),
        np.array([3 * omega * m]),
        np.array([omega**3 * m]),
    )
    # A defective triple eigenvalue is computed to ~eps^(1/3) relative accuracy.
    assert decay_rate(triple) == pytest.approx(omega, rel=1e-4)
    kp, kd, ki, damping, stiffness = 500.0, 40.0, 2000.0, 3.0, -25.0
    matrix = closed_loop_matrix(
        np.array([[m]]),
        np.array([damping]),
        np.array([[stiffness]]),
        np.array([kp]),
        np.array([kd]),
        np.array([ki]),
    )
    roots = np.roots([m, kd + damping, kp + stiffness, ki])
    assert decay_rate(matrix) == pytest.approx(-roots.real.max(), rel=1e-10)


def test_s_lemma_ellipsoid_is_the_closed_form_for_an_isotropic_error() -> None:
    """Sigma = s² I: the largest confidence ball around the mean inside the spec ball has
    radius eps - |mu|, i.e. r² = ((eps - |mu|) / s)²; a mean outside the ball gives nothing."""
    sigma, eps = 0.8, 19.0
    mean = np.array([6.0, 8.0, 0.0])  # |mu| = 10 mm
    bound = largest_confidence_ellipsoid(mean, sigma**2 * np.eye(3), eps)
    assert bound.radius_sq == pytest.approx(((eps - 10.0) / sigma) ** 2, rel=1e-6)
    assert bound.solver == "CLARABEL"
    assert largest_confidence_ellipsoid(np.array([25.0, 0, 0]), np.eye(3), eps).probability == 0.0


def test_s_lemma_bound_never_exceeds_the_gaussian_probability() -> None:
    """Anisotropic cases at the scales of e1 (PD: a bias of ~15 mm; PI: ~0.1 mm, 20 um spread)."""
    rng = np.random.default_rng(3)
    for scale, bias in ((2.0, 15.0), (0.02, 0.1), (5.0, 0.0)):
        factor = scale * rng.normal(size=(3, 3))
        covariance = factor @ factor.T + 1e-3 * scale**2 * np.eye(3)
        direction = rng.normal(size=3)
        mean = bias * direction / np.linalg.norm(direction)
        bound = largest_confidence_ellipsoid(mean, covariance, 19.0)
        gaussian = gaussian_ball_probability(covariance, 19.0, mean)
        assert bound.probability <= gaussian + 1e-9
        # The certified ellipsoid lies inside the ball: its farthest point is within eps.
        eigenvalues, vectors = np.linalg.eigh(covariance)
        directions = rng.normal(size=(2000, 3))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        points = mean + math.sqrt(bound.radius_sq) * directions @ (vectors * np.sqrt(eigenvalues)).T
        assert np.linalg.norm(points, axis=1).max() <= 19.0 * (1 + 1e-5)


def test_common_lyapunov_rate_of_known_systems() -> None:
    """One vertex with poles -2, -3, -5 (companion form): the certified rate approaches 2 from
    below; two diagonal vertices share P = I and certify the slower one's rate."""
    companion = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-30.0, -31.0, -10.0]])
    single = common_lyapunov_rate([companion])
    assert 0.97 * 2.0 <= single.rate <= 2.0
    pair = common_lyapunov_rate([np.diag([-1.0, -3.0]), np.diag([-4.0, -1.5])])
    assert 0.97 * 1.0 <= pair.rate <= 1.0


def test_common_lyapunov_certifies_the_puma_pi_decay_on_a_small_grid(model: ArmModel) -> None:
    """The far corner of the placement box x 4 mass/friction extremes (the full 9-goal grid of
    36 vertices takes ~2 min with CLARABEL)."""
    matrices = pi_decay_vertices(SCENARIO, model, [placement_corners(SCENARIO)[7]])
    slowest = min(decay_rate(a) for a in matrices)
    certificate = common_lyapunov_rate(matrices)
    assert certificate.vertices == 4
    assert 0.85 * slowest <= certificate.rate <= slowest
    assert certificate.rate > 5.0  # 1/s: the settle time holds > 2.5 time constants


# --------------------------------------------------------------------------- the arm model


def test_gravity_is_linear_in_the_mass_factors(model: ArmModel) -> None:
    plan = plan_from_home(pregrasp_goal(placement_corners(SCENARIO)[3], SCENARIO), SCENARIO)
    q = plan.joint_samples[-1]
    dynamics = sample_arm_dynamics(np.random.default_rng(11), SCENARIO.randomness.manipulator)
    holding, stiffness = model.gravity_groups(q).at(mass_factors(dynamics))
    direct = model.holding_torque(q, dynamics)
    np.testing.assert_allclose(holding, direct, atol=1e-9 * np.abs(direct).max())
    np.testing.assert_allclose(stiffness, model.gravity_stiffness(q, dynamics), atol=1e-5)


def test_model_predicts_each_drake_episode(model: ArmModel) -> None:
    """The same episodes (same seeds) in Drake and in the model: PD's steady state within
    20 um of the simulated palm error, PI's window residual within 5 %."""
    trials = PrimitiveTrials(SCENARIO)
    scene = SCENARIO.station.scene
    kp = np.array(SCENARIO.station.pd_gains.kp[:6])
    for seed in trial_seeds(21, 1, 4)[0]:
        for tracker in ("PD", "PI"):
            simulated = trials(PrimitiveCase("e1", tracker, 0), _rng(seed))
            context = trials.environment.start_episode(0, NO_TASK, _rng(seed))
            dynamics = context.episode.arm_dynamics
            plan = plan_from_home(pregrasp_goal(context.prior, SCENARIO), SCENARIO)
            q_goal = plan.joint_samples[-1]
            if tracker == "PD":
                error = steady_state_error(
                    kp,
                    model.holding_torque(q_goal, dynamics),
                    model.gravity_stiffness(q_goal, dynamics),
                )
            else:
                error = window_error(model, plan, dynamics, "PI", SCENARIO.move.settle_time)
            palm = palm_pose(q_goal - error, scene.arm, scene.gripper)[:3, 3]
            predicted = float(np.linalg.norm(palm - plan.goal[:3, 3]))
            tolerance = 2e-5 if tracker == "PD" else 0.05 * simulated.error + 2e-6
            assert predicted == pytest.approx(simulated.error, abs=tolerance), tracker


def _rng(seed: np.random.SeedSequence) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(seed))


# --------------------------------------------------------------------------- against Drake


@pytest.mark.parametrize("tracker", ["PD", "PI"])
def test_model_agrees_with_the_drake_monte_carlo(
    tracker: str, results: dict[str, E1Reliability], drake_mc: dict[str, Proportion]
) -> None:
    result, measured = results[tracker], drake_mc[tracker]
    prediction = model_prediction("e1", tracker, 1, result=result)
    low, high = measured.interval()
    print(
        f"e1 {tracker}: model {prediction.point:.3f} (bound {prediction.bound:.3f}, Gaussian "
        f"{result.gaussian:.3f}) vs Drake {measured.estimate:.3f} [{low:.3f}, {high:.3f}]; "
        f"model {result.wall_time:.1f} s"
    )
    assert abs(prediction.point - measured.estimate) <= AGREEMENT_TOLERANCE or (
        low <= prediction.point <= high
    )
    assert prediction.bound <= prediction.point
    assert prediction.bound <= high
    assert measured.faults == 0
    mean_mm, _ = result.error_mean_std_mm
    assert mean_mm == pytest.approx(1e3 * measured.mean_error, rel=0.1 if tracker == "PD" else 0.3)


def test_certified_bounds_are_informative_and_the_s_lemma_is_not(
    results: dict[str, E1Reliability],
) -> None:
    """The S-lemma certificate of the Gaussian approximation is nearly vacuous for PD (its bias
    leaves r ~ 1.2 sigma); the mass-factor boxes are not: within 0.15 of the point, below it,
    with the affine error exact to a few um. PI's certified bound is the planned probability."""
    pd, pi = results["PD"], results["PI"]
    assert pd.ellipsoid.probability < 0.5 < pd.point
    assert pd.point - 0.15 < pd.certified < pd.point
    assert pd.cell_boxes.get("box", 0) > 0 and pd.linearisation_mm < 0.05
    assert pi.ellipsoid.probability == pytest.approx(1.0, abs=1e-12)
    assert pi.bound == pytest.approx(pi.feasibility_bound, abs=1e-12)
    assert pi.certified == pytest.approx(pi.feasibility_bound, abs=1e-9)
    assert pd.transient_mm < 0.01
    assert pi.slowest_decay * SCENARIO.move.settle_time > 2.5


def test_model_prediction_covers_e1_only(results: dict[str, E1Reliability]) -> None:
    with pytest.raises(ValueError, match="e1"):
        model_prediction("e2", "MSD1", 0, result=results["PD"])
    with pytest.raises(ValueError, match="for PD, not PI"):
        model_prediction("e1", "PI", 0, result=results["PD"])
    with pytest.raises(ValueError, match="lights"):
        model_prediction("e1", "PD", 2, result=results["PD"])

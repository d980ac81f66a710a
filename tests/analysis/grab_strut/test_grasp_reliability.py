"""The grasp reliability model (analysis.grab_strut.grasp_reliability: e2 PAC MSD1..4, e5 PI)
against closed forms, trends and Drake."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.grab_strut.grasp_reliability import (
    approach_arm,
    approach_window_error,
    contact_distance,
    crest_drop,
    force_error,
    grasp_reliability,
    model_prediction,
    nominal_strut_pose,
    pac_linear_steady_error,
    pac_steady_error,
    pi_steady_error,
    quintic,
    vertical_force,
    window_gains,
)
from systems.grab_strut.controllers import MSD_ADMITTANCES
from systems.grab_strut.scenario import GrabStrutScenario
from systems.grab_strut.scene import PriorPoseError
from systems.grab_strut.station import GraspParameters

pytestmark = pytest.mark.drake

AGREEMENT_TOLERANCE = 0.03
"""A small Monte Carlo agrees when the model is within this of it or inside its 95% interval."""
SCENARIO = GrabStrutScenario()
F_DES = SCENARIO.grasp.desired_force
K_NOM = SCENARIO.station.contact.nominal_stiffness


# --------------------------------------------------------------------------- closed forms


@pytest.mark.parametrize("k", [4750.0, 5000.0, 5250.0, 20000.0])
@pytest.mark.parametrize("algorithm", list(MSD_ADMITTANCES))
def test_pac_steady_state_on_the_crest_is_the_admittance_formula(algorithm: str, k: float) -> None:
    """d = 0: F - F_des = (K (k delta - F_des) - k b) / (K + k); with k = k_nom, b = 0 the
    preload cancels the -K F_des / (K + k) of drake-facts (delta = F_des / k_nom)."""
    K = MSD_ADMITTANCES[algorithm].stiffness
    for bias in (-0.9, 0.0, 0.5):
        exact = pac_steady_error(K, k, 0.0, bias, SCENARIO)
        delta = F_DES / K_NOM
        closed = (K * (k * delta - F_DES) - k * bias) / (K + k)
        assert float(exact) == pytest.approx(closed, abs=1e-6)
        assert float(pac_linear_steady_error(K, k, bias, SCENARIO)) == pytest.approx(closed)
    # no preload: the drake-facts expression -K F_des / (K + k)
    assert (K * (0.0 - F_DES)) / (K + k) == pytest.approx(-K * F_DES / (K + k))


@pytest.mark.parametrize("k", [4750.0, 5000.0, 5250.0])
def test_pi_steady_state_on_the_crest(k: float) -> None:
    assert float(pi_steady_error(k, 0.0, SCENARIO)) == pytest.approx(F_DES * (k / K_NOM - 1.0))


def test_crest_drop_formula_and_geometry() -> None:
    distance = contact_distance(SCENARIO)
    assert distance == pytest.approx(0.020)
    for d in (0.0, 0.001, 0.005, 0.012):
        drop = float(crest_drop(d, distance))
        assert drop == pytest.approx(distance - math.sqrt(distance**2 - d**2))
        # the pad first touches (zero force) exactly `drop` below the crest
        assert float(vertical_force(drop - 1e-9, d, 5000.0, distance)) == 0.0
        assert float(vertical_force(drop + 1e-6, d, 5000.0, distance)) > 0.0
    assert float(crest_drop(0.001, distance)) == pytest.approx(0.001**2 / (2 * distance), rel=1e-2)


def test_small_offset_lowers_the_force_by_k_times_the_crest_drop() -> None:
    d, k = 0.0005, 5000.0
    drop = float(crest_drop(d, contact_distance(SCENARIO)))
    # to second order in d, with h = r + R - delta the pad centre's height above the axis:
    # depth = delta - d^2 / (2 h), force along the axis = k depth (1 - d^2 / (2 h^2))
    h = contact_distance(SCENARIO) - F_DES / K_NOM
    second_order = -k * d**2 / (2 * h) - F_DES * d**2 / (2 * h**2)
    assert float(pi_steady_error(k, d, SCENARIO)) == pytest.approx(second_order, rel=0.02)
    assert k * drop == pytest.approx(k * d**2 / (2 * contact_distance(SCENARIO)), rel=1e-3)
    K = MSD_ADMITTANCES["MSD4"].stiffness
    expected = pac_linear_steady_error(K, k, 0.0, SCENARIO, drop=drop)
    # the tilted normal (cos^2 theta on the stiffness, cos theta on the force) adds its share
    assert float(pac_steady_error(K, k, d, 0.0, SCENARIO)) == pytest.approx(expected, rel=0.3)


def test_transient_residual_signs() -> None:
    """The PI's integral is the slow mode: e5 is still short of its steady force in the window
    (drake-facts, the controllers' docstring); MSD1..3 within ~0.05 N, MSD4 ~0.1 N (this
    reduced model: 0.2 N)."""
    delta = F_DES / K_NOM
    pi = window_gains("PI", K_NOM, SCENARIO)[0] * delta
    assert -1.0 < pi < -0.3
    for algorithm, limit in (("MSD1", 0.05), ("MSD2", 0.05), ("MSD3", 0.08), ("MSD4", 0.25)):
        gains = window_gains(algorithm, K_NOM, SCENARIO)
        residual = gains[0] * delta + gains[2] * F_DES
        assert abs(residual) < limit, algorithm


def test_quintic_time_scaling() -> None:
    """s = 10 tau^3 - 15 tau^4 + 6 tau^5: rest to rest, s' = 30 tau^2 (1 - tau)^2 / T."""
    T = 1.0
    assert quintic(0.0, T) == pytest.approx((0.0, 0.0, 0.0))
    assert quintic(T, T) == pytest.approx((1.0, 0.0, 0.0))
    assert quintic(0.5, T) == pytest.approx((0.5, 30 / 16, 0.0))
    for t in (0.2, 0.7):  # derivatives by central differences
        h = 1e-6
        s_minus, s_plus = quintic(t - h, T), quintic(t + h, T)
        assert quintic(t, T)[1] == pytest.approx((s_plus[0] - s_minus[0]) / (2 * h), rel=1e-6)
        assert quintic(t, T)[2] == pytest.approx((s_plus[1] - s_minus[1]) / (2 * h), rel=1e-5)


@pytest.fixture(scope="module")
def nominal_arm():
    return approach_arm(SCENARIO, nominal_strut_pose(SCENARIO))


@pytest.mark.parametrize("algorithm", ["MSD1", "MSD3"])
def test_approach_model_settles_at_the_admittance_formula(algorithm: str, nominal_arm) -> None:
    """With a long hold the approach model's window mean is the closed-form steady state
    (K (k delta - F_des) - k b) / (K + k) on the crest: the joint PI reaches its reference."""
    long_hold = GrabStrutScenario(grasp=GraspParameters(hold_time=6.0))
    K = MSD_ADMITTANCES[algorithm].stiffness
    for k, bias in ((4800.0, -0.5), (5200.0, 0.8)):
        window = approach_window_error(algorithm, k, 0.0, bias, long_hold, [nominal_arm], 0)
        closed = (K * (k * F_DES / K_NOM - F_DES) - k * bias) / (K + k)
        assert float(window[0]) == pytest.approx(closed, abs=0.01)


def test_approach_model_without_contact_measures_no_force(nominal_arm) -> None:
    """An offset beyond r + R: the pad passes beside the strut, the window's force is zero."""
    for algorithm in ("MSD2", "PI"):
        window = approach_window_error(algorithm, 5000.0, 0.03, 0.0, SCENARIO, [nominal_arm], 0)
        assert float(window[0]) == pytest.approx(-F_DES, abs=1e-12)


def test_soft_admittance_slides_off_a_large_offset(nominal_arm) -> None:
    """MSD1's free-space advance makes it hit the strut during the approach: an offset of 11 mm
    ends beside the strut (zero force, as every Drake trial with |d| > 9.9 mm did), while the
    stiff MSD4 keeps pressing; near the crest the approach changes the error by < 0.1 N."""
    errors = approach_window_error(
        "MSD1", 5000.0, np.array([-0.011, 0.011, 0.0, 0.003]), 0.0, SCENARIO, [nominal_arm], 0
    )
    assert errors[:2] == pytest.approx([-F_DES, -F_DES], abs=1e-9)
    steady = pac_steady_error(
        MSD_ADMITTANCES["MSD1"].stiffness, 5000.0, [0.0, 0.003], 0.0, SCENARIO
    )
    assert np.all(np.abs(errors[2:] - steady) < 0.1)
    stiff = approach_window_error("MSD4", 5000.0, -0.011, 0.0, SCENARIO, [nominal_arm], 0)
    assert float(stiff[0]) > -F_DES + 1.0


# --------------------------------------------------------------------------- trends


def test_stiff_msd4_reliability_falls_with_pose_error() -> None:
    values = []
    for sigma in (0.0005, 0.002, 0.004, 0.008):
        scenario = GrabStrutScenario(prior=PriorPoseError(sigma_xy=sigma))
        values.append(grasp_reliability("MSD4", "prior", 0, scenario, samples=8000).point)
    assert all(a > b for a, b in zip(values, values[1:], strict=False)), values


def test_error_is_monotone_in_stiffness_for_the_position_grasp() -> None:
    ks = np.linspace(4750.0, 5250.0, 6)
    errors = force_error("PI", ks, 0.001, 0.0, SCENARIO)
    assert np.all(np.diff(errors) > 0.0)


def test_stereo_beats_the_prior_and_bound_is_below_point() -> None:
    for event, algorithm in (("e2", "MSD3"), ("e5", "PI")):
        prior = model_prediction(event, algorithm, 0, SCENARIO, "prior", samples=8000)
        stereo = model_prediction(event, algorithm, 0, SCENARIO, "M0", samples=8000)
        assert stereo.point > prior.point
        assert stereo.bound <= stereo.point and prior.bound <= prior.point


def test_rejects_unknown_cases() -> None:
    with pytest.raises(ValueError):
        model_prediction("e2", "PI", 0, SCENARIO, "M0")
    with pytest.raises(ValueError):
        model_prediction("e5", "PI", 0, SCENARIO, "M7")


# --------------------------------------------------------------------------- against Drake


def test_model_agrees_with_a_small_drake_monte_carlo() -> None:
    from analysis.monte_carlo import monte_carlo
    from systems.grab_strut.primitives import PrimitiveCase, PrimitiveTrials

    cases = [PrimitiveCase("e2", "MSD3", 0, "M0"), PrimitiveCase("e2", "MSD2", 0, "prior")]
    measured = monte_carlo(PrimitiveTrials, cases, 50, seed=11, workers=2)
    for case in cases:
        prediction = model_prediction(
            case.event, case.algorithm, case.lights, SCENARIO, case.pose_source
        )
        proportion = measured[case]
        low, high = proportion.interval()
        print(case, prediction.point, proportion.estimate, (low, high))
        assert abs(prediction.point - proportion.estimate) <= AGREEMENT_TOLERANCE or (
            low <= prediction.point <= high
        )
        assert prediction.bound <= high

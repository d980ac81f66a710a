"""A suite across modules: the certified bounds (analysis.grab_strut.grasp_reliability,
analysis.grab_strut.reliability) hold under their assumptions and fail when the simulation breaks
them: so "the bound holds" in the agreement table can come out false."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from analysis.agreement import agreement_rows
from analysis.grab_strut.grasp_reliability import (
    certified_grasp_bound,
    force_error,
    grasp_reliability,
    gripper_bias,
    offset_sigmas,
)
from analysis.grab_strut.reliability import _strut_transform, stereo_prediction
from analysis.monte_carlo import Proportion
from systems.grab_strut.primitive_specs import LIGHTS_OFF, LIGHTS_ON
from systems.grab_strut.primitives import PrimitiveCase
from systems.grab_strut.scenario import GrabStrutScenario
from systems.grab_strut.scene import sample_strut_pose
from systems.grab_strut.stereo import stereo_rig

pytestmark = pytest.mark.drake

SCENARIO = GrabStrutScenario()


def _stereo_successes(scenario: GrabStrutScenario, case: PrimitiveCase, seed: int) -> Proportion:
    """The simulated sensor (numpy fast path) at 40 random strut poses x 50 executions."""
    rng = np.random.default_rng(seed)
    params = scenario.stereo
    rig = stereo_rig(params)
    successes = trials = 0
    for _ in range(40):
        pose = sample_strut_pose(rng, scenario.station.scene, scenario.randomness.placement)
        errors = rig.monte_carlo_errors(
            _strut_transform(pose), case.lights, params.frames(case.algorithm), 50, rng
        )
        successes += int(rig.meets_spec(errors).sum())
        trials += len(errors)
    return Proportion(successes, trials)


@pytest.mark.parametrize(
    "case", [PrimitiveCase("e3", "M1", LIGHTS_ON), PrimitiveCase("e3", "M0", LIGHTS_OFF)]
)
def test_stereo_bound_holds_and_fails_when_the_pixel_noise_is_doubled(case: PrimitiveCase) -> None:
    key = ("e3", case.algorithm, "x", "")
    model = stereo_prediction(case, SCENARIO)
    assert model.distribution_free < model.bound <= model.point
    assert model.point - model.bound < 0.01
    honest = agreement_rows({key: model}, {key: _stereo_successes(SCENARIO, case, 1)})[0]
    assert honest.bound_holds and honest.agrees
    stereo = SCENARIO.stereo
    doubled = dataclasses.replace(stereo, sigma_px=tuple(2.0 * s for s in stereo.sigma_px))
    violated = dataclasses.replace(SCENARIO, stereo=doubled)
    row = agreement_rows({key: model}, {key: _stereo_successes(violated, case, 1)})[0]
    assert not row.bound_holds and not row.agrees


def _grasp_successes(
    algorithm: str, pose_source: str, stiffness_range: tuple[float, float], samples: int = 4000
) -> Proportion:
    """The model's own error function with k drawn from ``stiffness_range`` (the model's other
    laws kept): a simulation in which only the stiffness interval may be violated."""
    rng = np.random.default_rng(7)
    k = rng.uniform(*stiffness_range, size=samples)
    sigmas = offset_sigmas(pose_source, 0, SCENARIO)
    offset = rng.normal(size=samples) * sigmas[rng.integers(len(sigmas), size=samples)]
    bias = gripper_bias(rng.uniform(-1.0, 1.0, size=samples), SCENARIO)
    pose = rng.integers(8, size=samples) if algorithm != "PI" else 0
    error = force_error(algorithm, k, offset, bias, SCENARIO, True, pose)
    return Proportion(int(np.sum(np.abs(error) < SCENARIO.grasp.eps2)), samples)


@pytest.mark.parametrize(
    "algorithm, pose_source", [("MSD4", "M0"), ("PI", "M1"), ("MSD4", "prior")]
)
def test_grasp_bound_is_below_the_model_and_fails_outside_the_stiffness_interval(
    algorithm: str, pose_source: str
) -> None:
    bound = certified_grasp_bound(algorithm, pose_source, 0, SCENARIO)
    point = grasp_reliability(algorithm, pose_source, 0, SCENARIO, samples=40000).point
    assert point - 0.06 < bound.probability <= point + 0.005
    assert bound.tail < 1e-6
    low, high = SCENARIO.station.contact.stiffness_range
    inside = _grasp_successes(algorithm, pose_source, (low, high))
    assert bound.probability <= inside.interval(0.999)[1]
    wide = (low - 2 * (high - low), high + 2 * (high - low))
    outside = _grasp_successes(algorithm, pose_source, wide)
    assert bound.probability > outside.interval(0.999)[1]

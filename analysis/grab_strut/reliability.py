"""The Drake Grab-Strut analysis: every primitive's reliability by model, by Monte Carlo and as
learned by the HLSA, side by side; the off-line optimal design from each source.

Cases are the (event, algorithm, lights[, pose source]) of
:func:`systems.grab_strut.primitives.all_cases`; their keys in the tables are ``(event, algorithm,
state name, pose source or "")``.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from analysis.agreement import Key, ModelPrediction
from analysis.bounds import gaussian_inscribed_box_bound_of_box
from analysis.grab_strut import arm_reliability, grasp_reliability, path_feasibility
from analysis.grab_strut.stereo_reliability import model_reliability, pose_error_covariance
from analysis.monte_carlo import Proportion, cached_proportions, monte_carlo, store_proportions
from im_drake.checkpoint import Checkpoint
from im_drake.design import Design, optimal_designs
from im_drake.execution import Backend
from im_drake.machine import Machine
from systems.grab_strut.primitive_specs import STATE_NAMES
from systems.grab_strut.primitives import PrimitiveCase, PrimitiveTrials
from systems.grab_strut.scenario import GrabStrutScenario
from systems.grab_strut.scene import StrutPose, sample_strut_pose


def case_key(case: PrimitiveCase) -> Key:
    return (case.event, case.algorithm, STATE_NAMES[case.lights], case.pose_source)


def _strut_transform(pose: StrutPose) -> RigidTransform:
    return RigidTransform(RotationMatrix.MakeZRotation(pose.yaw), [pose.x, pose.y, pose.z])


def stereo_prediction(
    case: PrimitiveCase, scenario: GrabStrutScenario, poses: int = 12, seed: int = 0
) -> ModelPrediction:
    """e3 over the strut pose distribution: the mean of the Gaussian point reliability over
    seeded poses; the certified bound, the least over the placement box's corners and centre of
    the exact Gaussian probability of the largest box inscribed in eps3 in whitened coordinates
    (:func:`analysis.bounds.gaussian_inscribed_box_bound`); the distribution-free bound, the mean
    of the Chebyshev SDP bounds over the seeded poses."""
    rng = np.random.default_rng(seed)
    params = scenario.stereo
    values, chebyshev = [], []
    for _ in range(poses):
        pose = sample_strut_pose(rng, scenario.station.scene, scenario.randomness.placement)
        model = model_reliability(params, case.algorithm, case.lights, _strut_transform(pose))
        values.append(model.gaussian)
        chebyshev.append(model.chebyshev.probability_lower_bound)
    half_widths = params.spec_half_widths()
    corners = arm_reliability.placement_corners(scenario)
    certified = min(
        gaussian_inscribed_box_bound_of_box(
            np.zeros(4),
            pose_error_covariance(
                params, case.lights, params.frames(case.algorithm), _strut_transform(pose)
            ),
            -half_widths,
            half_widths,
        ).probability
        for pose in corners
    )
    return ModelPrediction(
        point=float(np.mean(values)),
        bound=float(np.clip(certified, 0.0, 1.0)),
        distribution_free=float(np.clip(np.mean(chebyshev), 0.0, 1.0)),
        method=f"linearised triangulation, Gaussian box probability over {poses} strut poses",
        bound_method=(
            "Gaussian pixel noise, linearised estimator: the exact probability of the largest "
            "box inscribed in eps3 in whitened coordinates (cvxpy LP), the least over the "
            f"placement's {len(corners) - 1} corners and centre (gridded); distribution-free: "
            "generalised Chebyshev SDP (any noise law with the model's covariance)"
        ),
        note="distribution-free bound vacuous below R ~ 0.9 (depth dominates the eps3 box)",
    )


def prior_prediction(case: PrimitiveCase, scenario: GrabStrutScenario) -> ModelPrediction:
    return ModelPrediction(
        point=1.0,
        bound=1.0,
        method="by definition",
        bound_method="by definition (no spec)",
        note="e0 has no spec of its own",
    )


Predictor = Callable[[PrimitiveCase, GrabStrutScenario], ModelPrediction]


E1_DRAWS_PER_CELL = 8
"""Manipulator-parameter draws per believed-pose cell of the e1 model (405 cells: 3240 samples,
a standard error of about 0.006 on PD's reliability)."""


@functools.lru_cache(maxsize=4)
def _feasibility(scenario: GrabStrutScenario) -> path_feasibility.PathFeasibility:
    """e4's quadrature over the believed pose, shared by the e1 and e4 models."""
    return path_feasibility.path_feasibility(scenario)


def _e1(case: PrimitiveCase, scenario: GrabStrutScenario) -> ModelPrediction:
    result = arm_reliability.e1_reliability(
        case.algorithm, scenario, _feasibility(scenario), draws_per_cell=E1_DRAWS_PER_CELL
    )
    return arm_reliability.model_prediction("e1", case.algorithm, case.lights, result=result)


def _e4(case: PrimitiveCase, scenario: GrabStrutScenario) -> ModelPrediction:
    return path_feasibility.model_prediction(
        "e4", case.algorithm, case.lights, scenario, feasibility=_feasibility(scenario)
    )


def _grasp(case: PrimitiveCase, scenario: GrabStrutScenario) -> ModelPrediction:
    return grasp_reliability.model_prediction(
        case.event, case.algorithm, case.lights, scenario, pose_source=case.pose_source
    )


PREDICTORS: dict[str, Predictor] = {
    "e0": prior_prediction,
    "e1": _e1,
    "e3": stereo_prediction,
    "e4": _e4,
    "e2": _grasp,
    "e5": _grasp,
}
"""Model-based predictor per event of :data:`systems.grab_strut.primitive_specs.SPECS` (the model
functions live here; which cases exist, and which depend on the lights, the specs say)."""


def model_predictions(
    cases: Sequence[PrimitiveCase], scenario: GrabStrutScenario
) -> dict[Key, ModelPrediction]:
    """The model row of every case (each predictor's result re-used across lights states where
    the lights do not enter it)."""
    predictions: dict[Key, ModelPrediction] = {}
    cache: dict[tuple[str, str, str, int], ModelPrediction] = {}
    for case in cases:
        memo = (
            case.event,
            case.algorithm,
            case.pose_source,
            case.lights if case.lights_matter else -1,
        )
        if memo not in cache:
            predictor = PREDICTORS.get(case.event)
            if predictor is None:
                raise ValueError(f"no model-based predictor for {case.event}")
            cache[memo] = predictor(case, scenario)
        predictions[case_key(case)] = cache[memo]
    return predictions


def measured_reliabilities(
    cases: Sequence[PrimitiveCase],
    trials: int,
    seed: int = 0,
    workers: int = 1,
    progress: bool = False,
    cache: Path | None = None,
    *,
    backend: Backend | None = None,
    checkpoint: Checkpoint | None = None,
) -> dict[Key, Proportion]:
    """Drake Monte Carlo of every case (default scenario), ``trials`` each, on ``backend``
    (default: ``workers`` local processes).

    With ``cache`` (a JSON file) the proportions are read from it when it holds this very
    measurement (same cases, trials, seed and scenario), else measured and written to it: the
    report's notebooks share one Monte Carlo this way. The finished batches are kept in
    ``checkpoint`` (default with a cache: the folder ``<cache>.checkpoint``, removed once the
    cache is written), so an interrupted measurement resumes.
    """
    fingerprint = {
        "cases": [list(case_key(case)) for case in cases],
        "trials": trials,
        "seed": seed,
        "scenario": repr(GrabStrutScenario()),
    }
    stored = cached_proportions(cache, fingerprint, cases, case_key)
    if stored is not None:
        return stored
    own_checkpoint = checkpoint is None and cache is not None
    if own_checkpoint:
        checkpoint = Checkpoint(cache.with_name(cache.name + ".checkpoint"), discard_stale=True)
    if checkpoint is not None:
        checkpoint.context["scenario"] = fingerprint["scenario"]
    results = monte_carlo(
        PrimitiveTrials,
        cases,
        trials,
        seed,
        workers=workers,
        progress=progress,
        backend=backend,
        checkpoint=checkpoint,
    )
    measured = {case_key(case): results[case] for case in cases}
    if cache is not None:
        store_proportions(cache, fingerprint, cases, results)
    if own_checkpoint:
        checkpoint.remove()
    return measured


def conditional_table(
    values: Mapping[Key, float], machine: Machine
) -> dict[tuple[str, str, int, str], float]:
    """A reliability source for :mod:`im_drake.design` and :mod:`analysis.model_checking`, keyed
    ``(event, algorithm, state index, pose source)``: the pose source is the context value of the
    grasps (e2, e5) of ``grab-strut-drake`` and ``""`` for the other events."""
    return {
        (event, algorithm, STATE_NAMES.index(state), condition): value
        for (event, algorithm, state, condition), value in values.items()
    }


@dataclasses.dataclass(frozen=True)
class Optima:
    """The off-line optimal design per state from the model and from the Monte Carlo."""

    model: dict[str, Design]
    monte_carlo: dict[str, Design]


def optima(
    machine: Machine,
    models: Mapping[Key, ModelPrediction],
    measured: Mapping[Key, Proportion],
) -> Optima:
    return Optima(
        model=optimal_designs(
            machine, conditional_table({k: m.point for k, m in models.items()}, machine)
        ),
        monte_carlo=optimal_designs(
            machine, conditional_table({k: p.estimate for k, p in measured.items()}, machine)
        ),
    )

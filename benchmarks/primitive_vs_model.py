"""Rows of the agreement table measured apart: ``im-drake primitive ... --out DIR`` results (each
a ``primitive.json``, e.g. 1000 episodes of the rows that disagreed) against the model.

Prints the agreement table of these rows (``analysis.agreement.markdown_table``): the model's
point and certified bound, the Drake Monte Carlo with its 95% Wilson interval, the exact binomial
test of each row and the verdict with Holm's correction over the rows given (a family of fewer
rows than the report's 42, so a stricter test of each row). For e5 rows also the position
grasp's reliability and mean force error under the approach model that e2 uses
(:func:`analysis.grab_strut.grasp_reliability.approach_residual` in place of e5's linear transient)
beside the model's and the Drake mean error: what the e5 model leaves out, measured.

Run: ``python3 benchmarks/primitive_vs_model.py DIR [DIR ...]`` (docs/agreement-1000/ holds the
folders of the run that measured them).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from analysis.agreement import agreement_rows, markdown_table
from analysis.grab_strut import grasp_reliability
from analysis.grab_strut.reliability import case_key, model_predictions
from analysis.monte_carlo import Proportion
from systems.grab_strut.primitives import PrimitiveCase
from systems.grab_strut.scenario import GrabStrutScenario


def e5_alternatives(case: PrimitiveCase, drake_mean_error: float, samples: int = 40000) -> str:
    """One line: e5's reliability and mean force error (N) under its linear transient (the
    model) and under the approach model, on the model's seeded input draws, and Drake's."""
    scenario = GrabStrutScenario()
    eps2 = scenario.grasp.eps2
    k, offset, bias = grasp_reliability.sample_inputs(
        case.pose_source, case.lights, scenario, samples
    )
    poses = np.random.default_rng(1).integers(grasp_reliability.APPROACH_POSES, size=samples)
    linear = grasp_reliability.force_error("PI", k, offset, bias, scenario)
    approach = grasp_reliability.pi_steady_error(
        k, offset, scenario
    ) + grasp_reliability.approach_residual("PI", k, offset, bias, scenario, poses)
    parts = [
        f"{name} R = {np.mean(np.abs(error) < eps2):.3f}, mean error {np.mean(error):+.3f} N"
        for name, error in (
            ("linear transient (the model):", linear),
            ("approach model:", approach),
        )
    ]
    return (
        f"- e5 PI {case_key(case)[2]} after {case.pose_source}: {'; '.join(parts)}; Drake mean "
        f"error {drake_mean_error:+.3f} N"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folders", type=Path, nargs="+", help="im-drake primitive --out folders")
    arguments = parser.parse_args()
    measured, mean_errors = {}, {}
    for folder in arguments.folders:
        record = json.loads((folder / "primitive.json").read_text(encoding="utf-8"))
        case = PrimitiveCase(**record["case"])
        fields = record["result"]
        measured[case] = Proportion(fields["successes"], fields["trials"], faults=fields["faults"])
        mean_errors[case] = fields["mean_error"]
        print(f"{folder.name}: {record['episodes']} episodes, seed {record['seed']}")
    models = model_predictions(list(measured), GrabStrutScenario())
    rows = agreement_rows(models, {case_key(case): p for case, p in measured.items()})
    print()
    print(markdown_table(rows))
    e5 = [case for case in measured if case.event == "e5"]
    if e5:
        print("\ne5 under its linear transient and under the approach model:")
        for case in e5:
            print(e5_alternatives(case, mean_errors[case]))


if __name__ == "__main__":
    main()

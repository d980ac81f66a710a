"""``im-drake primitive`` for Grab-Strut (``analysis.cli`` dispatches here by the machine's case
study): one primitive's Drake Monte Carlo reliability with its 95% Wilson interval."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
from pathlib import Path

from analysis.monte_carlo import Proportion, monte_carlo
from im_drake.cli import backend, check_output_folder, checkpoint, print_resumed
from im_drake.machine import Machine, MachineError
from im_drake.publish import Publisher
from im_drake.results import strict_json
from systems.cli import lights_state, scenario_from
from systems.grab_strut.primitive_specs import GRASP_EVENTS, POSE_SOURCES, STATE_NAMES
from systems.grab_strut.primitives import PrimitiveCase, PrimitiveTrials


def primitive(arguments: argparse.Namespace, machine: Machine) -> int:
    """``im-drake primitive`` for Grab-Strut: one case's Monte Carlo with its Wilson interval,
    optionally published as ``primitive.json`` into ``--out`` (resumable)."""
    if arguments.condition is not None:
        raise ValueError("--condition applies to the reactor (--machine reactor-drake)")
    lights = lights_state(arguments.state)
    source = arguments.pose_source
    if source is not None and source not in POSE_SOURCES:
        raise MachineError(
            f"--pose-source: unknown pose source {source!r} ({', '.join(POSE_SOURCES)})"
        )
    if arguments.event in GRASP_EVENTS:
        source = source or "M0"
    elif source is not None:
        raise MachineError(
            f"--pose-source applies to grasps ({', '.join(GRASP_EVENTS)}), not {arguments.event}"
        )
    case = PrimitiveCase(arguments.event, arguments.algorithm, lights, source or "")
    scenario = scenario_from(arguments)
    kept = None
    publisher = contextlib.nullcontext()
    if arguments.out is not None:
        check_output_folder(arguments.out)
        publisher = Publisher(arguments.out)
    with publisher:
        if arguments.out is not None:
            kept = checkpoint(arguments, arguments.out, {"scenario": repr(scenario)})
            publisher.keep(kept)
        result = monte_carlo(
            functools.partial(PrimitiveTrials, scenario),
            [case],
            arguments.episodes,
            arguments.seed,
            backend=backend(arguments),
            progress=not arguments.no_progress,
            checkpoint=kept,
        )[case]
        if kept is not None:
            target = _write_primitive(publisher, case, arguments, result)
            kept.remove()
    low, high = result.interval()
    condition = f", pose from {case.pose_source}" if case.pose_source else ""
    state = STATE_NAMES[lights]
    print(
        f"{case.event} {case.algorithm} ({state}{condition}): R = {result.estimate:.3f}  "
        f"95% Wilson [{low:.3f}, {high:.3f}]  ({result.successes}/{result.trials} episodes)"
    )
    print(f"mean measured error: {result.mean_error:.4g}; faults: {result.faults}")
    if kept is not None:
        print_resumed(kept)
        print(f"wrote {target}")
    return 0


def _write_primitive(
    publisher: Publisher, case: PrimitiveCase, arguments: argparse.Namespace, result: Proportion
) -> Path:
    """``primitive.json`` (the case, its sizes, the result and its Wilson interval) published."""
    record = {
        "case": dataclasses.asdict(case),
        "episodes": arguments.episodes,
        "seed": arguments.seed,
        "result": dataclasses.asdict(result),
        "interval": list(result.interval()),
    }
    path = publisher.scratch() / "primitive.json"
    path.write_text(strict_json(record) + "\n", encoding="utf-8")
    (target,) = publisher.publish([path], last="primitive.json")
    return target

"""``im-drake primitive`` for Grab-Strut (``analysis.cli`` dispatches here by the machine's case
study): one primitive's Drake Monte Carlo reliability with its 95% Wilson interval."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
from pathlib import Path

from analysis.monte_carlo import Proportion, monte_carlo
from im_drake.checkpoint import Checkpoint
from im_drake.cli import print_resumed
from im_drake.execution import Backend
from im_drake.machine import Machine, MachineError
from im_drake.options import backend, check_output_folder, checkpoint
from im_drake.publish import Publisher
from im_drake.results import strict_json
from systems.cli import lights_state, scenario_from
from systems.grab_strut.primitive_specs import GRASP_EVENTS, POSE_SOURCES, STATE_NAMES
from systems.grab_strut.primitives import PrimitiveCase, PrimitiveTrials
from systems.grab_strut.scenario import GrabStrutScenario


def primitive_case(arguments: argparse.Namespace) -> PrimitiveCase:
    """The case of ``primitive``'s arguments (a grasp's pose source M0 unless given), or a
    one-line error naming the option."""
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
    return PrimitiveCase(arguments.event, arguments.algorithm, lights, source or "")


def measure_primitive(
    case: PrimitiveCase,
    episodes: int,
    seed: int,
    scenario: GrabStrutScenario | None = None,
    *,
    backend: Backend | None = None,
    checkpoint: Checkpoint | None = None,
    progress: bool = False,
) -> Proportion:
    """``case``'s Drake Monte Carlo: ``episodes`` fresh episodes of ``scenario`` from ``seed``."""
    return monte_carlo(
        functools.partial(PrimitiveTrials, scenario),
        [case],
        episodes,
        seed,
        backend=backend,
        progress=progress,
        checkpoint=checkpoint,
    )[case]


def print_primitive(case: PrimitiveCase, result: Proportion) -> None:
    """The reliability with its Wilson interval and the mean error, as ``primitive`` prints."""
    low, high = result.interval()
    condition = f", pose from {case.pose_source}" if case.pose_source else ""
    print(
        f"{case.event} {case.algorithm} ({STATE_NAMES[case.lights]}{condition}): "
        f"R = {result.estimate:.3f}  95% Wilson [{low:.3f}, {high:.3f}]  "
        f"({result.successes}/{result.trials} episodes)"
    )
    print(f"mean measured error: {result.mean_error:.4g}; faults: {result.faults}")


def primitive(arguments: argparse.Namespace, machine: Machine) -> int:
    """``im-drake primitive`` for Grab-Strut: parse, :func:`measure_primitive` (resumable and
    published as ``primitive.json`` with ``--out``), print."""
    case = primitive_case(arguments)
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
        result = measure_primitive(
            case,
            arguments.episodes,
            arguments.seed,
            scenario,
            backend=backend(arguments),
            checkpoint=kept,
            progress=not arguments.no_progress,
        )
        if kept is not None:
            target = _write_primitive(publisher, case, arguments, result)
            kept.remove()
    print_primitive(case, result)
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

"""``im-drake primitive --machine reactor-drake`` (``analysis.cli`` dispatches here by the
machine's case study): one reactor primitive's Drake Monte Carlo reliability with its 95% Wilson
interval."""

from __future__ import annotations

import argparse
import functools

from analysis.monte_carlo import monte_carlo
from im_drake.machine import Machine, MachineError
from im_drake.options import backend
from systems.reactor.primitive_specs import SPEC_OF, STATE_NAMES
from systems.reactor.primitives import ReactorCase, ReactorTrials
from systems.reactor.scenario import load_scenario


def primitive(arguments: argparse.Namespace, machine: Machine) -> int:
    """``primitive`` for the reactor: one case's Monte Carlo with its Wilson interval."""
    if arguments.out is not None or arguments.pose_source is not None:
        raise MachineError("--out and --pose-source apply to Grab-Strut's primitives")
    text = arguments.state
    names = {
        **{str(i): i for i in range(len(STATE_NAMES))},
        **{n: i for i, n in enumerate(STATE_NAMES)},
    }
    if text not in names:
        raise MachineError(f"--state: unknown reactor state {text!r} ({', '.join(STATE_NAMES)})")
    spec = SPEC_OF.get(arguments.event)
    if spec is None:
        raise MachineError(f"unknown reactor event {arguments.event!r} ({', '.join(SPEC_OF)})")
    if spec.condition is None:
        raise MachineError(f"{arguments.event} has no spec of its own: nothing to measure")
    condition = arguments.condition or spec.condition.names[0]
    try:
        case = ReactorCase(arguments.event, arguments.algorithm, names[text], condition)
    except ValueError as error:
        raise MachineError(str(error)) from None
    scenario = None if arguments.scenario is None else load_scenario(arguments.scenario)
    result = monte_carlo(
        functools.partial(ReactorTrials, scenario),
        [case],
        arguments.episodes,
        arguments.seed,
        backend=backend(arguments),
        progress=not arguments.no_progress,
    )[case]
    low, high = result.interval()
    print(
        f"{case.event} {case.algorithm} ({STATE_NAMES[case.state]}, {spec.condition.name} "
        f"{condition}): R = {result.estimate:.3f}  95% Wilson [{low:.3f}, {high:.3f}]  "
        f"({result.successes}/{result.trials} episodes)"
    )
    print(
        f"mean measured error ({spec.error_unit}): {result.mean_error:.4g}; faults: {result.faults}"
    )
    return 0

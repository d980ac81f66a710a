"""``im-drake`` commands of the Drake package (registered through ``im_drake.commands``):
``primitive`` (Monte Carlo reliability of one primitive) and ``replay`` (one task recorded with
Meshcat). pydrake is imported inside the handlers, so the core CLI starts without it."""

from __future__ import annotations

import argparse
from pathlib import Path

from im_drake.cli import check_output_file, execution_options, positive_int
from im_drake.machine import MachineError

LIGHTS = {"0": 0, "1": 1, "lights-on": 0, "lights-off": 1, "on": 0, "off": 1}


def register(commands: argparse._SubParsersAction) -> None:
    primitive = commands.add_parser(
        "primitive",
        help="Monte Carlo reliability of one Drake primitive",
        description=(
            "Run EVENT's ALGORITHM in N fresh random Grab-Strut episodes and print its "
            "reliability with a 95%% Wilson interval and the mean measured error (e1: palm "
            "position error in m; e2/e5: force error in N; e3: error over its eps3 box, <= 1 "
            "meets the spec; e4: path deviation in m; e0: prior's horizontal error in m). Grasps "
            "(e2, e5) are conditional on the pose they act on: --pose-source."
        ),
    )
    primitive.add_argument("event", help="event id: e0 .. e5")
    primitive.add_argument("algorithm", help="algorithm name, e.g. PI, MSD4, M0, Paul")
    primitive.add_argument(
        "--state", default="0", help="lights: 0 / lights-on or 1 / lights-off (default: 0)"
    )
    primitive.add_argument(
        "--episodes", type=positive_int, default=100, help="episodes (default: 100)"
    )
    primitive.add_argument(
        "--pose-source",
        default=None,
        choices=("prior", "M0", "M1"),
        help="for e2/e5: the localisation the grasp acts on (default: M0)",
    )
    primitive.add_argument("--seed", type=int, default=0, help="seed (default: 0)")
    primitive.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    execution_options(primitive, resumable=False)
    primitive.set_defaults(handler=_primitive)

    replay = commands.add_parser(
        "replay",
        help="record one Grab-Strut task with Meshcat into a self-contained HTML file",
        description=(
            "Run one full task (every event, even after a failure) in Drake, drawing to Meshcat, "
            "and write the recording as one HTML file that plays offline in a browser."
        ),
    )
    replay.add_argument(
        "--out", type=Path, default=Path("episode.html"), help="HTML file (default: episode.html)"
    )
    replay.add_argument("--seed", type=int, default=0, help="episode seed (default: 0)")
    replay.add_argument(
        "--state", default="0", help="lights: 0 / lights-on or 1 / lights-off (default: 0)"
    )
    replay.add_argument(
        "--design",
        default=None,
        help='algorithm per event, e.g. "e3:M0 e1:PI e2:MSD4" (events with one algorithm may be '
        "written bare, e4 left out); default: the lights-on optimum of the paper",
    )
    replay.set_defaults(handler=_replay)


def _lights(text: str) -> int:
    if text not in LIGHTS:
        raise MachineError(f"--state: unknown lights state {text!r} (0, 1, lights-on, lights-off)")
    return LIGHTS[text]


def _primitive(arguments: argparse.Namespace) -> int:
    from analysis.monte_carlo import monte_carlo
    from im_drake.cli import backend
    from systems.primitives import GRASP_EVENTS, PrimitiveCase, PrimitiveTrials

    lights = _lights(arguments.state)
    source = arguments.pose_source
    if arguments.event in GRASP_EVENTS:
        source = source or "M0"
    elif source is not None:
        raise MachineError(f"--pose-source applies to grasps (e2, e5), not {arguments.event}")
    case = PrimitiveCase(arguments.event, arguments.algorithm, lights, source or "")
    result = monte_carlo(
        PrimitiveTrials,
        [case],
        arguments.episodes,
        arguments.seed,
        backend=backend(arguments),
        progress=not arguments.no_progress,
    )[case]
    low, high = result.interval()
    condition = f", pose from {case.pose_source}" if case.pose_source else ""
    state = "lights-on" if lights == 0 else "lights-off"
    print(
        f"{case.event} {case.algorithm} ({state}{condition}): R = {result.estimate:.3f}  "
        f"95% Wilson [{low:.3f}, {high:.3f}]  ({result.successes}/{result.trials} episodes)"
    )
    print(f"mean measured error: {result.mean_error:.4g}; faults: {result.faults}")
    return 0


def _replay(arguments: argparse.Namespace) -> int:
    from im_drake.design import design_label
    from im_drake.machine import load_machine
    from systems.replay import (
        DEFAULT_DESIGN,
        ERROR_UNITS,
        parse_design,
        record_episode,
        resolve_design,
    )

    lights = _lights(arguments.state)
    check_output_file(arguments.out)
    machine = load_machine()
    design = parse_design(arguments.design or DEFAULT_DESIGN, machine)
    task, algorithms = resolve_design(machine, design)
    print(design_label(machine, task, algorithms))
    for entry in record_episode(arguments.out, arguments.seed, lights, design, machine=machine):
        outcome = entry.outcome
        verdict = "success" if outcome.success else f"failure {outcome.fault or ''}".rstrip()
        error = (
            "-"
            if outcome.error is None
            else f"{outcome.error:.3g} {ERROR_UNITS.get(entry.event, '')}"
        )
        print(
            f"  {entry.event} {entry.algorithm:<11s} t = {entry.start:6.3f} s + "
            f"{entry.duration:5.3f} s  error {error:<18s} {verdict}"
        )
    print(f"wrote {arguments.out}")
    return 0

"""``im-drake`` commands of the Drake package (registered through ``im_drake.commands``):
``primitive`` (Monte Carlo reliability of one primitive) and ``replay`` (one task recorded with
Meshcat). pydrake is imported inside the handlers, so the core CLI starts without it."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from im_drake.cli import positive_int, seed_int
from im_drake.machine import MachineError

if TYPE_CHECKING:
    from systems.scenario import GrabStrutScenario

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
    primitive.add_argument("--seed", type=seed_int, default=0, help="seed, >= 0 (default: 0)")
    _scenario_option(primitive)
    primitive.add_argument(
        "--workers", type=positive_int, default=1, help="worker processes (default: 1)"
    )
    primitive.add_argument("--no-progress", action="store_true", help="hide the progress bar")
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
    replay.add_argument("--seed", type=seed_int, default=0, help="episode seed, >= 0 (default: 0)")
    _scenario_option(replay)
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


def _scenario_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--scenario",
        type=Path,
        default=None,
        metavar="FILE",
        help="TOML file of overrides of the Grab-Strut scenario (fields of "
        "systems.scenario.GrabStrutScenario, e.g. [station.contact] stiffness_range = "
        "[1e9, 1e9]; see the README) (default: the shipped scenario)",
    )


def _scenario(arguments: argparse.Namespace) -> GrabStrutScenario | None:
    """The scenario of ``--scenario FILE`` (None: the default), read before any simulation."""
    from systems.scenario import load_scenario

    return None if arguments.scenario is None else load_scenario(arguments.scenario)


def _lights(text: str) -> int:
    if text not in LIGHTS:
        raise MachineError(f"--state: unknown lights state {text!r} (0, 1, lights-on, lights-off)")
    return LIGHTS[text]


def _primitive(arguments: argparse.Namespace) -> int:
    import functools

    from analysis.monte_carlo import monte_carlo
    from systems.primitives import GRASP_EVENTS, PrimitiveCase, PrimitiveTrials

    lights = _lights(arguments.state)
    source = arguments.pose_source
    if arguments.event in GRASP_EVENTS:
        source = source or "M0"
    elif source is not None:
        raise MachineError(f"--pose-source applies to grasps (e2, e5), not {arguments.event}")
    case = PrimitiveCase(arguments.event, arguments.algorithm, lights, source or "")
    scenario = _scenario(arguments)
    result = monte_carlo(
        functools.partial(PrimitiveTrials, scenario),
        [case],
        arguments.episodes,
        arguments.seed,
        workers=arguments.workers,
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
    scenario = _scenario(arguments)
    machine = load_machine()
    design = parse_design(DEFAULT_DESIGN if arguments.design is None else arguments.design, machine)
    task, algorithms = resolve_design(machine, design)
    print(design_label(machine, task, algorithms))
    episode = record_episode(
        arguments.out, arguments.seed, lights, design, machine=machine, scenario=scenario
    )
    for entry in episode:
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

"""``im-drake`` commands of the Drake package (registered through ``im_drake.commands``):
``replay`` (one task recorded with Meshcat). pydrake is imported inside the handler, so the core
CLI starts without it. ``primitive`` (a primitive's Monte Carlo reliability) is an analysis
command: ``analysis.cli`` registers it (``systems`` never imports ``analysis``)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from im_drake.machine import MachineError, parse_state
from im_drake.options import check_output_file, path_argument, seed_int

if TYPE_CHECKING:
    from systems.grab_strut.replay import ReplayEvent
    from systems.grab_strut.scenario import GrabStrutScenario


def register(commands: argparse._SubParsersAction) -> None:
    replay = commands.add_parser(
        "replay",
        help="record one Grab-Strut task with Meshcat into a self-contained HTML file",
        description=(
            "Run one full task (every event, even after a failure) in Drake, drawing to Meshcat, "
            "and write the recording as one HTML file that plays offline in a browser."
        ),
    )
    replay.add_argument(
        "--out",
        type=path_argument,
        default=Path("episode.html"),
        help="HTML file (default: episode.html)",
    )
    replay.add_argument("--seed", type=seed_int, default=0, help="episode seed, >= 0 (default: 0)")
    scenario_option(replay)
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


def scenario_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--scenario",
        type=path_argument,
        default=None,
        metavar="FILE",
        help="TOML file of overrides of the Grab-Strut scenario (fields of "
        "systems.grab_strut.scenario.GrabStrutScenario, e.g. [station.contact] stiffness_range = "
        "[1e9, 1e9]; see docs/drake-station.md) (default: the shipped scenario)",
    )


def scenario_from(arguments: argparse.Namespace) -> GrabStrutScenario | None:
    """The scenario of ``--scenario FILE`` (None: the default), read before any simulation."""
    from systems.grab_strut.scenario import load_scenario

    return None if arguments.scenario is None else load_scenario(arguments.scenario)


def lights_state(text: str) -> int:
    """The lights state index (0 on, 1 off) of a ``--state`` value
    (:data:`systems.grab_strut.primitive_specs.LIGHTS_NAMES`)."""
    from systems.grab_strut.primitive_specs import LIGHTS_NAMES, LIGHTS_STATES, STATE_NAMES

    try:  # the one state parser, with the short names 'on' and 'off'
        return parse_state(STATE_NAMES, text, LIGHTS_NAMES)
    except MachineError:
        known = ", ".join([*map(str, LIGHTS_STATES), *STATE_NAMES])
        raise MachineError(f"--state: unknown lights state {text!r} ({known})") from None


def _replay(arguments: argparse.Namespace) -> int:
    """``replay``: parse, :func:`systems.grab_strut.replay.record_episode`, print."""
    from im_drake.design import design_label
    from im_drake.machine_file import load_machine
    from systems.grab_strut.replay import (
        DEFAULT_DESIGN,
        parse_design,
        record_episode,
        resolve_design,
    )

    lights = lights_state(arguments.state)
    scenario = scenario_from(arguments)
    check_output_file(arguments.out)
    machine = load_machine()
    design = parse_design(DEFAULT_DESIGN if arguments.design is None else arguments.design, machine)
    task, algorithms = resolve_design(machine, design)
    print(design_label(machine, task, algorithms))
    episode = record_episode(
        arguments.out, arguments.seed, lights, design, machine=machine, scenario=scenario
    )
    print_replay(episode)
    print(f"wrote {arguments.out}")
    return 0


def print_replay(episode: list[ReplayEvent]) -> None:
    """One line per recorded event: its algorithm, start and duration (s), error and verdict."""
    from systems.grab_strut.primitive_specs import ERROR_UNITS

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

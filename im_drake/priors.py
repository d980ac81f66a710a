"""Model-informed priors: model-based reliabilities as Beta priors of stated strength.

``learn --prior FILE`` and ``compare --prior FILE`` read either

- the ``agreement.csv`` that ``im-drake analyze`` writes (columns ``event, algorithm, state,
  condition, model_point, model_bound``: the model's reliability and its certified lower bound per
  primitive, ``condition`` the context value such as the grasp's pose source, empty for events
  without a context), or
- a small TOML file of its own::

      strength = 20                      # pseudo-observations per reliability (default)
      [e2.MSD4]
      reliability = { prior = [0.36, 0.35], M0 = [0.94, 0.93], M1 = [0.94, 0.97] }
      strength = 50                      # this algorithm's own strength (optional)
      [e1.PI]
      reliability = [1.0, 1.0]           # one per state; the same in every context value

  ``reliability`` is a list of one value per state or, for an event with a context only, a table
  of such lists per context value.

The **strength** is the number of pseudo-observations the model is worth: given on the command
line (``--prior-strength N``), in the TOML file, or, for a CSV row with a bound below the model
point, derived from the bound width: the model is taken as a Beta whose standard deviation is half
the distance from the point to its lower bound, ``n = R (1 - R) / sigma^2 - 2``, clipped to
[:data:`MIN_STRENGTH`, :data:`MAX_STRENGTH`]. Events or algorithms the file leaves out get no
prior. See docs/design.md, "Learning schemes".
"""

from __future__ import annotations

import csv
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from im_drake.inputs import did_you_mean, read_text_input
from im_drake.learner import PriorBelief
from im_drake.machine import Machine, MachineError

DEFAULT_STRENGTH = 20.0
"""Pseudo-observations per reliability when neither the file nor a bound says otherwise."""
MIN_STRENGTH = 2.0
MAX_STRENGTH = 100.0
PRIOR_KEYS = ("reliability", "strength")
"""The keys of an algorithm's table in a TOML prior file."""


def strength_from_bound(point: float, bound: float) -> float:
    """Pseudo-observations of a Beta of mean ``point`` whose standard deviation is half the gap
    to the lower ``bound`` (:data:`DEFAULT_STRENGTH` when the bound is not below the point)."""
    gap = point - bound
    if not math.isfinite(gap) or gap <= 0.0:
        return DEFAULT_STRENGTH
    sigma = gap / 2.0
    n = point * (1.0 - point) / sigma**2 - 2.0
    return float(min(MAX_STRENGTH, max(MIN_STRENGTH, n)))


def load_prior(path: str | Path, machine: Machine, strength: float | None = None) -> PriorBelief:
    """Read a prior file (agreement CSV or TOML) for ``machine``; ``strength`` overrides every
    strength. Raises :class:`MachineError` naming the file, the row or key, and the fix."""
    path = Path(path)
    if strength is not None and not (math.isfinite(strength) and strength >= 0.0):
        raise MachineError(f"--prior-strength must be a finite number >= 0, got {strength!r}")
    try:
        text = read_text_input(path, "prior file", MachineError)
    except (OSError, UnicodeDecodeError) as error:
        reason = getattr(error, "strerror", None) or str(error)
        raise MachineError(f"{path}: cannot read the prior file ({reason})") from None
    if path.suffix.lower() == ".csv":
        entries = _from_csv(text, path, machine)
    else:
        entries = _from_toml(text, path, machine)
    if not entries:
        raise MachineError(f"{path}: the prior file gives no reliability for {machine.name!r}")
    reliability = {key: value for key, (value, _) in entries.items()}
    strengths = {
        key: float(strength if strength is not None else given)
        for key, (_, given) in entries.items()
    }
    return PriorBelief(reliability=reliability, strength=strengths, source=str(path))


def _check(
    machine: Machine, path: Path, where: str, event_id: str, algorithm: str, context: str | None
) -> None:
    events = {e.id: e for e in machine.events}
    if event_id not in events:
        raise MachineError(
            f"{path}: {where}: unknown event {event_id!r}: {did_you_mean(event_id, list(events))}"
            f"(events of {machine.name!r}: {', '.join(events)})"
        )
    event = events[event_id]
    names = [a.name for a in event.algorithms]
    if algorithm not in names:
        raise MachineError(
            f"{path}: {where}: event {event_id!r} has no algorithm {algorithm!r}: "
            f"{did_you_mean(algorithm, names)}(algorithms: {', '.join(names)})"
        )
    if context and event.context is None:
        raise MachineError(
            f"{path}: {where}: {event_id} has no context in {machine.name!r}, so its condition "
            f"must be empty, got {context!r}"
        )
    if context is not None and context not in event.context_values:
        known = ", ".join(repr(v) for v in event.context_values)
        raise MachineError(
            f"{path}: {where}: {event_id} has no context value {context!r}: "
            f"{did_you_mean(context, list(event.context_values))}(values: {known})"
        )


def _probability(value: Any, path: Path, where: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise MachineError(f"{path}: {where}: {value!r} is not a number") from None
    if isinstance(value, bool) or not (math.isfinite(number) and 0.0 <= number <= 1.0):
        raise MachineError(f"{path}: {where}: reliability {value!r} is outside [0, 1]")
    return number


def _from_csv(text: str, path: Path, machine: Machine) -> dict:
    reader = csv.DictReader(text.splitlines())
    needed = {"event", "algorithm", "state", "condition", "model_point"}
    missing = needed - set(reader.fieldnames or ())
    if missing:
        raise MachineError(
            f"{path}: not an agreement table: missing column(s) {', '.join(sorted(missing))} "
            f"(write one with `im-drake analyze`, or use a TOML prior)"
        )
    entries = {}
    lines: dict[tuple[str, str, int, str], int] = {}  # the line that gave each entry
    for number, row in enumerate(reader, start=2):
        where = f"line {number}"
        event_id, algorithm, context = row["event"], row["algorithm"], row["condition"] or ""
        _check(machine, path, where, event_id, algorithm, context)
        try:
            state = machine.parse_state(row["state"])
        except MachineError as error:
            raise MachineError(f"{path}: {where}: {error}") from None
        point = _probability(row["model_point"], path, where + ", model_point")
        bound = row.get("model_bound")
        strength = (
            strength_from_bound(point, _probability(bound, path, where + ", model_bound"))
            if bound not in (None, "")
            else DEFAULT_STRENGTH
        )
        key = (event_id, algorithm, state, context)
        if key in lines:
            given = f"{event_id} {algorithm} in state {machine.states[state]!r}" + (
                f" (condition {context!r})" if context else ""
            )
            raise MachineError(
                f"{path}: {where}: {given} is given twice (lines {lines[key]} and {number}): "
                "keep one of the rows"
            )
        lines[key] = number
        entries[key] = (point, strength)
    return entries


def _from_toml(text: str, path: Path, machine: Machine) -> dict:
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise MachineError(
            f"{path}: not valid TOML (nor a .csv agreement table): {error}"
        ) from None
    default = document.pop("strength", DEFAULT_STRENGTH)
    default = _strength(default, path, "strength")
    entries = {}
    states = len(machine.states)
    for event_id, algorithms in document.items():
        if not isinstance(algorithms, Mapping):
            hint = did_you_mean(event_id, ["strength", *(e.id for e in machine.events)])
            raise MachineError(
                f"{path}: {event_id!r} is not a table: {hint}(a prior file holds 'strength' and "
                f"one table [EVENT.ALGORITHM] per algorithm)"
            )
        for algorithm, body in algorithms.items():
            where = f"[{event_id}.{algorithm}]"
            if not isinstance(body, Mapping):
                raise MachineError(
                    f"{path}: {where} must be a table with 'reliability' (a list per state), "
                    f"got {body!r}"
                )
            unknown = sorted(set(body) - set(PRIOR_KEYS))
            if unknown:
                raise MachineError(
                    f"{path}: {where}: unknown key(s) {', '.join(unknown)}: "
                    f"{did_you_mean(unknown[0], PRIOR_KEYS)}(keys: {', '.join(PRIOR_KEYS)})"
                )
            if "reliability" not in body:
                raise MachineError(f"{path}: {where} needs 'reliability' (a list per state)")
            strength = _strength(body.get("strength", default), path, where + " strength")
            given = body["reliability"]
            _check(machine, path, where, event_id, algorithm, None)
            event = machine.event(event_id)
            if isinstance(given, Mapping) and event.context is None:
                raise MachineError(
                    f"{path}: {where}: {event_id} has no context in {machine.name!r}, so give "
                    f"its reliability as one list of {states} reliabilities, one per state "
                    f"({', '.join(machine.states)}), not a table per context value"
                )
            per_context = (
                given if isinstance(given, Mapping) else {v: given for v in event.context_values}
            )
            for context, values in per_context.items():
                _check(machine, path, where, event_id, algorithm, context)
                if not isinstance(values, list) or len(values) != states:
                    raise MachineError(
                        f"{path}: {where}: give a list of {states} reliabilities, one per state "
                        f"({', '.join(machine.states)})"
                    )
                for state, value in enumerate(values):
                    entries[(event_id, algorithm, state, context)] = (
                        _probability(value, path, where),
                        strength,
                    )
    return entries


def _strength(value: Any, path: Path, where: str) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not math.isfinite(value)
        or value < 0
    ):
        raise MachineError(f"{path}: {where} must be a number >= 0, got {value!r}")
    return float(value)

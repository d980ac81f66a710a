"""The HLSA's learned reliabilities of a learning run (its ``summary.json``), keyed as the agreement
table keys rows: shared by every case study's ``analyze --learned``."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

from analysis.agreement import Learned
from im_drake.inputs import read_text_input


def learned_option(
    folder: Path | None, state_names: Sequence[str]
) -> dict[tuple[str, str, str], Learned] | None:
    """``analyze --learned FOLDER``: the learned reliabilities of that learning run's output
    folder (None without the option); a folder without a ``summary.json`` is a ValueError."""
    if folder is None:
        return None
    summary = folder / "summary.json"
    if not summary.is_file():
        raise ValueError(f"--learned: no summary.json in {folder}")
    return learned_reliabilities(summary, state_names)


def learned_reliabilities(
    summary_path: Path, state_names: Sequence[str]
) -> dict[tuple[str, str, str], Learned]:
    """The HLSA's learned estimates and counts from a learning run's ``summary.json`` (an observed
    run has one set per state; an unobserved one, a shared set, is reported for every state).
    ``state_names``: the machine's states.

    Raises :class:`ValueError` naming the file and what is wrong with it (not JSON, not the
    summary of a learning run of this machine, a malformed row)."""
    where = f"--learned: {summary_path}"
    try:
        summary = json.loads(read_text_input(summary_path, "summary"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"{where}: not a readable JSON file ({error})") from None
    sets = summary.get("learned_reliability") if isinstance(summary, dict) else None
    if not isinstance(sets, dict) or not sets:
        raise ValueError(
            f"{where}: no 'learned_reliability' table: not the summary.json of an im-drake learn "
            f"run; pass the output folder of 'im-drake learn MACHINE --env drake'"
        )
    learned = {}
    for set_name, rows in sets.items():
        if set_name != "shared" and set_name not in state_names:
            raise ValueError(
                f"{where}: automata set {set_name!r} is neither 'shared' nor a state of the "
                f"machine ({', '.join(state_names)}): a run of another machine"
            )
        if not isinstance(rows, list):
            raise ValueError(f"{where}: learned_reliability[{set_name!r}] must be a list of rows")
        states = tuple(state_names) if set_name == "shared" else (set_name,)
        for index, row in enumerate(rows):
            fields = _learned_row(row)
            if fields is None:
                raise ValueError(
                    f"{where}: learned_reliability[{set_name!r}][{index}] must hold 'event', "
                    f"'algorithm' (strings), 'estimate' and 'observations' (numbers), got {row!r}"
                )
            event, algorithm, value = fields
            for state in states:
                learned[(event, algorithm, state)] = value
    return learned


def _learned_row(row: object) -> tuple[str, str, Learned] | None:
    """One row of ``learned_reliability`` (``null`` numbers read as NaN), None if malformed."""
    if not isinstance(row, dict):
        return None
    event, algorithm = row.get("event"), row.get("algorithm")
    numbers = [row.get("estimate", "missing"), row.get("observations", "missing")]
    if not (isinstance(event, str) and isinstance(algorithm, str)):
        return None
    if not all(
        v is None or (isinstance(v, int | float) and not isinstance(v, bool)) for v in numbers
    ):
        return None
    estimate, observations = (math.nan if v is None else float(v) for v in numbers)
    return event, algorithm, Learned(estimate, observations)

"""The table twin ``reactor-drake-table``: the machine ``reactor-drake`` with the reliabilities a
Drake Monte Carlo measured, written by :func:`write_table_machine` (``im-drake analyze --machine
reactor-drake --table FILE``), never by hand."""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path

from analysis.agreement import Key
from analysis.files import write_atomically
from analysis.monte_carlo import Proportion
from im_drake.machine_file import load_machine, shipped_machine_path
from systems.reactor.primitive_specs import SPEC_OF, STATE_NAMES

_ALGORITHM = re.compile(
    r'^\[events\.(?P<event>[^.\]]+)\.algorithms\.(?P<algorithm>"[^"]+"|[^\]]+)\]$'
)


def table_machine_text(measured: Mapping[Key, Proportion], trials: int, seed: int) -> str:
    """The text of ``reactor_drake_table.toml``: ``reactor_drake.toml`` with a reliability per
    algorithm (per context value, ``[clean, fouled]``) after its cost, from ``measured``."""
    source = shipped_machine_path("reactor-drake").read_text(encoding="utf-8").splitlines()
    body = [line for line in source if not line.startswith("#")]
    header = [
        "# The reactor as the Drake simulation makes it, as a table: the events, costs, grammar",
        "# and contexts of `reactor-drake`, with the reliabilities the Drake Monte Carlo measured",
        f"# (`im-drake analyze --machine reactor-drake --table ...`: {trials} episodes per case,",
        f"# seed {seed}; a controller's trials read both sensors). The sensing events have no spec",
        "# of their own (reliability 1). Each list is [clean, fouled]. Generated: do not edit.",
    ]
    lines, table_algorithm = [], None  # (event, algorithm) of the algorithm table we are in
    for line in body:
        if line.startswith('name = "reactor-drake"'):
            line = 'name = "reactor-drake-table"'
        if line.startswith("["):
            match = _ALGORITHM.match(line)
            table_algorithm = (match["event"], match["algorithm"].strip('"')) if match else None
        lines.append(line)
        if table_algorithm is not None and line.startswith("cost ="):
            lines.append(f"reliability = {_reliability(measured, *table_algorithm)}")
    return "\n".join(header + lines) + "\n"


def _reliability(measured: Mapping[Key, Proportion], event: str, algorithm: str) -> str:
    spec = SPEC_OF[event]
    if spec.condition is None:
        return "[1.0, 1.0]"
    parts = []
    for value in spec.condition.names:
        numbers = [measured[(event, algorithm, state, value)].estimate for state in STATE_NAMES]
        parts.append(f"{value} = [{', '.join(f'{x:.3f}' for x in numbers)}]")
    return "{ " + ", ".join(parts) + " }"


def write_table_machine(
    path: Path, measured: Mapping[Key, Proportion], trials: int, seed: int
) -> None:
    """Write the table machine to ``path`` (atomically) and check that it loads."""
    text = table_machine_text(measured, trials, seed)
    write_atomically(path, text.encode("utf-8"))
    load_machine(path)

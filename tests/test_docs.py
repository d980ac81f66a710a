"""The figures docs/design.md quotes are those of the generated files it names."""

from __future__ import annotations

import re
from pathlib import Path

from im_drake.schemes import SCHEMES

ROOT = Path(__file__).resolve().parents[1]


def _scheme_table() -> dict[str, list[str]]:
    """docs/design.md's "Choosing a scheme" table: spec -> its three figure cells."""
    text = (ROOT / "docs" / "design.md").read_text()
    section = text[text.index("**Choosing a scheme.**") :]
    rows = {}
    for line in section.splitlines():
        cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
        if len(cells) == 5 and cells[0].startswith("`"):
            rows[cells[0].strip("`")] = cells[2:]
        elif rows and not line.startswith("|"):
            break
    return rows


def _benchmark() -> tuple[dict[str, str], dict[str, str], dict[str, str]]:
    """bench_learners.txt's figures per scheme spec: observed (on@400 / on@1000 / off@400), the
    untold switch (on@400 / off@800), CPU seconds."""
    text = (ROOT / "docs" / "benchmarks" / "bench_learners.txt").read_text()
    observed, switch, speed = {}, {}, {}
    table = text[text.index("scheme                                on@400") :].split("\n\n")[0]
    for line in table.splitlines()[1:]:
        spec, on400, on1000, _, _, off400 = line.split()
        observed[spec] = f"{on400} / {on1000} / {off400}"
    for match in re.finditer(r"^  (\S+)\s+on@400 (\S+)  off@800 (\S+)$", text, re.MULTILINE):
        switch[match[1]] = f"{match[2]} / {match[3]}"
    for match in re.finditer(r"^  (\S+)\s+CPU\s+(\S+)  \(<= 2", text, re.MULTILINE):
        speed[match[1]] = match[2]
    return observed, switch, speed


def test_the_scheme_table_quotes_the_benchmark_and_names_every_scheme() -> None:
    rows = _scheme_table()
    observed, switch, speed = _benchmark()
    assert {spec.partition(":")[0] for spec in rows} == set(SCHEMES)
    for spec, (stationary, untold, seconds) in rows.items():
        assert stationary == observed.get(spec, "—"), spec
        assert untold == switch.get(spec, "—"), spec
        assert seconds == speed[spec], spec

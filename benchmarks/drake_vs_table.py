"""The learners' Drake-in-the-loop check: does each scheme's fraction of runs at the optimum in
Drake lie in the binomial 95% range the table prediction gives for that many runs?

Reads two ``im-drake compare`` folders, the Drake one and the table prediction (the same schemes
on ``grab-strut-drake-table`` with many runs), and prints one row per scheme and iteration.

Run: ``python3 benchmarks/drake_vs_table.py DRAKE_DIR TABLE_DIR --at 400,800``
(docs/drake-compare/ holds both folders from the run that measured them).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

from scipy import stats


def rows(folder: Path) -> dict[tuple[str, int], float]:
    with (folder / "compare.csv").open() as handle:
        return {
            (row["scheme"], int(row["iteration"])): float(row["within"])
            for row in csv.DictReader(handle)
        }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("drake", type=Path)
    parser.add_argument("table", type=Path)
    parser.add_argument("--at", default="400,800")
    parser.add_argument("--runs", type=int, default=16, help="Drake runs per scheme")
    arguments = parser.parse_args()
    drake, table = rows(arguments.drake), rows(arguments.table)
    print(
        "| scheme | iteration | Drake: runs within 0.01 of J* | table prediction "
        "| 95% range | agrees |"
    )
    print("|---|---|---|---|---|---|")
    for scheme in dict.fromkeys(s for s, _ in drake):
        for at in (int(t) for t in arguments.at.split(",")):
            k = round(drake[(scheme, at)] * arguments.runs)
            p = table[(scheme, at)]
            low, high = stats.binom.interval(0.95, arguments.runs, p)
            agrees = "yes" if low <= k <= high else "no"
            print(
                f"| {scheme} | {at} | {k}/{arguments.runs} | {p:.3f} | {low:.0f}-{high:.0f} "
                f"| {agrees} |"
            )


if __name__ == "__main__":
    main()

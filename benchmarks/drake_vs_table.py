"""The learners' Drake-in-the-loop check: does each scheme's fraction of runs at the optimum in
Drake lie in the binomial 95% range the table prediction gives for that many runs?

Reads ``im-drake compare`` folders: one or more Drake ones, then the table prediction (the same
schemes on ``grab-strut-drake-table`` with many runs), and prints one row per Drake folder, scheme
and iteration. Each Drake folder's number of runs is read from its ``compare.json``.

Run: ``python3 benchmarks/drake_vs_table.py DRAKE_DIR [DRAKE_DIR ...] TABLE_DIR --at 400,800``
(docs/drake-compare/ holds the folders from the runs that measured them).
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from scipy import stats


def rows(folder: Path) -> dict[tuple[str, int], float]:
    with (folder / "compare.csv").open() as handle:
        return {
            (row["scheme"], int(row["iteration"])): float(row["within"])
            for row in csv.DictReader(handle)
        }


def runs_of(folder: Path) -> int:
    return int(json.loads((folder / "compare.json").read_text())["settings"]["runs"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folders", type=Path, nargs="+", help="Drake folders, then the table's")
    parser.add_argument("--at", default="400,800")
    arguments = parser.parse_args()
    if len(arguments.folders) < 2:
        parser.error("give at least one Drake folder and the table prediction's folder")
    *drake_folders, table_folder = arguments.folders
    table = rows(table_folder)
    print(
        "| scheme | iteration | Drake: runs within 0.01 of J* | table prediction "
        "| 95% range | agrees |"
    )
    print("|---|---|---|---|---|---|")
    for folder in drake_folders:
        drake, runs = rows(folder), runs_of(folder)
        for scheme in dict.fromkeys(s for s, _ in drake):
            if (scheme, 1) not in table:
                parser.error(f"{table_folder} has no scheme {scheme!r} of {folder}")
            for at in (int(t) for t in arguments.at.split(",")):
                k = round(drake[(scheme, at)] * runs)
                p = table[(scheme, at)]
                low, high = stats.binom.interval(0.95, runs, p)
                agrees = "yes" if low <= k <= high else "no"
                print(
                    f"| {scheme} | {at} | {k}/{runs} | {p:.3f} | {low:.0f}-{high:.0f} | {agrees} |"
                )


if __name__ == "__main__":
    main()

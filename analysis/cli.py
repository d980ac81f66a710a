"""``im-drake`` commands of the analysis package (registered through the ``im_drake.commands``
entry point): ``report``. Heavy imports happen inside the handlers, so that the core CLI starts
fast and works without this package's optional dependencies."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(commands: argparse._SubParsersAction) -> None:
    report = commands.add_parser(
        "report",
        help="execute the report notebooks and write them as HTML",
        description=(
            "Execute every report notebook (notebooks/NN_name.py, jupytext) at full size, or at "
            "the small test sizes with --small, and write one HTML file per notebook into --out."
        ),
    )
    report.add_argument(
        "--out", type=Path, default=Path("out/report"), help="output folder (default: out/report)"
    )
    report.add_argument("--small", action="store_true", help="run at the small sizes the tests use")
    report.add_argument(
        "--notebooks",
        type=Path,
        default=None,
        help="folder of the notebooks (default: ./notebooks, else the source checkout's)",
    )
    report.set_defaults(handler=_report)


def _report(arguments: argparse.Namespace) -> int:
    from analysis.report import SMALL_PARAMETERS, notebook_paths, run_notebook

    for path in notebook_paths(arguments.notebooks):
        parameters = SMALL_PARAMETERS.get(path.stem, {}) if arguments.small else {}
        run = run_notebook(path, parameters, html_dir=arguments.out)
        print(f"wrote {run.html}")
    return 0

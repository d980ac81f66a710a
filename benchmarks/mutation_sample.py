"""Mutation testing of im_drake's core on a fixed seeded sample of mutmut's mutants.

``mutmut`` (the ``mutation`` extra) writes every mutant of the modules of ``[tool.mutmut.scope]``
in pyproject.toml into ``mutants/``; this script draws a stratified sample from them (the same
mutants for the same seed and source), runs that sample on one core with each module's mutants
tested only by the test files the scope table gives it (and, inside those, only by the tests that
call the mutated function: mutmut's own selection), and writes the kill rate per module to
``docs/benchmarks/mutation.txt``.

A survivor is either a gap in the tests (closed by a test) or equivalent to the original: the
equivalent ones are listed, with the reason, in ``docs/benchmarks/mutation-equivalent.md`` (a line
``- `mutant name`: why``); the kill rate is killed / (sampled - equivalent). A mutant with no test
calling its function counts as survived.

Run from the repository root (about 11 mutants a minute on one core)::

    PYTHONPATH=$PWD python3 benchmarks/mutation_sample.py --seed 0

``--report`` rewrites the report from the results mutmut kept in ``mutants/`` without running;
``--rerun-survivors`` runs again only the sampled mutants neither killed nor timed out (after a
test was added, or a run was stopped: those not yet run are run).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import sys
import time
import tomllib
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
EQUIVALENT = ROOT / "docs" / "benchmarks" / "mutation-equivalent.md"
REPORT = ROOT / "docs" / "benchmarks" / "mutation.txt"
PER_MODULE = 46
"""Mutants sampled per module (the 10 modules of the scope: 460 in all)."""


def scope() -> dict[str, list[str]]:
    """``[tool.mutmut.scope]``: each mutated module and the test files that test it (the one list
    of modules; a module that moves is a one-line change there)."""
    document = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    return {module: list(tests) for module, tests in document["tool"]["mutmut"]["scope"].items()}


def module_name(path: str) -> str:
    """``im_drake/schemes.py`` -> ``im_drake.schemes`` (the prefix of its mutants' names)."""
    return path.removesuffix(".py").replace("/", ".")


def equivalent_mutants() -> dict[str, str]:
    """The mutants judged equivalent, with the reason given."""
    found = {}
    for line in EQUIVALENT.read_text(encoding="utf-8").splitlines():
        match = re.match(r"- `([^`]+)`: (.+)", line)
        if match:
            found[match.group(1)] = match.group(2)
    return found


def configure(modules: dict[str, list[str]]) -> None:
    """mutmut's configuration from pyproject.toml, narrowed to the scope's modules and tests."""
    from mutmut.configuration import config

    cfg = config()
    cfg.only_mutate = list(modules)
    cfg.pytest_add_cli_args_test_selection = sorted(
        {t for tests in modules.values() for t in tests}
    )


def generate(create: bool = True) -> dict[str, list[str]]:
    """Write every mutant into ``mutants/`` (unless not ``create``: those mutmut wrote); the
    names of each module's mutants, in order."""
    from mutmut.__main__ import create_mutants
    from mutmut.configuration import config
    from mutmut.mutation.data import SourceFileMutationData
    from mutmut.utils.file_utils import copy_also_copy_files, copy_src_dir, setup_source_paths

    if create:
        Path("mutants").mkdir(exist_ok=True)
        copy_src_dir()
        copy_also_copy_files()
        setup_source_paths()
        create_mutants(1)
    names = {}
    for path in config().only_mutate:
        data = SourceFileMutationData(path=Path(path))
        data.load()
        names[path] = sorted(data.exit_code_by_key, key=_natural)
    return names


def _natural(name: str) -> tuple[str, int]:
    function, _, number = name.rpartition("__mutmut_")
    return function, int(number)


def sample(names: dict[str, list[str]], seed: int) -> dict[str, list[str]]:
    """``PER_MODULE`` mutants of every module, drawn without replacement (module by module, in
    the scope's order, from one generator seeded with ``seed``)."""
    rng = np.random.default_rng(seed)
    drawn = {}
    for path, all_names in names.items():
        k = min(PER_MODULE, len(all_names))
        index = np.sort(rng.choice(len(all_names), size=k, replace=False))
        drawn[path] = [all_names[i] for i in index]
    return drawn


def scoped_stats(modules: dict[str, list[str]]) -> None:
    """After mutmut's stats are loaded: keep, for each mutated function, only the tests of its
    module's test files (mutmut records every test that calls it)."""
    from mutmut.state import state
    from mutmut.utils.format_utils import get_module_from_key

    allowed = {module_name(path): tuple(f"{t}::" for t in tests) for path, tests in modules.items()}
    for key, tests in state().tests_by_mangled_function_name.items():
        prefixes = allowed.get(get_module_from_key(key), ())
        tests.intersection_update({t for t in tests if t.startswith(prefixes)})


def run(names: list[str], modules: dict[str, list[str]]) -> None:
    """mutmut's ``run`` on the named mutants, one worker, with the scoped test selection."""
    import mutmut.__main__ as mutmut_main

    original = mutmut_main.collect_or_load_stats

    def collect_then_scope(*args, **kwargs):
        original(*args, **kwargs)
        scoped_stats(modules)

    mutmut_main.collect_or_load_stats = collect_then_scope
    try:
        mutmut_main._run(names, max_children=1)
    except SystemExit as stop:  # mutmut exits after a run of named mutants
        if stop.code not in (None, 0):
            raise


def results(names: dict[str, list[str]]) -> dict[str, str]:
    """The status mutmut recorded for every sampled mutant."""
    from mutmut.mutation.data import SourceFileMutationData
    from mutmut.stats import status_by_exit_code

    status = {}
    for path, sampled in names.items():
        data = SourceFileMutationData(path=Path(path))
        data.load()
        for name in sampled:
            status[name] = status_by_exit_code[data.exit_code_by_key.get(name)]
    return status


RUNS = Path("mutants") / "mutation_sample_runs.json"
"""The invocations that produced mutmut's kept results: what each ran, its time, the load."""


def record_run(command: str, mutants: int, seconds: float, fresh: bool) -> list[dict]:
    """Add this invocation to :data:`RUNS` (a full run starts the list again)."""
    runs = [] if fresh or not RUNS.exists() else json.loads(RUNS.read_text(encoding="utf-8"))
    load = os.getloadavg()[0]
    runs.append({"command": command, "mutants": mutants, "seconds": seconds, "load": load})
    RUNS.write_text(json.dumps(runs, indent=1) + "\n", encoding="utf-8")
    return runs


def report(command: str, drawn: dict[str, list[str]], status: dict[str, str]) -> str:
    equivalent = equivalent_mutants()
    runs = json.loads(RUNS.read_text(encoding="utf-8")) if RUNS.exists() else []
    lines = [
        f"# {command}",
        f"# mutmut {_version()}, a seeded sample of {PER_MODULE} mutants per module, one core",
        *(
            f"# ran {r['mutants']} mutants in {r['seconds'] / 60:.1f} min (load average "
            f"{r['load']:.1f} at its end): {r['command']}"
            for r in runs
        ),
        "# kill rate = killed / (sampled - equivalent); a timeout counts as killed, a mutant",
        "# no test calls as survived; equivalent mutants: docs/benchmarks/mutation-equivalent.md",
        "",
        f"{'module':<26}{'sampled':>8}{'killed':>8}{'timeout':>8}{'survived':>9}"
        f"{'equivalent':>11}{'kill rate':>11}",
    ]
    survivors, misjudged = [], []
    totals = Counter()
    for path, sampled in drawn.items():
        counts = Counter()
        for name in sampled:
            s = status[name]
            if name in equivalent and s != "survived":
                misjudged.append(f"{name} ({s})")  # listed, yet not a survivor: look again
            if name in equivalent and s == "survived":
                counts["equivalent"] += 1
            elif s == "killed":
                counts["killed"] += 1
            elif s == "timeout":
                counts["timeout"] += 1
            else:
                counts["survived"] += 1
                survivors.append(f"{name} ({s})")
        counts["sampled"] = len(sampled)
        totals.update(counts)
        lines.append(_row(path, counts))
    lines.append(_row("all", totals))
    lines += ["", f"surviving non-equivalent mutants: {len(survivors)}"]
    lines += [f"  {name}" for name in survivors]
    if misjudged:
        lines += ["", "listed as equivalent but not surviving (counted by their status):"]
        lines += [f"  {name}" for name in misjudged]
    stale = sorted(set(equivalent) - {n for names in drawn.values() for n in names})
    if stale:
        lines += ["", "listed as equivalent but not in this sample (source changed?):"]
        lines += [f"  {name}" for name in stale]
    return "\n".join(lines) + "\n"


def _row(label: str, counts: Counter) -> str:
    live = counts["sampled"] - counts["equivalent"]
    killed = counts["killed"] + counts["timeout"]
    rate = f"{100 * killed / live:.1f} %" if live else "-"
    return (
        f"{label:<26}{counts['sampled']:>8}{counts['killed']:>8}{counts['timeout']:>8}"
        f"{counts['survived']:>9}{counts['equivalent']:>11}{rate:>11}"
    )


def _version() -> str:
    from importlib.metadata import version

    return version("mutmut")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0, help="the sample's seed (default 0)")
    what = parser.add_mutually_exclusive_group()
    what.add_argument("--report", action="store_true", help="only rewrite the report")
    what.add_argument(
        "--rerun-survivors", action="store_true", help="run only the sampled mutants not killed"
    )
    parser.add_argument("--out", type=Path, default=REPORT, help="the report (default %(default)s)")
    args = parser.parse_args(argv)
    try:
        import mutmut  # noqa: F401
    except ImportError:
        parser.error("mutmut is missing: pip install 'im_drake[mutation]'")
    if Path.cwd().resolve() != ROOT:
        parser.error(f"run from the repository root, {ROOT}")

    if args.report and not Path("mutants").is_dir():
        parser.error("--report reads mutmut's mutants/ folder: run the sample first")
    modules = scope()
    configure(modules)
    drawn = sample(generate(create=not args.report), args.seed)
    names = [n for sampled in drawn.values() for n in sampled]
    command = "PYTHONPATH=$PWD python3 benchmarks/mutation_sample.py " + shlex.join(
        ["--seed", str(args.seed)]
    )
    if not args.report:
        if args.rerun_survivors:
            equivalent = equivalent_mutants()
            names = [
                n
                for n, s in results(drawn).items()
                if s not in ("killed", "timeout") and not (s == "survived" and n in equivalent)
            ]
        start = time.monotonic()
        if names:
            run(names, modules)
        this = command + (" --rerun-survivors" if args.rerun_survivors else "")
        record_run(this, len(names), time.monotonic() - start, not args.rerun_survivors)
    text = report(command, drawn, results(drawn))
    args.out.write_text(text, encoding="utf-8")
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

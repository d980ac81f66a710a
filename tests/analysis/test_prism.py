"""The PRISM text (analysis.prism) is written without stormpy: the same text where it is absent."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import stormpy

from analysis.model_checking import (
    pareto_front,
    prism_dtmc,
    prism_mdp,
    storm_optimum,
    verify_learned,
    write_prism,
)
from im_drake.learned import Learned
from im_drake.machine import Machine
from im_drake.machine_file import load_machine
from tests.analysis.learned_machines import mixed_learned

ROOT = Path(__file__).resolve().parents[2]
ON, OFF = (load_machine().state_index(name) for name in ("lights-on", "lights-off"))
"""The shipped Grab-Strut machines' states (by name: the table of them is Drake's)."""

LEARNED = {
    "productions": {"S -> e3 A": 0.7, "S -> e0 A": 0.3, "B -> e2 C": 0.9, "B -> e5 C": 0.1},
    "algorithms": [["e1", "PD", 0.2], ["e1", "PI", 0.8], ["e2", "MSD1", 0.1], ["e2", "MSD2", 0.1]]
    + [["e2", "MSD3", 0.1], ["e2", "MSD4", 0.7], ["e3", "M0", 0.6], ["e3", "M1", 0.4]],
}

WITHOUT_STORMPY = """
import json, sys
sys.modules["stormpy"] = None  # as if stormpy were not installed: importing it fails
from analysis.prism import prism_dtmc, prism_mdp, write_prism
from im_drake.learned import Learned
from im_drake.machine_file import load_machine

machine = load_machine()
given = json.loads(sys.argv[1])
learned = Learned.per_event(given["productions"], {(e, a): p for e, a, p in given["algorithms"]})
write_prism(sys.argv[2], machine, "lights-on")
try:
    import analysis.storm  # noqa: F401
    blocked = False
except ImportError:
    blocked = True
print(json.dumps({
    "mdp": prism_mdp(machine, "lights-off", per="occurrence"),
    "dtmc": prism_dtmc(machine, "lights-on", learned),
    "storm blocked": blocked,
}))
"""


def test_the_prism_text_is_written_without_stormpy(tmp_path: Path) -> None:
    environment = {**os.environ, "PYTHONPATH": str(ROOT)}
    written = tmp_path / "machine.prism"
    process = subprocess.run(
        [sys.executable, "-c", WITHOUT_STORMPY, json.dumps(LEARNED), str(written)],
        capture_output=True,
        text=True,
        env=environment,
        cwd=tmp_path,
        timeout=120,
        check=False,
    )
    assert process.returncode == 0, process.stderr
    texts = json.loads(process.stdout)
    assert texts["storm blocked"]  # the block took effect: the Storm calls cannot be imported
    machine = load_machine()
    learned = Learned.per_event(
        LEARNED["productions"], {(e, a): p for e, a, p in LEARNED["algorithms"]}
    )
    assert texts["mdp"] == prism_mdp(machine, "lights-off", per="occurrence")
    assert texts["dtmc"] == prism_dtmc(machine, "lights-on", learned)
    assert written.read_text(encoding="utf-8") == prism_mdp(machine, "lights-on")
    assert "\nmdp\n" in texts["mdp"] and "\ndtmc\n" in texts["dtmc"]


# ---------------------------------------------------------------------------------------------
# The PRISM text parsed and built by Storm


def test_prism_exports_parse_and_carry_labels_and_rewards(
    grab_strut: Machine, tmp_path: Path
) -> None:
    mdp_path = write_prism(tmp_path / "grab_strut_on.prism", grab_strut, ON)
    dtmc_path = write_prism(tmp_path / "learned.prism", grab_strut, ON, learned=mixed_learned())
    for path, kind in ((mdp_path, "MDP"), (dtmc_path, "DTMC")):
        text = path.read_text()
        assert text.startswith(f"// {kind} of machine 'grab-strut' in environment state 0")
        program = stormpy.parse_prism_program(str(path))
        model = stormpy.build_model(program)
        assert model.labeling.contains_label("done") and model.labeling.contains_label("success")
        assert set(model.reward_models) == {"J", "cost"}
        assert "ctx_" not in text  # no context, no context variable
    assert "const double R_e2_MSD4 = 0.95;" in mdp_path.read_text()
    assert "const double R_e0_rough_prior = 0.4;" in mdp_path.read_text()
    assert prism_mdp(grab_strut, OFF).count("mdp\n") == 1
    assert "\ndtmc\n" in prism_dtmc(grab_strut, OFF, mixed_learned())


def test_context_constants_and_their_selection(drake_table: Machine) -> None:
    text = prism_mdp(drake_table, ON)
    lines = text.splitlines()
    # One constant per (event, algorithm, context value), with the machine file's value ...
    assert "const double R_e2_MSD4_prior = 0.36;  // MSD4 in context prior" in lines
    assert "const double R_e2_MSD4_M1 = 0.94;  // MSD4 in context M1" in lines
    assert "const double R_e5_PI_M0 = 0.56;  // PI in context M0" in lines
    assert not any(line.startswith("const double R_e2_MSD4 =") for line in lines)
    # ... selected by one variable shared by both grasps, which e0 and e3 set when they run.
    assert (
        "formula R_e2_MSD4 = (ctx_e2=1 ? R_e2_MSD4_M0 : (ctx_e2=2 ? R_e2_MSD4_M1 : "
        "R_e2_MSD4_prior));"
    ) in lines
    assert (
        "formula R_e5_PI = (ctx_e2=1 ? R_e5_PI_M0 : (ctx_e2=2 ? R_e5_PI_M1 : R_e5_PI_prior));"
        in (lines)
    )
    assert "  ctx_e2 : [0..2] init 0;  // context value of e2, e5: 0 = prior, 1 = M0, 2 = M1" in (
        lines
    )
    e3_m1 = next(line for line in lines if line.endswith("// S -> e3 A: e3(M1)"))
    assert e3_m1.count("(ctx_e2'=2)") == 2  # success and failure
    e0 = next(line for line in lines if line.endswith("// S -> e0 A: e0(rough-prior)"))
    assert e0.count("(ctx_e2'=0)") == 2
    assert sum("ctx_e2'" in line for line in lines) == 3  # only the sources set it
    # The other state's text differs in the constants only.
    other = prism_mdp(drake_table, OFF).splitlines()
    changed = [a for a, b in zip(lines, other, strict=True) if a != b]
    assert all(line.startswith(("// MDP of", "const double R_")) for line in changed)


def test_invalid_arguments_are_reported(grab_strut: Machine, drake_table: Machine) -> None:
    with pytest.raises(ValueError, match="per must be"):
        prism_mdp(grab_strut, ON, per="task")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rho must be"):
        prism_mdp(grab_strut, ON, rho=-1.0)
    table = {
        (e.id, a.name, s, c): a.reliability_in(c, s)
        for e in drake_table.events
        for a in e.algorithms
        for c in e.context_values
        for s in range(2)
    }
    missing = {k: v for k, v in table.items() if k != ("e2", "MSD3", ON, "M1")}
    named = "event 'e2', algorithm 'MSD3', context 'M1' in state 0"
    for check in (prism_mdp, storm_optimum, pareto_front):
        with pytest.raises(ValueError, match=named):
            check(drake_table, ON, missing)
    with pytest.raises(ValueError, match=named):
        verify_learned(drake_table, ON, mixed_learned(), missing)
    outside = dict(table)
    outside[("e5", "PI", ON, "prior")] = 1.5
    with pytest.raises(ValueError, match="outside"):
        storm_optimum(drake_table, ON, outside)

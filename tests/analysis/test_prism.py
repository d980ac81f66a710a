"""The PRISM text (analysis.prism) is written without stormpy: the same text where it is absent."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from analysis.prism import prism_dtmc, prism_mdp
from im_drake.design import LearnedProbabilities
from im_drake.machine import load_machine

ROOT = Path(__file__).resolve().parents[2]

LEARNED = {
    "productions": {"S -> e3 A": 0.7, "S -> e0 A": 0.3, "B -> e2 C": 0.9, "B -> e5 C": 0.1},
    "algorithms": [["e1", "PD", 0.2], ["e1", "PI", 0.8], ["e2", "MSD1", 0.1], ["e2", "MSD2", 0.1]]
    + [["e2", "MSD3", 0.1], ["e2", "MSD4", 0.7], ["e3", "M0", 0.6], ["e3", "M1", 0.4]],
}

WITHOUT_STORMPY = """
import json, sys
sys.modules["stormpy"] = None  # as if stormpy were not installed: importing it fails
from analysis.prism import prism_dtmc, prism_mdp, write_prism
from im_drake.design import LearnedProbabilities
from im_drake.machine import load_machine

machine = load_machine()
given = json.loads(sys.argv[1])
learned = LearnedProbabilities(given["productions"], {(e, a): p for e, a, p in given["algorithms"]})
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
    learned = LearnedProbabilities(
        LEARNED["productions"], {(e, a): p for e, a, p in LEARNED["algorithms"]}
    )
    assert texts["mdp"] == prism_mdp(machine, "lights-off", per="occurrence")
    assert texts["dtmc"] == prism_dtmc(machine, "lights-on", learned)
    assert written.read_text(encoding="utf-8") == prism_mdp(machine, "lights-on")
    assert "\nmdp\n" in texts["mdp"] and "\ndtmc\n" in texts["dtmc"]

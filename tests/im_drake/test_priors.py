"""Model-informed priors read directly (im_drake.priors): the values and strengths each kind of
file gives, the bound-derived strength at its clips, and each refusal's exact line. The CLI's
``--prior`` is tested end to end in test_compare.py."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from im_drake.machine import MachineError
from im_drake.machine_file import load_machine
from im_drake.priors import (
    DEFAULT_STRENGTH,
    MAX_STRENGTH,
    MIN_STRENGTH,
    load_prior,
    strength_from_bound,
)
from tests.im_drake.commands import assert_one_line_error, learn, machine_text, run

MACHINE = load_machine("grab-strut-drake-table")
HEADER = "event,algorithm,state,condition,model_point,model_bound\n"


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_strength_from_a_bound_is_the_beta_of_half_the_gap() -> None:
    # sigma = 0.1: n = 0.7 * 0.3 / 0.01 - 2 = 19
    assert strength_from_bound(0.7, 0.5) == pytest.approx(19.0, abs=1e-12)
    assert strength_from_bound(0.5, 0.5) == DEFAULT_STRENGTH  # no gap
    assert strength_from_bound(0.5, 0.6) == DEFAULT_STRENGTH  # a bound above the point
    assert strength_from_bound(0.5, float("nan")) == DEFAULT_STRENGTH
    assert strength_from_bound(0.5, float("-inf")) == DEFAULT_STRENGTH
    assert strength_from_bound(0.5, 0.0) == MIN_STRENGTH  # n = 0.25 / 0.0625 - 2 = 2
    assert strength_from_bound(0.5, 0.1) == pytest.approx(0.25 / 0.04 - 2.0, abs=1e-12)
    assert strength_from_bound(0.5, -0.5) == MIN_STRENGTH  # n = 1 - 2 clipped up
    assert strength_from_bound(0.5, 0.45) == MAX_STRENGTH  # n = 398 clipped down
    assert isinstance(strength_from_bound(0.5, 0.45), float)


def test_an_agreement_table_gives_points_and_strengths_per_state_and_condition(
    tmp_path: Path,
) -> None:
    path = _write(
        tmp_path,
        "agreement.csv",
        HEADER
        + "e2,MSD4,lights-on,M0,0.7,0.5\n"
        + "e2,MSD4,lights-off,M0,0.6,\n"
        + "e1,PI,lights-off,,0.9,0.95\n",
    )
    belief = load_prior(path, MACHINE)
    assert belief.reliability == {
        ("e2", "MSD4", 0, "M0"): 0.7,
        ("e2", "MSD4", 1, "M0"): 0.6,
        ("e1", "PI", 1, ""): 0.9,
    }
    assert belief.strength == {
        ("e2", "MSD4", 0, "M0"): pytest.approx(19.0, abs=1e-12),
        ("e2", "MSD4", 1, "M0"): DEFAULT_STRENGTH,  # no bound
        ("e1", "PI", 1, ""): DEFAULT_STRENGTH,  # a bound above the point
    }
    assert belief.source == str(path)
    fixed = load_prior(path, MACHINE, strength=0.0)
    assert set(fixed.strength.values()) == {0.0}


def test_a_toml_prior_gives_one_list_per_state_or_a_table_per_context_value(
    tmp_path: Path,
) -> None:
    path = _write(
        tmp_path,
        "prior.toml",
        "strength = 8\n"
        "[e1.PI]\nreliability = [0.9, 0.8]\n"
        "[e2.MSD4]\nreliability = { M0 = [0.5, 0.25] }\nstrength = 3\n"
        "[e3.M1]\nreliability = [1, 0]\nstrength = 0\n",
    )
    belief = load_prior(path, MACHINE)
    assert belief.reliability == {
        ("e1", "PI", 0, ""): 0.9,
        ("e1", "PI", 1, ""): 0.8,
        ("e2", "MSD4", 0, "M0"): 0.5,
        ("e2", "MSD4", 1, "M0"): 0.25,
        ("e3", "M1", 0, ""): 1.0,
        ("e3", "M1", 1, ""): 0.0,
    }
    assert belief.strength[("e1", "PI", 1, "")] == 8.0  # the file's default
    assert belief.strength[("e2", "MSD4", 0, "M0")] == 3.0  # the algorithm's own
    assert belief.strength[("e3", "M1", 0, "")] == 0.0
    assert load_prior(path, MACHINE, strength=5.5).strength[("e2", "MSD4", 1, "M0")] == 5.5
    every = _write(tmp_path, "every.toml", "[e2.MSD1]\nreliability = [0.5, 0.4]\n")
    given = load_prior(every, MACHINE)
    values = MACHINE.event("e2").context_values
    assert sorted(given.reliability) == sorted(
        ("e2", "MSD1", s, v) for s in (0, 1) for v in values
    )  # one list: the same in every context value
    assert set(given.strength.values()) == {DEFAULT_STRENGTH}


@pytest.mark.parametrize("strength", [-1.0, float("nan"), float("inf")])
def test_a_negative_or_non_finite_strength_option_is_refused(tmp_path: Path, strength) -> None:
    path = _write(tmp_path, "p.toml", "[e1.PI]\nreliability = [0.9, 0.8]\n")
    with pytest.raises(MachineError, match=r"^--prior-strength must be a finite number >= 0, got"):
        load_prior(path, MACHINE, strength=strength)


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        ("a.csv", HEADER, "the prior file gives no reliability for 'grab-strut-drake-table'"),
        ("p.toml", "strength = 4\n", "the prior file gives no reliability for"),
        (
            "a.csv",
            "event,algorithm,state,model_point\n",
            "not an agreement table: missing column(s) condition (write one with",
        ),
        ("a.csv", HEADER + "e1,PI,dusk,,0.9,\n", "line 2: unknown environment state 'dusk'"),
        (
            "a.csv",
            HEADER + "e1,PI,lights-on,,0.9,\ne1,PI,lights-on,,0.8,\n",
            "line 3: e1 PI in state ",
        ),
        (
            "a.csv",
            HEADER + "e2,MSD4,lights-on,M0,0.9,\ne2,MSD4,lights-on,M0,0.8,\n",
            "line 3: e2 MSD4 in state 'lights-on' (condition 'M0') is given twice (lines 2 and "
            "3): keep one of the rows",
        ),
        ("a.csv", HEADER + "e1,PI,lights-on,,0.9,x\n", "line 2, model_bound: 'x' is not a number"),
        (
            "a.csv",
            HEADER + "e1,PI,lights-on,,-0.1,\n",
            "line 2, model_point: reliability '-0.1' is",
        ),
        ("a.csv", HEADER + "e1,PI,lights-on,,nan,\n", "reliability 'nan' is outside [0, 1]"),
        ("p.toml", "[e1.PI]\nreliability = [true, 0.5]\n", "reliability True is outside [0, 1]"),
        ("p.toml", "[e1.PI]\nreliability = [1.5, 0.5]\n", "[e1.PI]: reliability 1.5 is outside"),
        ("p.toml", "[e1]\nPI = 0.5\n", "[e1.PI] must be a table with 'reliability'"),
        ("p.toml", "[e1.PI]\nstrength = 2\n", "[e1.PI] needs 'reliability' (a list per state)"),
        ("p.toml", "[e1.PI]\nreliability = 0.5\n", "[e1.PI]: give a list of 2 reliabilities"),
        ("p.toml", "strength = true\n", "strength must be a number >= 0, got True"),
        ("p.toml", "strength = 'a'\n", "strength must be a number >= 0, got 'a'"),
        ("p.toml", "strength = nan\n", "strength must be a number >= 0, got nan"),
        (
            "p.toml",
            "[e1.PI]\nreliability = [0.5, 0.5]\nstrength = -2\n",
            "[e1.PI] strength must be a number >= 0, got -2",
        ),
        (
            "p.toml",
            "[e2.MSD4]\nreliability = { M7 = [0.5, 0.5] }\n",
            "[e2.MSD4]: e2 has no context value 'M7'",
        ),
    ],
)
def test_a_bad_prior_file_is_refused_naming_the_file_and_the_place(
    tmp_path: Path, name: str, text: str, message: str
) -> None:
    path = _write(tmp_path, name, text)
    with pytest.raises(MachineError, match=f"^{re.escape(str(path))}: .*{re.escape(message)}"):
        load_prior(path, MACHINE)


def test_a_prior_file_that_cannot_be_read_is_refused(tmp_path: Path) -> None:
    with pytest.raises(MachineError, match="cannot read the prior file|prior file"):
        load_prior(tmp_path / "missing.toml", MACHINE)
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff\xfe[e1.PI]\n")
    with pytest.raises(MachineError) as refused:
        load_prior(bad, MACHINE)
    assert str(refused.value).startswith(f"{bad}: cannot read the prior file ('utf-8' codec")


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        (
            "a.csv",
            HEADER + "e22,PI,lights-on,,0.9,\n",
            "line 2: unknown event 'e22': did you mean 'e2'? (events of 'grab-strut-drake-table': "
            "e0, e1, e2, e3, e4, e5)",
        ),
        (
            "a.csv",
            HEADER + "e1,PII,lights-on,,0.9,\n",
            "line 2: event 'e1' has no algorithm 'PII': did you mean 'PI'? (algorithms: PD, PI)",
        ),
        (
            "p.toml",
            "[e1.PD]\nreliability = [0.5, 0.5]\nstrenght = 2\n",
            "[e1.PD]: unknown key(s) strenght: did you mean 'strength'? (keys: reliability, "
            "strength)",
        ),
        (
            "p.toml",
            "[e2.MSD4]\nreliability = { M7 = [0.5, 0.5] }\n",
            "[e2.MSD4]: e2 has no context value 'M7': (values: 'prior', 'M0', 'M1')",
        ),
        (
            "p.toml",
            "[e1.PD]\nreliability = [0.5, 0.5]\nweight = 2\nalso = 1\n",
            "[e1.PD]: unknown key(s) also, weight: ",
        ),
    ],
)
def test_unknown_names_are_refused_with_what_is_known(
    tmp_path: Path, name: str, text: str, message: str
) -> None:
    path = _write(tmp_path, name, text)
    with pytest.raises(MachineError) as refused:
        load_prior(path, MACHINE)
    assert str(refused.value).startswith(f"{path}: {message}")


def test_a_prior_path_that_is_not_a_regular_file_is_refused(tmp_path: Path) -> None:
    with pytest.raises(MachineError, match=rf"^{re.escape(str(tmp_path))}: is a folder, not a"):
        load_prior(tmp_path, MACHINE)
    file = _write(tmp_path, "file.toml", "")
    with pytest.raises(MachineError, match=r"cannot read the prior file \(Not a directory\)$"):
        load_prior(file / "prior.toml", MACHINE)


def test_an_agreement_table_names_a_state_by_name_or_index(tmp_path: Path) -> None:
    """The state column is read by the one state parser: a name, or an index as the error's list
    of known states offers it."""
    by_index = _write(tmp_path, "index.csv", HEADER + "e1,PI,1,,0.9,\n")
    by_name = _write(tmp_path, "name.csv", HEADER + "e1,PI,lights-off,,0.9,\n")
    assert load_prior(by_index, MACHINE).reliability == load_prior(by_name, MACHINE).reliability
    assert load_prior(by_index, MACHINE).reliability == {("e1", "PI", 1, ""): 0.9}
    out_of_range = _write(tmp_path, "two.csv", HEADER + "e1,PI,2,,0.9,\n")
    with pytest.raises(MachineError, match=r"line 2: unknown environment state '2' \(known: 0"):
        load_prior(out_of_range, MACHINE)


@pytest.mark.parametrize("strength", ["-1", "-0.5", "nan", "inf"])
def test_a_negative_or_non_finite_prior_strength_is_one_line(
    tmp_path: Path, capsys, strength: str
) -> None:
    path = tmp_path / "m.toml"
    path.write_text(machine_text())
    prior = tmp_path / "prior.toml"
    prior.write_text("[e1.A]\nreliability = [0.9, 0.8]\n")
    out = tmp_path / "out"
    argv = learn(path, out, "--prior", str(prior), "--prior-strength", strength)
    code, _, stderr = run(argv, capsys)
    assert_one_line_error(code, stderr, "--prior-strength must be a finite number >= 0, got")
    assert not out.exists()
    code, _, stderr = run(learn(path, out, "--prior", str(prior), "--prior-strength", "0"), capsys)
    assert code == 0, stderr  # zero pseudo-observations: the bound itself


def test_a_prior_row_given_twice_is_refused_naming_both_lines(tmp_path: Path, capsys) -> None:
    path = tmp_path / "m.toml"
    path.write_text(machine_text())
    prior = tmp_path / "prior.csv"
    prior.write_text(
        "event,algorithm,state,condition,model_point,model_bound\n"
        "e1,A,on,,0.9,0.8\ne1,B,on,,0.7,0.6\ne1,A,on,,0.2,0.1\n"
    )
    code, _, stderr = run(learn(path, tmp_path / "out", "--prior", str(prior)), capsys)
    assert_one_line_error(
        code, stderr, f"{prior}: line 4: e1 A in state 'on' is given twice (lines 2 and 4)"
    )
    assert not (tmp_path / "out").exists()

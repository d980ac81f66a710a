"""The machine file (im_drake.machine_file): the shipped Grab-Strut machine, every validation
error."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from im_drake.machine import MachineError
from im_drake.machine_file import MAX_RHO, MAX_TASKS, load_machine, machine_from_dict, parse_machine
from im_drake.synthetic import chain_of_choices, deep_chain
from tests.im_drake.commands import assert_one_line_error, learn, machine_text, run

VALID = """
[machine]
name = "toy"
rho = 1.0
states = ["on", "off"]

[events.e1]
description = "move"
[events.e1.algorithms.PD]
cost = 0.1
reliability = [0.85, 0.85]
[events.e1.algorithms.PI]
cost = 0.1
reliability = [0.95, 0.95]

[events.e2]
description = "grab"
[events.e2.algorithms.MSD1]
cost = 0.2
reliability = [0.8, 0.9]

[grammar]
start = "S"
productions = [
  { lhs = "S", rhs = ["e1", "B"], p = 0.5 },
  { lhs = "S", rhs = ["e2", "B"], p = 0.5 },
  { lhs = "B", rhs = ["e2"], p = 1.0 },
]
"""


def test_the_paper_machine_has_its_four_tasks_in_production_order() -> None:
    machine = load_machine()
    assert machine.name == "grab-strut"
    assert machine.states == ("lights-on", "lights-off")
    tasks = [str(task) for task in machine.grammar.tasks()]
    assert tasks == [
        "e3 e4 e1 e2 e4 e1",
        "e3 e4 e1 e5 e4 e1",
        "e0 e4 e1 e2 e4 e1",
        "e0 e4 e1 e5 e4 e1",
    ]
    assert [t.productions for t in machine.grammar.tasks()] == [
        (0, 2, 3, 5),
        (0, 2, 4, 5),
        (1, 2, 3, 5),
        (1, 2, 4, 5),
    ]
    assert machine.grammar.nonterminals == ("S", "A", "B", "C")
    assert machine.event("e2").algorithms[3].reliability == (0.95, 0.80)


def test_a_valid_machine_loads() -> None:
    machine = parse_machine(VALID)
    assert [str(t) for t in machine.grammar.tasks()] == ["e1 e2", "e2 e2"]
    assert machine.cost_function(0.9, 0.2) == pytest.approx(0.3)


def test_the_cost_function_weighs_the_cost_by_rho() -> None:
    """``J = 1 - R + rho C`` with rho not 1 (the shipped machines have rho = 1)."""
    machine = parse_machine(VALID.replace("rho = 1.0", "rho = 0.25"))
    assert machine.rho == 0.25
    assert machine.cost_function(0.9, 0.2) == pytest.approx(1.0 - 0.9 + 0.25 * 0.2, abs=1e-15)


def edit(old: str, new: str) -> str:
    assert old in VALID, old
    return VALID.replace(old, new)


INVALID = {
    "unparsable TOML": (VALID + "\n[[broken", r"not valid TOML"),
    "unknown event on a right-hand side": (
        edit('rhs = ["e2"], p = 1.0', 'rhs = ["e9"], p = 1.0'),
        r"production 2 \(B -> e9\): unknown symbol 'e9'",
    ),
    "unknown non-terminal on a right-hand side": (
        edit('rhs = ["e1", "B"]', 'rhs = ["e1", "Q"]'),
        r"production 0 \(S -> e1 Q\): unknown symbol 'Q'",
    ),
    "conflict set not summing to 1": (
        edit('rhs = ["e2", "B"], p = 0.5', 'rhs = ["e2", "B"], p = 0.6'),
        r"conflict set 'S': probabilities sum to 1\.1, not 1",
    ),
    "negative probability": (
        edit('rhs = ["e1", "B"], p = 0.5', 'rhs = ["e1", "B"], p = -0.5'),
        r"production 0 \(S -> e1 B\): probability -0\.5 is outside \[0, 1\]",
    ),
    "negative cost": (
        edit("cost = 0.2", "cost = -0.2"),
        r"\[events\.e2\.algorithms\.MSD1\.cost\] must be >= 0",
    ),
    "negative rho": (edit("rho = 1.0", "rho = -1.0"), r"\[machine\.rho\] must be >= 0"),
    "reliability above 1": (
        edit("reliability = [0.8, 0.9]", "reliability = [0.8, 1.2]"),
        r"\[events\.e2\.algorithms\.MSD1\.reliability\] reliability 1\.2 for state 1 is outside",
    ),
    "reliability of the wrong length": (
        edit("reliability = [0.8, 0.9]", "reliability = [0.8]"),
        r"\[events\.e2\.algorithms\.MSD1\.reliability\] must be a list of 2 reliabilities",
    ),
    "event with no algorithm": (
        VALID + '\n[events.e7]\ndescription = "idle"\n',
        r"\[events\.e7\] event 'e7' has no algorithm",
    ),
    "events used by no production": (
        VALID.replace(
            "[grammar]",
            "[events.e7.algorithms.A]\ncost = 0.0\nreliability = [1.0, 1.0]\n"
            "[events.e8.algorithms.A]\ncost = 0.0\nreliability = [1.0, 1.0]\n\n[grammar]",
        ),
        r"\[events\.e7\] event\(s\) 'e7', 'e8' declared but used by no production of the "
        r"grammar: use each in a production or remove its \[events\.ID\] table",
    ),
    "unreachable non-terminal": (
        edit("productions = [", 'productions = [\n  { lhs = "Z", rhs = ["e1"], p = 1.0 },'),
        r"non-terminal\(s\) 'Z' cannot be reached from the start symbol 'S'",
    ),
    "unproductive non-terminal": (
        edit('{ lhs = "B", rhs = ["e2"], p = 1.0 },', '{ lhs = "B", rhs = ["e2", "B"], p = 1.0 },'),
        r"non-terminal\(s\) 'S', 'B' never derive a string of events",
    ),
    "recursive grammar": (
        edit(
            '{ lhs = "B", rhs = ["e2"], p = 1.0 },',
            '{ lhs = "B", rhs = ["e2"], p = 0.5 },\n  { lhs = "B", rhs = ["e1", "B"], p = 0.5 },',
        ),
        r"the grammar is recursive \(B -> B\)",
    ),
    "non-terminal before the end of a right-hand side": (
        edit('rhs = ["e1", "B"]', 'rhs = ["B", "e1"]'),
        r"non-terminal 'B' must be the last symbol",
    ),
    "repeated production": (
        edit(
            '{ lhs = "B", rhs = ["e2"], p = 1.0 },',
            '{ lhs = "B", rhs = ["e2"], p = 0.5 },\n  { lhs = "B", rhs = ["e2"], p = 0.5 },',
        ),
        r"production 3 \(B -> e2\) repeats production 2",
    ),
    "event as a left-hand side": (
        edit(
            '{ lhs = "B", rhs = ["e2"], p = 1.0 },',
            '{ lhs = "B", rhs = ["e2"], p = 1.0 },\n  { lhs = "e2", rhs = ["e1"], p = 1.0 },',
        ),
        r"production 3 \(e2 -> e1\): left-hand side 'e2' is an event \(a terminal\); use a "
        r"non-terminal",
    ),
    "missing start production": (
        edit('start = "S"', 'start = "T"'),
        r"start symbol 'T' has no production",
    ),
    "event as the start symbol": (
        edit('start = "S"', 'start = "e1"'),
        r"start symbol 'e1' is an event \(a terminal\); start must be a non-terminal",
    ),
    "missing grammar": (VALID.split("[grammar]")[0], r"missing table \[grammar\]"),
    "machine not a table": (
        'machine = "x"\n[events.e1]' + VALID.split("[events.e1]")[1],
        r"\[machine\] must be a table, got 'x': replace 'machine = \.\.\.' by the table",
    ),
    "grammar not a table": (
        "grammar = 3\n" + VALID.split("[grammar]")[0],
        r"\[grammar\] must be a table",
    ),
}


@pytest.mark.parametrize("case", sorted(INVALID))
def test_invalid_machines_are_rejected_naming_the_place(case: str) -> None:
    text, message = INVALID[case]
    with pytest.raises(MachineError, match=message) as caught:
        parse_machine(text, source="toy.toml")
    assert str(caught.value).startswith("toy.toml")


def test_a_missing_file_is_a_machine_error(tmp_path) -> None:
    with pytest.raises(MachineError, match=re.escape(str(tmp_path / "none.toml"))):
        load_machine(tmp_path / "none.toml")


def test_missing_reliabilities_are_listed_on_one_line_with_how_many_more() -> None:
    bare = VALID.replace("reliability = [0.85, 0.85]\n", "").replace(
        "reliability = [0.95, 0.95]\n", ""
    )
    machine = parse_machine(bare.replace("reliability = [0.8, 0.9]\n", ""))
    assert not machine.has_reliabilities
    keys = ["events.e1.algorithms.PD", "events.e1.algorithms.PI", "events.e2.algorithms.MSD1"]
    assert machine.missing_reliabilities == keys
    assert machine.missing_reliabilities_listed() == ", ".join(keys)  # 3 shown: all
    assert machine.missing_reliabilities_listed(2) == f"{keys[0]}, {keys[1]} and 1 more"
    assert machine.missing_reliabilities_listed(1) == f"{keys[0]} and 2 more"
    assert parse_machine(VALID).missing_reliabilities_listed() == ""


def test_a_machine_path_that_is_not_a_regular_file_is_a_machine_error(tmp_path) -> None:
    with pytest.raises(MachineError) as refused:
        load_machine(tmp_path)
    assert str(refused.value) == (
        f"{tmp_path}: is a folder, not a regular file: give the machine file as a file"
    )


def test_occurrence_contexts_need_one_algorithm_per_occurrence() -> None:
    machine = load_machine("grab-strut-drake-table")
    task = machine.grammar.tasks()[0]
    algorithms = [machine.event(e).algorithms[0].name for e in task.events]
    assert len(machine.occurrence_contexts(task, algorithms)) == len(task.events)
    with pytest.raises(ValueError, match="zip"):
        machine.occurrence_contexts(task, algorithms[:-1])


_CONTEXT = '[events.e2.context]\nvalues = { x = ["e1:PD"], y = ["e1:PI"] }\n'
EXACT = {
    "missing cost": (
        edit("[events.e2.algorithms.MSD1]\ncost = 0.2\n", "[events.e2.algorithms.MSD1]\n"),
        "[events.e2.algorithms.MSD1] missing 'cost': add cost = <number >= 0>",
    ),
    "a table of reliabilities without a context": (
        edit("reliability = [0.8, 0.9]", "reliability = { a = [0.8, 0.9] }"),
        "[events.e2.algorithms.MSD1.reliability] a table of reliabilities per context value "
        "needs a [context] on the event; give a list with one reliability per state instead",
    ),
    "a table of reliabilities for other context values": (
        edit("[events.e2.algorithms.MSD1]", _CONTEXT + "[events.e2.algorithms.MSD1]").replace(
            "reliability = [0.8, 0.9]", "reliability = { x = [0.8, 0.9], z = [0.1, 0.1] }"
        ),
        "[events.e2.algorithms.MSD1.reliability] needs one entry per context value (x, y); "
        "missing y; unknown z",
    ),
    "a cost above the limit": (
        edit("cost = 0.2", "cost = 1e300"),
        "[events.e2.algorithms.MSD1.cost] must be <= 1e+06 (the limit that keeps J = 1 - R + "
        "rho C finite), got 1e+300",
    ),
    "an unknown algorithm key": (
        edit("cost = 0.2", "cost = 0.2\ncots = 1"),
        "[events.e2.algorithms.MSD1] unknown key 'cots': did you mean 'cost'? (known: cost, "
        "reliability)",
    ),
    "an unknown event key": (
        edit('description = "grab"', 'description = "grab"\ndescriptio = "x"'),
        "[events.e2] unknown key 'descriptio': did you mean 'description'? (known: "
        "description, algorithms, context)",
    ),
    "an unknown event key after an event that is not a table": (
        edit("[events.e1]\n", '[events]\ne0 = "x"\n\n[events.e1]\n').replace(
            'description = "grab"', 'description = "grab"\ndescriptio = "x"'
        ),
        "[events.e2] unknown key 'descriptio': did you mean 'description'? (known: "
        "description, algorithms, context)",
    ),
    "two unreachable non-terminals": (
        edit(
            "productions = [",
            'productions = [\n  { lhs = "Z", rhs = ["e1"], p = 1.0 },\n'
            '  { lhs = "Y", rhs = ["e2"], p = 1.0 },',
        ),
        "[grammar] non-terminal(s) 'Z', 'Y' cannot be reached from the start symbol 'S': remove "
        "their productions or derive them from 'S'",
    ),
    "an unknown production key": (
        edit('{ lhs = "B", rhs = ["e2"], p = 1.0 }', '{ lhs = "B", rhs = ["e2"], p = 1.0, q = 2 }'),
        "[grammar] production 2: unknown key 'q': (known: lhs, rhs, p)",
    ),
    "a context that is not a table": (
        edit('description = "grab"', 'description = "grab"\ncontext = 1'),
        '[events.e2.context] must be a table such as { values = { prior = ["e0"], stereo = '
        '["e3:M0", "e3:M1"] } }',
    ),
    "an empty list of productions": (
        VALID.split("productions = [")[0] + "productions = []\n",
        "[grammar] 'productions' must be a non-empty list of {lhs, rhs, p} tables",
    ),
    "productions that are not a list": (
        VALID.split("productions = [")[0] + 'productions = "S -> e1"\n',
        "[grammar] 'productions' must be a non-empty list of {lhs, rhs, p} tables",
    ),
    "an unknown grammar key": (
        edit('start = "S"', 'start = "S"\nstrat = "S"'),
        "[grammar] unknown key 'strat': did you mean 'start'? (known: start, productions)",
    ),
}


@pytest.mark.parametrize("case", sorted(EXACT))
def test_invalid_machines_get_their_whole_message(case: str) -> None:
    text, message = EXACT[case]
    with pytest.raises(MachineError) as caught:
        parse_machine(text, source="toy.toml")
    assert str(caught.value) == f"toy.toml: {message}"


def _per_state(states: str) -> str:
    return "[" + ", ".join(["0.9"] * (states.count(",") + 1)) + "]"


@pytest.mark.parametrize("states", ['["on", "on"]', '["a", "b", "a"]'])
def test_duplicate_state_names_are_refused(states: str) -> None:
    with pytest.raises(MachineError, match=r"\[machine.states\] state names must be distinct"):
        parse_machine(machine_text(states=states, reliability=_per_state(states)))


@pytest.mark.parametrize("states", ['["", "off"]', '["on", "   "]', '["\\t"]'])
def test_blank_state_names_are_refused(states: str) -> None:
    with pytest.raises(MachineError, match=r"\[machine.states\] must be a non-empty list of state"):
        parse_machine(machine_text(states=states, reliability=_per_state(states)))


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ('name = "toy"', 'name = "   "', "[machine] 'name' must be a non-empty string"),
        ('name = "toy"', 'name = ""', "[machine] 'name' must be a non-empty string"),
        ('start = "S"', 'start = " "', "[grammar] 'start' must be a non-empty string"),
    ],
)
def test_blank_machine_and_start_names_are_refused(old: str, new: str, key: str) -> None:
    with pytest.raises(MachineError, match=re.escape(key)):
        parse_machine(machine_text().replace(old, new))


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        ({"rho": "nan"}, "[machine.rho] the value must be a finite number, got nan"),
        ({"cost": "nan"}, "[events.e1.algorithms.A.cost] the value must be a finite number"),
        ({"reliability": "[nan, 0.5]"}, "each reliability must be a finite number, got nan"),
        ({"reliability": "[0.5, inf]"}, "each reliability must be a finite number, got inf"),
    ],
)
def test_non_finite_numbers_are_refused_as_such(overrides: dict[str, str], key: str) -> None:
    """nan passes every comparison (``nan < 0`` and ``nan > 1e6`` are both false): only the
    finiteness check refuses a rho or a cost of nan."""
    with pytest.raises(MachineError, match=re.escape(key)):
        parse_machine(machine_text(**overrides))


def test_a_production_probability_of_nan_is_refused_as_such() -> None:
    text = machine_text().replace("p = 1.0", "p = nan")
    with pytest.raises(MachineError, match=r"production 0 \(S -> e1\): 'p' must be a finite"):
        parse_machine(text)


def cyclic_chain(levels: int) -> str:
    """:func:`~im_drake.synthetic.deep_chain` closed into a cycle: its last non-terminal may
    also go back to N0."""
    last = f'{{ lhs = "N{levels}", rhs = ["e1"], p = 1.0 }}'
    either = last.replace("1.0", "0.5")
    back = f'{{ lhs = "N{levels}", rhs = ["e1", "N0"], p = 0.5 }}'
    return deep_chain(levels).replace(last, f"{either},\n{back}")


def test_deep_grammar_loads(tmp_path: Path, capsys) -> None:
    assert sys.getrecursionlimit() <= 1000 * 3  # so a recursive derivation would fail here
    machine = parse_machine(deep_chain(3000))
    (task,) = machine.grammar.tasks()
    assert task.productions == tuple(range(3001)) and len(task.events) == 3001
    with pytest.raises(ValueError, match=r"the grammar is recursive \(N0 -> N1 -> .* -> N0\)"):
        parse_machine(cyclic_chain(3000))
    path = tmp_path / "chain.toml"
    path.write_text(deep_chain(1000))
    code, stdout, _ = run(learn(path, tmp_path / "out"), capsys)
    assert code == 0 and (tmp_path / "out" / "summary.json").is_file()


@pytest.mark.parametrize(
    ("overrides", "fragment"),
    [
        ({"event": '"e1 @ x"'}, "event id 'e1 @ x' contains '@'"),
        ({"event": '"e(1)"'}, "event id 'e(1)' contains '('"),
        ({"event": '"e1:x"'}, "event id 'e1:x' contains ':'"),
        ({"event": '"e->1"'}, "event id 'e->1' contains '->'"),
        ({"event": '"e 1"'}, "event id 'e 1' holds white space"),
        ({"algorithm": '"M(0)"'}, "algorithm name 'M(0)' contains '('"),
        ({"algorithm": '"M0:1"'}, "algorithm name 'M0:1' contains ':'"),
        ({"start": "S @ T"}, "non-terminal 'S @ T' contains '@'"),
        ({"start": "S\\tT"}, "non-terminal 'S\\tT' holds white space"),
    ],
)
def test_reserved_separators_in_names_are_refused_at_load(
    tmp_path: Path, capsys, overrides: dict[str, str], fragment: str
) -> None:
    path = tmp_path / "m.toml"
    text = machine_text(**overrides)
    if "event" in overrides:  # the rhs names the event by its bare id
        text = text.replace(f'["{overrides["event"]}"]', f"[{overrides['event']}]")
    path.write_text(text)
    out = tmp_path / "deep" / "out"
    code, _, stderr = run(learn(path, out, "--coordination", "task"), capsys)
    assert_one_line_error(code, stderr, str(path), fragment, "rename it")
    assert not (tmp_path / "deep").exists()


@pytest.mark.parametrize(
    ("overrides", "fragment"),
    [
        ({"rho": "1e308"}, "[machine.rho] must be <= 1e+06"),
        ({"rho": str(MAX_RHO * 1.5)}, "[machine.rho] must be <= 1e+06"),
        ({"cost": "1e300"}, "[events.e1.algorithms.A.cost] must be <= 1e+06"),
    ],
)
def test_numbers_that_overflow_J_are_refused_naming_the_limit(
    tmp_path: Path, capsys, overrides: dict[str, str], fragment: str
) -> None:
    path = tmp_path / "m.toml"
    path.write_text(machine_text(**overrides))
    code, _, stderr = run(learn(path, tmp_path / "out"), capsys)
    assert_one_line_error(code, stderr, fragment, "keeps J = 1 - R + rho C finite")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("extra", "fragment"),
    [
        (
            "relability = [0.5, 0.5]",
            "[events.e1.algorithms.B] unknown key 'relability': did you mean 'reliability'?",
        ),  # fmt: skip
        ("colour = 1", "[events.e1.algorithms.B] unknown key 'colour': (known: cost, reliability)"),
        ("[events.e1.contxt]", "[events.e1] unknown key 'contxt': did you mean 'context'?"),
        ("[machin]", "unknown key 'machin': did you mean 'machine'?"),
    ],
)
def test_unknown_keys_are_errors_with_a_suggestion(
    tmp_path: Path, capsys, extra: str, fragment: str
) -> None:
    path = tmp_path / "m.toml"
    path.write_text(machine_text(extra=extra))
    code, _, stderr = run(learn(path, tmp_path / "out"), capsys)
    assert_one_line_error(code, stderr, f"{path}: ", fragment)
    assert not (tmp_path / "out").exists()


def test_every_known_key_is_accepted() -> None:
    assert parse_machine(machine_text()).event("e1").algorithms[0].name == "A"
    assert load_machine().name == "grab-strut" and load_machine("grab-strut-drake").rho == 0.5
    assert load_machine("grab-strut-drake-table").event("e2").context is not None


def test_a_grammar_beyond_the_task_limit_is_refused_naming_its_count(
    tmp_path: Path, capsys
) -> None:
    path = tmp_path / "chain20.toml"
    path.write_text(chain_of_choices(20))
    code, _, stderr = run(learn(path, tmp_path / "out"), capsys)
    assert_one_line_error(code, stderr, "derives 1048576 tasks", f"limit of {MAX_TASKS}")
    assert not (tmp_path / "out").exists()
    small = tmp_path / "chain10.toml"
    small.write_text(chain_of_choices(10))
    assert len(parse_machine(small.read_text()).grammar.tasks()) == 1024
    code, stdout, _ = run(learn(small, tmp_path / "out10"), capsys)
    assert code == 0 and "optimum" in stdout


@pytest.mark.parametrize(
    ("overrides", "fragment"),
    [
        ({"algorithm": '""'}, "[events.e1.algorithms.] algorithm name is empty"),
        ({"event": '""'}, "[events.] event id is empty"),
    ],
)
def test_an_empty_name_is_refused_naming_the_key(
    tmp_path: Path, capsys, overrides: dict[str, str], fragment: str
) -> None:
    path = tmp_path / "m.toml"
    text = machine_text(**overrides)
    path.write_text(text.replace('[""""]', '[""]'))
    code, _, stderr = run(learn(path, tmp_path / "out"), capsys)
    assert_one_line_error(code, stderr, fragment, "give it a name")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("document", [[], None, "text", 3])
def test_machine_from_something_not_a_table_is_a_machine_error(document: object) -> None:
    with pytest.raises(MachineError, match=r"<machine>: the document must be a table"):
        machine_from_dict(document)  # type: ignore[arg-type]


@pytest.mark.parametrize("text", [None, b"[machine]", 3])
def test_parse_machine_of_something_not_text_is_a_machine_error(text: object) -> None:
    with pytest.raises(MachineError, match=r"<machine>: the machine text must be a str"):
        parse_machine(text)  # type: ignore[arg-type]

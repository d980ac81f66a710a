"""A learn run's learned reliabilities read back (analysis.learned_reliability): a summary.json that
is not one is refused in one line naming the file and what is wrong."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.im_drake.commands import assert_one_line_error, run


@pytest.mark.drake
@pytest.mark.parametrize(
    ("summary", "fragment"),
    [
        ("{}", "no 'learned_reliability' table"),
        ("[1, 2]", "no 'learned_reliability' table"),
        ("{", "not a readable JSON file"),
        ('{"learned_reliability": {"moon": []}}', "automata set 'moon' is neither"),
        (
            '{"learned_reliability": {"shared": [{"event": "e1", "algorithm": "PD"}]}}',
            "learned_reliability['shared'][0] must hold",
        ),
    ],
)
def test_analyze_learned_with_a_malformed_summary_is_one_line(
    tmp_path: Path, capsys, summary: str, fragment: str
) -> None:
    pytest.importorskip("pydrake")
    learned = tmp_path / "run"
    learned.mkdir()
    (learned / "summary.json").write_text(summary)
    out = tmp_path / "analysis"
    code, _, stderr = run(["analyze", "--learned", str(learned), "--out", str(out)], capsys)
    assert_one_line_error(code, stderr, "--learned: ", "summary.json", fragment)
    assert not out.exists()

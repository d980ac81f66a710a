"""The test suite's own rules (tests/conftest.py): without pydrake, Drake tests skip, never fail."""

from __future__ import annotations

import pytest

from tests import conftest


class _Item:
    """The part of a collected test item that the hook reads and writes."""

    def __init__(self, *marks: str) -> None:
        self.marks = [getattr(pytest.mark, mark) for mark in marks]

    def get_closest_marker(self, name: str):
        return next((mark for mark in self.marks if mark.name == name), None)

    def add_marker(self, mark) -> None:
        self.marks.append(mark)


@pytest.mark.parametrize("have_drake", [False, True])
def test_a_single_drake_test_is_skipped_without_pydrake(monkeypatch, have_drake: bool) -> None:
    monkeypatch.setattr(conftest, "HAVE_DRAKE", have_drake)
    drake, table = _Item("drake"), _Item("slow")
    conftest.pytest_collection_modifyitems(None, [drake, table])
    skipped = drake.get_closest_marker("skip")
    assert (skipped is not None) == (not have_drake)
    assert table.get_closest_marker("skip") is None
    if skipped is not None:
        assert "pydrake" in skipped.kwargs["reason"]

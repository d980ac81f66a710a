"""Fixtures the analysis tests share: the shipped machines."""

from __future__ import annotations

import pytest

from im_drake.machine import Machine
from im_drake.machine_file import load_machine


@pytest.fixture(scope="module")
def grab_strut() -> Machine:
    return load_machine()


@pytest.fixture(scope="module")
def drake_table() -> Machine:
    """The shipped Drake machine with the Monte Carlo's reliabilities per pose source."""
    return load_machine("grab-strut-drake-table")

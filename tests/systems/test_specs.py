"""A primitive's declaration (systems.specs): a condition's value gives its execution, an unknown
value is refused naming the known ones, and the values keep their declared order."""

from __future__ import annotations

import pytest

from systems.specs import Condition

POSE_SOURCE = Condition(
    "pose source",
    (("prior", ("e0", "prior")), ("stereo", ("e3", "SA1")), ("fused", ("e3", "SA2"))),
)
"""A condition of three values, each given by a different execution (not in alphabetical order,
so that an order the names were sorted into would show)."""


def test_each_value_gives_its_own_execution() -> None:
    assert POSE_SOURCE.execution("prior") == ("e0", "prior")
    assert POSE_SOURCE.execution("stereo") == ("e3", "SA1")
    assert POSE_SOURCE.execution("fused") == ("e3", "SA2")


def test_an_unknown_value_is_refused_naming_the_condition_and_the_known_values() -> None:
    with pytest.raises(ValueError) as raised:
        POSE_SOURCE.execution("sonar")
    assert str(raised.value) == (
        "unknown pose source 'sonar'; expected one of prior, stereo, fused"
    )
    with pytest.raises(ValueError, match="unknown pose source ''"):
        POSE_SOURCE.execution("")


def test_the_names_are_the_values_in_their_declared_order() -> None:
    assert POSE_SOURCE.names == ("prior", "stereo", "fused")
    assert Condition("none", ()).names == ()

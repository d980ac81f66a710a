"""The reactor's primitive command (analysis.reactor.primitive): one case measured, a bad condition
refused in one line."""

from __future__ import annotations

import pytest

from im_drake.cli import main

pytestmark = pytest.mark.drake


def test_primitive_measures_a_reactor_case(capsys) -> None:
    argv = ["primitive", "estimate", "KF", "--machine", "reactor-drake", "--state", "fouled"]
    assert main([*argv, "--condition", "TC", "--episodes", "2", "--no-progress"]) == 0
    assert "estimate KF (fouled, sensors TC): R = 0.000" in capsys.readouterr().out
    assert main([*argv, "--condition", "nowhere", "--episodes", "2"]) == 2
    assert "needs a sensors among" in capsys.readouterr().err
    assert main(["primitive", "e1", "PI", "--condition", "KF", "--episodes", "1"]) == 2
    assert "--condition applies to the reactor" in capsys.readouterr().err

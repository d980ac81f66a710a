"""The reactor's temperature sensors (systems.reactor.sensors): a sampled first-order lag with
offset, noise and quantum, on small analytic cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from systems.reactor.scenario import ReactorScenario
from systems.reactor.sensors import TemperatureSensor

pytestmark = pytest.mark.drake

SCENARIO = ReactorScenario()


def _sensor_readings(lag: float, offset: float, noise: float, quantum: float, steps: int):
    """Readings of a sensor whose input steps from 130 to 132 °C at t = 0."""
    sensor = TemperatureSensor(SCENARIO.sample_period, steps)
    context = sensor.CreateDefaultContext()
    draws = np.linspace(-1.0, 1.0, steps)
    sensor.set_episode(context, lag, offset, noise, quantum, draws, temperature=130.0)
    sensor.GetInputPort("temperature").FixValue(context, [132.0])
    readings = []
    for k in range(steps):
        context.SetTime(k * SCENARIO.sample_period)
        readings.append(sensor.GetOutputPort("measurement").Eval(context)[0])
        state = sensor.EvalUniquePeriodicDiscreteUpdate(context)
        context.SetDiscreteState(state)
    return np.array(readings), draws


def test_the_sensor_is_a_sampled_first_order_lag_with_offset_noise_and_quantum() -> None:
    lag = 60 / 3600
    readings, draws = _sensor_readings(lag, 0.3, 0.05, 0.02, 6)
    a = math.exp(-SCENARIO.sample_period / lag)
    k = np.arange(6)
    exact = 130.0 + 2.0 * (1.0 - a ** (k + 1)) + 0.3 + 0.05 * draws
    assert np.all(np.abs(readings - exact) <= 0.01 + 1e-12)  # half a quantum
    assert np.allclose(readings / 0.02, np.round(readings / 0.02))


def test_a_lag_of_zero_reads_the_temperature_now() -> None:
    readings, _ = _sensor_readings(0.0, 0.0, 0.0, 0.0, 3)
    assert readings == pytest.approx([132.0, 132.0, 132.0])

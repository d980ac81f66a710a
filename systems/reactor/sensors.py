"""The temperature sensors: one sampled, quantised ``LeafSystem`` with a first-order lag, whose
parameters make it the fast noisy thermocouple or the slow low-noise RTD
(:class:`systems.reactor.scenario.SensorParameters`).

Sample k at t_k = k T_s (T_s the sample period, h) reads the reactor temperature through a
discrete first-order lag, with the episode's offset and white Gaussian noise, quantised:

    s_k = a s_{k-1} + (1 - a) T_R(t_k),    a = exp(-T_s / τ)
    y_k = q · round((s_k + b + σ n_k) / q)

τ the lag (h), b the offset (K), σ the noise (K), q the quantum (K), n_k the episode's standard
normal draws (drawn from the episode's generator and set in the context, so that the diagram
holds no randomness of its own). The lag state is held between samples; ``measurement`` is y_k
when evaluated at t_k (before the sample's update, from s_{k-1} and the temperature now).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

# Numeric parameter layout: [lag (h), offset (K), noise (K), quantum (K), n_0, n_1, ...].
_LAG, _OFFSET, _NOISE, _QUANTUM, _DRAWS = range(5)


class TemperatureSensor(LeafSystem):
    """A sampled, quantised temperature sensor with a first-order lag.

    Ports: ``temperature`` (T_R, °C) in; ``measurement`` (y_k, °C) out. Parameters (set per
    episode with :meth:`set_episode`): lag τ (h), offset b (K), noise σ (K), quantum q (K) and
    the standard normal draws of ``samples`` samples.
    """

    def __init__(self, sample_period: float, samples: int) -> None:
        super().__init__()
        self.sample_period = sample_period
        self.samples = samples
        self._temperature = self.DeclareVectorInputPort("temperature", 1)
        self._parameters = self.DeclareNumericParameter(BasicVector(np.zeros(4 + samples)))
        self._lag_state = self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(sample_period, 0.0, self._update)
        self.DeclareVectorOutputPort(
            "measurement",
            1,
            self._calc_measurement,
            prerequisites_of_calc={
                self.input_port_ticket(self._temperature.get_index()),
                self.xd_ticket(),
                self.all_parameters_ticket(),
                self.time_ticket(),
            },
        )

    def set_episode(
        self,
        context,
        lag: float,
        offset: float,
        noise: float,
        quantum: float,
        draws: np.ndarray,
        temperature: float,
    ) -> None:
        """Parameters and draws of one episode in this system's ``context``; the lag state
        starts settled at ``temperature`` (°C)."""
        if len(draws) != self.samples:
            raise ValueError(f"{self.samples} draws needed, got {len(draws)}")
        values = np.concatenate([[lag, offset, noise, quantum], draws])
        context.get_mutable_numeric_parameter(self._parameters).SetFromVector(values)
        context.SetDiscreteState(self._lag_state, [temperature])

    def _lagged(self, context) -> float:
        parameters = context.get_numeric_parameter(self._parameters)
        lag = parameters.GetAtIndex(_LAG)
        a = math.exp(-self.sample_period / lag) if lag > 0 else 0.0
        previous = context.get_discrete_state(self._lag_state).GetAtIndex(0)
        return a * previous + (1.0 - a) * self._temperature.Eval(context)[0]

    def _update(self, context, state) -> None:
        state.get_mutable_vector(self._lag_state).SetAtIndex(0, self._lagged(context))

    def _calc_measurement(self, context, output) -> None:
        parameters = context.get_numeric_parameter(self._parameters).get_value()
        k = min(int(round(context.get_time() / self.sample_period)), self.samples - 1)
        raw = (
            self._lagged(context)
            + parameters[_OFFSET]
            + parameters[_NOISE] * parameters[_DRAWS + k]
        )
        quantum = parameters[_QUANTUM]
        output.SetAtIndex(0, quantum * round(raw / quantum) if quantum > 0 else raw)

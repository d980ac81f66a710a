"""The reactor station: one Drake diagram of the plant, both temperature sensors, one estimator
and every controller behind a heat selector, which a user can wire into (its exported ports).

    feed ─────────────┐
    inlet ────────────┤                 ┌── thermocouple ──┐
                      ▼                 │                  ▼
    ┌──────► VanDeVusseCSTR ─ T_R ──────┼──── RTD ─────── Mux ─► estimator ─► estimate
    │                                                              │
    │  heat   ┌──────────────────────────── estimate ──────────────┤
    └─ HeatSelector ◄── PI, LQR, MPC, relay ◄── setpoint           ▼
                                                              (exported)

Exported input ports: ``feed`` (F, 1/h), ``inlet`` ((c_A0 mol/l, T_in °C)), ``setpoint`` (T_set,
°C); output ports: ``state`` (the plant's), ``measurement`` ((y_TC, y_RTD) °C), ``estimate``,
``heat`` (the Q̇ applied, kJ/h). :class:`ReactorStation` builds it for one (sensor set,
estimator) pair — the estimator is chosen before any controller runs — keeps its simulator, and
runs an episode phase by phase (:meth:`ReactorStation.run`): the world (plant, sensors,
estimator, controllers) flows from one phase to the next in the same context.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Multiplexer

from systems.reactor.controllers import (
    OPEN_LOOP,
    RELAY,
    HeatSelector,
    LQRController,
    MPCController,
    PIController,
    PITuning,
    RelayResult,
    RelayTuner,
)
from systems.reactor.estimators import ESTIMATORS
from systems.reactor.plant import VanDeVusseCSTR, steady_state
from systems.reactor.scenario import ReactorScenario, SensorParameters
from systems.reactor.sensors import TemperatureSensor

CONTROLLERS = ("PI", "LQR", "MPC")
"""The controller systems behind the selector (besides the relay)."""
INTEGRATOR_ACCURACY = 1e-3
SAMPLE_SKEW = 1e-9
"""How far from a sample time (h, 3.6 µs) a phase records and ends (:meth:`ReactorStation.run`)."""
"""The plant's integrator (Drake's error-controlled RK3) target accuracy."""


@dataclass(frozen=True)
class ReactorEpisode:
    """One episode's draws: the inlet, the thermocouple's offset when fouled, and the sensors'
    standard normal noise per sample."""

    fouled: bool
    """Whether the thermocouple is fouled (the environment state)."""
    inlet_concentration: float
    inlet_temperature: float
    thermocouple_offset: float
    thermocouple_draws: np.ndarray = field(repr=False)
    rtd_draws: np.ndarray = field(repr=False)


def episode_samples(scenario: ReactorScenario) -> int:
    """Samples of the longest episode (observe, tune, regulate) plus one."""
    total = scenario.estimate.duration + scenario.tune.duration + scenario.regulate.duration
    return scenario.samples(total) + 1


def sample_episode(
    rng: np.random.Generator, scenario: ReactorScenario, fouled: bool
) -> ReactorEpisode:
    """The episode's draws from ``rng`` (the same draws whether ``fouled`` or not)."""
    op, r = scenario.operation, scenario.randomness
    samples = episode_samples(scenario)
    concentration = op.inlet_concentration + r.inlet_concentration_sd * rng.standard_normal()
    temperature = op.inlet_temperature + r.inlet_temperature_sd * rng.standard_normal()
    tc = scenario.thermocouple
    offset = tc.fouled_offset_mean + tc.fouled_offset_sd * rng.standard_normal()
    return ReactorEpisode(
        fouled=fouled,
        inlet_concentration=float(concentration),
        inlet_temperature=float(temperature),
        thermocouple_offset=float(offset) if fouled else 0.0,
        thermocouple_draws=rng.standard_normal(samples),
        rtd_draws=rng.standard_normal(samples),
    )


@dataclass(frozen=True)
class PhaseLog:
    """One phase's samples: times (h), the true plant state at each sample, the estimate made
    from it, the heat applied until the next sample (kJ/h)."""

    times: np.ndarray
    states: np.ndarray
    estimates: np.ndarray
    heat: np.ndarray


class ReactorStation:
    """The station diagram for one (sensor set, estimator) pair, with its simulator."""

    def __init__(self, scenario: ReactorScenario, sensors: str, estimator: str) -> None:
        self.scenario = scenario
        self.sensors = sensors
        self.estimator_name = estimator
        samples = episode_samples(scenario)
        builder = DiagramBuilder()
        self.plant = builder.AddNamedSystem("plant", VanDeVusseCSTR(scenario.plant))
        self.thermocouple = builder.AddNamedSystem(
            "thermocouple", TemperatureSensor(scenario.sample_period, samples)
        )
        self.rtd = builder.AddNamedSystem("rtd", TemperatureSensor(scenario.sample_period, samples))
        mux = builder.AddSystem(Multiplexer([1, 1]))
        self.estimator = builder.AddNamedSystem(
            "estimator", ESTIMATORS[estimator](scenario, sensors)
        )
        self.pi = builder.AddNamedSystem("PI", PIController(scenario))
        self.lqr = builder.AddNamedSystem("LQR", LQRController(scenario))
        self.mpc = builder.AddNamedSystem("MPC", MPCController(scenario))
        self.relay = builder.AddNamedSystem("relay", RelayTuner(scenario))
        self.selector = builder.AddNamedSystem("selector", HeatSelector((*CONTROLLERS, RELAY)))
        temperature = self.plant.GetOutputPort("temperature")
        for sensor in (self.thermocouple, self.rtd):
            builder.Connect(temperature, sensor.GetInputPort("temperature"))
        builder.Connect(self.thermocouple.GetOutputPort("measurement"), mux.get_input_port(0))
        builder.Connect(self.rtd.GetOutputPort("measurement"), mux.get_input_port(1))
        builder.Connect(mux.get_output_port(0), self.estimator.GetInputPort("measurement"))
        heat = self.selector.GetOutputPort("heat")
        builder.Connect(heat, self.plant.GetInputPort("heat"))
        builder.Connect(heat, self.estimator.GetInputPort("heat"))
        estimate = self.estimator.GetOutputPort("estimate")
        for name, controller in zip(CONTROLLERS, (self.pi, self.lqr, self.mpc), strict=True):
            builder.Connect(estimate, controller.GetInputPort("estimate"))
            builder.Connect(heat, controller.GetInputPort("heat_applied"))
            builder.Connect(controller.GetOutputPort("heat"), self.selector.GetInputPort(name))
        builder.Connect(estimate, self.relay.GetInputPort("estimate"))
        builder.Connect(self.relay.GetOutputPort("heat"), self.selector.GetInputPort(RELAY))
        builder.ExportInput(self.plant.GetInputPort("feed"), "feed")
        builder.ExportInput(self.plant.GetInputPort("inlet"), "inlet")
        setpoint = [c.GetInputPort("setpoint") for c in (self.pi, self.lqr, self.mpc)]
        builder.ExportInput(setpoint[0], "setpoint")
        for port in setpoint[1:]:
            builder.ConnectInput("setpoint", port)
        builder.ExportOutput(self.plant.GetOutputPort("state"), "state")
        builder.ExportOutput(mux.get_output_port(0), "measurement")
        builder.ExportOutput(estimate, "estimate")
        builder.ExportOutput(heat, "heat")
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        self._sub = {
            system: system.GetMyMutableContextFromRoot(self.context)
            for system in (
                self.plant,
                self.thermocouple,
                self.rtd,
                self.estimator,
                self.pi,
                self.lqr,
                self.mpc,
                self.relay,
                self.selector,
            )
        }
        self._inputs = {
            name: self.diagram.GetInputPort(name) for name in ("feed", "inlet", "setpoint")
        }
        self._outputs = {
            name: self.diagram.GetOutputPort(name) for name in ("state", "estimate", "heat")
        }

    # -- an episode ----------------------------------------------------------------------------

    def start(self, episode: ReactorEpisode) -> None:
        """Reset every context to the start of ``episode``: the reactor at the steady state of
        the episode's inlet under the start heat, the sensors settled, the estimator at its
        prior, the heat open loop at the start heat."""
        scenario, op = self.scenario, self.scenario.operation
        self.context.SetTime(0.0)
        x0 = steady_state(
            op.feed,
            op.start_heat,
            episode.inlet_concentration,
            episode.inlet_temperature,
            scenario.plant,
        )
        self._sub[self.plant].SetContinuousState(x0)
        fouled = episode.fouled
        for sensor, parameters, offset, draws in (
            (
                self.thermocouple,
                scenario.thermocouple,
                episode.thermocouple_offset,
                episode.thermocouple_draws,
            ),
            (self.rtd, scenario.rtd, 0.0, episode.rtd_draws),
        ):
            sensor.set_episode(
                self._sub[sensor],
                lag=_lag(parameters, fouled),
                offset=offset,
                noise=parameters.noise,
                quantum=parameters.quantum,
                draws=draws,
                temperature=float(x0[2]),
            )
        self.estimator.reset(self._sub[self.estimator])
        for controller in (self.pi, self.lqr, self.mpc):
            controller.reset(self._sub[controller], op.start_heat)
        self.selector.select(self._sub[self.selector], OPEN_LOOP, op.start_heat)
        self._inputs["feed"].FixValue(self.context, [op.feed])
        self._inputs["inlet"].FixValue(
            self.context, [episode.inlet_concentration, episode.inlet_temperature]
        )
        self._inputs["setpoint"].FixValue(self.context, [scenario.regulate.setpoint])
        self.episode = episode
        self._sample = 0
        # A fresh integrator state (its step size, statistics) every episode: the same seed gives
        # the same numbers whatever ran before on this station.
        integrator = self.simulator.get_mutable_integrator()
        integrator.Reset()
        integrator.set_target_accuracy(INTEGRATOR_ACCURACY)
        integrator.set_maximum_step_size(scenario.sample_period)
        self.simulator.Initialize()

    def applied_heat(self) -> float:
        """The Q̇ the plant receives now, kJ/h."""
        return float(self._outputs["heat"].Eval(self.context)[0])

    def estimate(self) -> np.ndarray:
        return self._outputs["estimate"].Eval(self.context).copy()

    def open_loop(self, heat: float) -> None:
        """Hold Q̇ at ``heat`` (kJ/h)."""
        self.selector.select(self._sub[self.selector], OPEN_LOOP, heat)

    def start_relay(self) -> None:
        """Hand Q̇ to the relay, around the estimate and the heat of now."""
        self.relay.start(self._sub[self.relay], float(self.estimate()[2]), self.applied_heat())
        self.selector.select(self._sub[self.selector], RELAY)

    def relay_result(self) -> RelayResult | None:
        return self.relay.result(self._sub[self.relay])

    def start_controller(self, controller: str, tuning: PITuning | None = None) -> None:
        """Hand Q̇ to ``controller`` (PI with ``tuning``, LQR or MPC), bumplessly from now."""
        applied = self.applied_heat()
        if controller == "PI":
            if tuning is None:
                raise ValueError("PI needs a tuning")
            self.pi.set_tuning(self._sub[self.pi], tuning, applied)
        else:
            system = {"LQR": self.lqr, "MPC": self.mpc}[controller]
            system.reset(self._sub[system], applied)
        self.selector.select(self._sub[self.selector], controller)

    def set_inlet(self, concentration: float, temperature: float) -> None:
        self._inputs["inlet"].FixValue(self.context, [concentration, temperature])

    def run(self, duration: float, inlet_step_at: int | None = None, step: float = 0.0) -> PhaseLog:
        """Advance ``duration`` hours sample by sample; with ``inlet_step_at`` the inlet
        temperature steps by ``step`` K at that sample of the phase.

        Sample k of the episode is at t_k = k T_s. Each sample is recorded just after its
        updates (at t_k + :data:`SAMPLE_SKEW`), and a phase ends just before its last sample
        (t_n - :data:`SAMPLE_SKEW`), so that the next phase's modes act from sample n on: the
        periodic events of Drake fall at t_k to rounding, either side of an exact t_k.
        """
        samples = self.scenario.samples(duration)
        period = self.scenario.sample_period
        times, states, estimates, heat = [], [], [], []
        for k in range(samples):
            if inlet_step_at is not None and k == inlet_step_at:
                self.simulator.AdvanceTo((self._sample + k) * period - SAMPLE_SKEW)
                self.set_inlet(
                    self.episode.inlet_concentration, self.episode.inlet_temperature + step
                )
            self.simulator.AdvanceTo((self._sample + k) * period + SAMPLE_SKEW)
            times.append((self._sample + k) * period)
            states.append(self._outputs["state"].Eval(self.context).copy())
            estimates.append(self.estimate())
            heat.append(self.applied_heat())
        self._sample += samples
        self.simulator.AdvanceTo(self._sample * period - SAMPLE_SKEW)
        return PhaseLog(np.array(times), np.array(states), np.array(estimates), np.array(heat))


def _lag(parameters: SensorParameters, fouled: bool) -> float:
    return parameters.fouled_lag if fouled else parameters.lag

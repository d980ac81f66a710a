"""The reactor's sensors, estimators, controllers and environment: small analytic cases, and
physical specs on the station."""

from __future__ import annotations

import json
import math

import cvxpy as cp
import numpy as np
import pytest
from filterpy.kalman import KalmanFilter, UnscentedKalmanFilter

from im_drake.machine import MachineError
from im_drake.machine_file import load_machine, shipped_machine_path
from systems.environment import case_study_of, load_any_scenario, make_drake_environment
from systems.reactor.controllers import RelayTuner, pi_from_relay
from systems.reactor.environment import ReactorEnvironment
from systems.reactor.estimators import KalmanEstimator, UnscentedEstimator
from systems.reactor.primitive_specs import CLEAN, FOULED, trial_setup
from systems.reactor.primitives import ReactorCase, ReactorTrials, all_cases
from systems.reactor.scenario import ReactorScenario
from systems.reactor.sensors import TemperatureSensor
from systems.reactor.station import ReactorStation, sample_episode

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


def test_the_filters_are_filterpy_s() -> None:
    assert isinstance(KalmanEstimator(SCENARIO, "both").filter, KalmanFilter)
    assert isinstance(UnscentedEstimator(SCENARIO, "TC").filter, UnscentedKalmanFilter)


@pytest.fixture(scope="module")
def station() -> ReactorStation:
    return ReactorStation(SCENARIO, "both", "KF")


def _observe(station: ReactorStation, state: int, seed: int):
    station.start(sample_episode(np.random.default_rng(seed), SCENARIO, state == FOULED))
    station.open_loop(SCENARIO.estimate.heat)
    return station.run(SCENARIO.estimate.duration)


def test_the_moving_average_is_the_mean_of_the_last_readings() -> None:
    station = ReactorStation(SCENARIO, "TC", "MA")
    station.start(sample_episode(np.random.default_rng(3), SCENARIO, False))
    station.open_loop(SCENARIO.estimate.heat)
    readings, estimates = [], []
    measurement = station.diagram.GetOutputPort("measurement")
    for k in range(8):
        station.simulator.AdvanceTo(k * SCENARIO.sample_period - 1e-9 if k else 0.0)
        readings.append(measurement.Eval(station.context)[0])
        station.simulator.AdvanceTo(k * SCENARIO.sample_period + 1e-9)
        estimates.append(station.estimate()[2])
    window = SCENARIO.estimate.window
    expected = [np.mean(readings[max(0, k - window + 1) : k + 1]) for k in range(8)]
    assert estimates == pytest.approx(expected, abs=1e-9)


def test_the_kalman_filter_meets_its_spec_with_both_sensors(station: ReactorStation) -> None:
    """RMS(T̂_R - T_R) over the observe window within eps (K), in three clean episodes."""
    for seed in range(3):
        log = _observe(station, CLEAN, seed)
        error = np.sqrt(np.mean((log.estimates[:, 2] - log.states[:, 2]) ** 2))
        assert error <= SCENARIO.estimate.eps


def test_a_fouled_thermocouple_alone_biases_every_estimator() -> None:
    """The offset (about 0.6 K) is not observable from the thermocouple alone."""
    environment = ReactorEnvironment(load_machine("reactor-drake"))
    for estimator in ("MA", "KF", "UKF"):
        context = environment.start_episode(FOULED, None, np.random.default_rng(1))
        environment.execute(FOULED, "sense", "TC", context)
        outcome = environment.execute(FOULED, "estimate", estimator, context)
        assert not outcome.success and outcome.error > SCENARIO.estimate.eps


@pytest.mark.parametrize("controller", ["LQR", "MPC"])
def test_model_based_control_meets_the_regulation_spec(
    station: ReactorStation, controller: str
) -> None:
    spec = SCENARIO.regulate
    _observe(station, CLEAN, 4)
    station.start_controller(controller)
    log = station.run(spec.duration, SCENARIO.samples(spec.duration) // 2, spec.load_step)
    final = log.states[-SCENARIO.samples(spec.final) :]
    assert np.max(np.abs(final[:, 2] - spec.setpoint)) <= spec.tolerance
    assert np.max(log.states[:, 2]) <= spec.safety_limit
    assert np.all(log.heat >= SCENARIO.operation.heat_range[0] - 1e-9)
    assert np.all(log.heat <= SCENARIO.operation.heat_range[1] + 1e-9)


def test_only_the_selected_controller_computes(station: ReactorStation) -> None:
    _observe(station, CLEAN, 5)
    station.start_controller("LQR")
    before = station.mpc.solves
    station.run(4 * SCENARIO.sample_period)
    assert station.mpc.solves == before
    station.start_controller("MPC")
    station.run(4 * SCENARIO.sample_period)
    assert station.mpc.solves - before <= 5  # one QP per sample (cached between samples)


def test_a_solver_failure_is_the_controller_s_failure_and_the_run_goes_on(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    environment = ReactorEnvironment(load_machine("reactor-drake"))

    def fail(*args, **kwargs):
        raise cp.SolverError("the solver gave up")

    context = environment.start_episode(CLEAN, None, np.random.default_rng(0))
    for event, algorithm in trial_setup("regulate", "KF"):
        environment.execute(CLEAN, event, algorithm, context)
    station = context.station
    monkeypatch.setattr(station.mpc.qp, "solve", fail)
    outcome = environment.execute(CLEAN, "regulate", "MPC", context)
    assert not outcome.success and "QP solver failed" in outcome.fault
    later = environment.execute(CLEAN, "regulate", "LQR", context)
    assert not later.success and later.fault.startswith("the episode's world is broken")
    monkeypatch.undo()
    fresh = environment.start_episode(CLEAN, None, np.random.default_rng(0))
    for event, algorithm in trial_setup("regulate", "KF"):
        environment.execute(CLEAN, event, algorithm, fresh)
    assert environment.execute(CLEAN, "regulate", "LQR", fresh).fault is None


def test_the_relay_result_is_the_describing_function_s() -> None:
    """A recorded symmetric oscillation of amplitude a and period P: K_u = 4 d / (π a)."""
    relay = RelayTuner(SCENARIO)
    context = relay.CreateDefaultContext()
    relay.start(context, reference=135.0, applied_heat=-5000.0)
    state = context.get_discrete_state_vector().CopyToVector()
    times = [0.01, 0.05, 0.09, 0.13, 0.17]
    peaks = [135.2, 134.6, 135.4, 134.6, 135.4]  # the first half period is dropped
    state[1] = len(times)
    state[4 : 4 + len(times)] = times
    state[4 + 24 : 4 + 24 + len(times)] = peaks
    context.SetDiscreteState(state)
    result = relay.result(context)
    assert result.ultimate_gain == pytest.approx(4 * 1000.0 / (math.pi * 0.4))
    assert result.ultimate_period == pytest.approx(0.08)
    assert result.periods == 1
    zn, tl = pi_from_relay("ZN", 1000.0, 0.1), pi_from_relay("TL", 1000.0, 0.1)
    assert (zn.gain, zn.integral_time) == pytest.approx((450.0, 0.1 / 1.2))
    assert (tl.gain, tl.integral_time) == pytest.approx((312.5, 0.22))


def test_the_relay_finds_the_loop_s_oscillation() -> None:
    environment = ReactorEnvironment(load_machine("reactor-drake"))
    context = environment.start_episode(CLEAN, None, np.random.default_rng(2))
    for event, algorithm in trial_setup("tune", "KF"):
        environment.execute(CLEAN, event, algorithm, context)
    outcome = environment.execute(CLEAN, "tune", "relay", context)
    assert outcome.success and outcome.details["periods"] >= 1
    assert 1 / 60 < outcome.details["ultimate_period"] < 10 / 60  # h: minutes, as the plant's


def test_the_same_seed_gives_the_same_outcome() -> None:
    trials = ReactorTrials()
    case = ReactorCase("regulate-tuned", "PI-ZN", FOULED, "UKF")
    first = trials(case, np.random.default_rng(9))
    again = trials(case, np.random.default_rng(9))
    assert (first.success, first.error) == (again.success, again.error)


def test_every_case_has_a_condition_and_the_cases_cover_the_machine() -> None:
    machine = load_machine("reactor-drake")
    cases = {(c.event, c.algorithm) for c in all_cases()}
    simulated = {(e.id, a.name) for e in machine.events for a in e.algorithms}
    assert cases == simulated - {("sense", "TC"), ("sense", "RTD"), ("sense-both", "TC+RTD")}
    for event in machine.events:
        if event.context is not None:
            spec_values = {c.condition for c in all_cases() if c.event == event.id}
            assert spec_values == set(event.context_values)


def test_the_environment_plugin_picks_the_station_by_the_machine(tmp_path) -> None:
    reactor, grab = load_machine("reactor-drake"), load_machine("grab-strut-drake")
    assert case_study_of(reactor).name == "reactor"
    assert case_study_of(grab).name == "Grab-Strut"
    assert isinstance(make_drake_environment(reactor), ReactorEnvironment)
    scenario = tmp_path / "reactor.toml"
    scenario.write_text("[regulate]\ntolerance = 1.0\n")
    loaded = load_any_scenario(scenario)
    assert isinstance(loaded, ReactorScenario) and loaded.regulate.tolerance == 1.0
    with pytest.raises(MachineError, match="is a Grab-Strut machine"):
        make_drake_environment(grab, loaded)


def test_a_machine_with_an_unknown_reactor_algorithm_is_refused(tmp_path) -> None:
    source = shipped_machine_path("reactor-drake").read_text(encoding="utf-8")
    path = tmp_path / "m.toml"
    path.write_text(source.replace("algorithms.LQR]", "algorithms.H-infinity]"))
    with pytest.raises(MachineError, match=r"\[events.regulate.algorithms.H-infinity\] has no"):
        make_drake_environment(load_machine(path))


def test_learn_runs_the_reactor_through_the_drake_plugin(tmp_path, capsys) -> None:
    """``im-drake learn reactor-drake --env drake`` (and with a reactor scenario file): the same
    entry point as Grab-Strut's, the reactor's station picked by the machine."""
    from im_drake.cli import main

    scenario = tmp_path / "loose.toml"
    scenario.write_text("[regulate]\ntolerance = 2.0\n")
    for extra in ([], ["--scenario", str(scenario)]):
        out = tmp_path / f"learn{len(extra)}"
        argv = ["learn", "reactor-drake", "--env", "drake", "--runs", "1", "--iterations", "3"]
        assert main([*argv, "--out", str(out), "--no-progress", *extra]) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert {row["event"] for row in summary["learned_reliability"]["shared"]} >= {"estimate"}
    assert "against the drake environment" in capsys.readouterr().out

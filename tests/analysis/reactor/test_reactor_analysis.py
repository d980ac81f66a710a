"""The reactor's model-based analysis: the linear model against the station, the Riccati and
Lyapunov solutions, the box probabilities, the table twin and the analyze command."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from analysis.agreement import ModelPrediction
from analysis.monte_carlo import Proportion
from analysis.reactor import analyze as reactor_analyze
from analysis.reactor.measure import reliability_table
from analysis.reactor.models import (
    LinearReactor,
    box_probabilities,
    control_law,
    estimate_prediction,
    riccati_covariance,
    stationary_covariance,
)
from analysis.reactor.table import table_machine_text
from im_drake.cli import main
from im_drake.machine_file import load_machine
from systems.reactor.estimators import FilterModel
from systems.reactor.primitive_specs import STATE_NAMES
from systems.reactor.primitives import all_cases
from systems.reactor.scenario import ReactorScenario
from systems.reactor.station import ReactorEpisode, ReactorStation, episode_samples

pytestmark = pytest.mark.drake

SCENARIO = ReactorScenario()


@pytest.mark.parametrize("controller", ["LQR"])
def test_the_linear_model_s_mean_trajectory_is_the_station_s(controller: str) -> None:
    """With no noise and the nominal inlet the station's T_R and the linear model's agree within
    0.1 K over observe and regulate windows (the rest is the linearisation and the quantiser).
    The MPC's active safety constraint and the PI's anti-windup switching, which the model leaves
    out, make those two differ by 0.3-0.4 K (measured)."""
    linear = LinearReactor(SCENARIO, 0)
    model = linear.simulate(np.zeros(linear.draws), "both", "KF", control_law(SCENARIO, controller))
    station = ReactorStation(SCENARIO, "both", "KF")
    samples = episode_samples(SCENARIO)
    station.start(ReactorEpisode(False, 5.1, 130.0, 0.0, np.zeros(samples), np.zeros(samples)))
    station.open_loop(SCENARIO.estimate.heat)
    observe = station.run(SCENARIO.estimate.duration)
    if controller == "MPC":
        station.start_controller("MPC")
    else:
        from systems.reactor.controllers import PI_TUNINGS

        kind = "LQR" if controller == "LQR" else "PI"
        station.start_controller(kind, PI_TUNINGS.get(controller))
    spec = SCENARIO.regulate
    regulate = station.run(spec.duration, SCENARIO.samples(spec.duration) // 2, spec.load_step)
    simulated = np.concatenate([observe.states[:, 2], regulate.states[:, 2]])
    assert np.max(np.abs(simulated - model["T_R"])) < 0.1


def test_the_riccati_covariance_is_the_limit_of_filterpy_s_recursion() -> None:
    model = FilterModel(SCENARIO, "both")
    kf = KalmanFilter(dim_x=model.size, dim_z=2)
    kf.F, kf.H, kf.Q, kf.R = (
        model.transition,
        model.output,
        model.process_noise,
        (model.measurement_noise),
    )
    kf.P = model.initial_covariance.copy()
    for _ in range(3000):
        kf.predict()
        kf.update(np.zeros(2))
    kf.predict()
    assert np.allclose(riccati_covariance(SCENARIO, "both"), kf.P, rtol=1e-6, atol=1e-9)


def test_the_stationary_covariance_solves_lyapunov_s_equation() -> None:
    a, noise = np.array([[0.9, 0.1], [0.0, 0.5]]), np.diag([0.2, 0.3])
    x = stationary_covariance(a, noise)
    assert np.allclose(x, a @ x @ a.T + noise)
    assert stationary_covariance(np.array([[0.6]]), np.array([[1.0]]))[0, 0] == pytest.approx(
        1 / (1 - 0.36)
    )


def test_box_probabilities_bracket_and_drop_only_slack_samples() -> None:
    mean, covariance = np.zeros(3), np.diag([1.0, 1.0, 1e-6])
    lower, upper = np.array([-2.0, -1.0, -1.0]), np.array([2.0, 1.0, 1.0])
    point, certified, free = box_probabilities(mean, covariance, lower, upper)
    exact = (math.erf(2 / math.sqrt(2))) * math.erf(1 / math.sqrt(2))
    assert point == pytest.approx(exact, abs=2e-4)
    assert free <= certified <= point
    # the third sample is slack (a 1e-3 sd against a unit interval): left out at no cost
    assert certified == pytest.approx(point, abs=1e-12)


def test_the_estimate_model_predicts_the_thermocouple_s_offset_failure() -> None:
    clean = estimate_prediction(SCENARIO, 0, "KF", "TC")
    fouled = estimate_prediction(SCENARIO, 1, "KF", "TC")
    assert clean.point > 0.99 and fouled.point < 0.05
    assert clean.bound <= clean.point and clean.distribution_free <= clean.point


def test_the_table_twin_carries_the_measured_reliabilities(tmp_path) -> None:
    measured = {}
    for index, case in enumerate(all_cases()):
        key = (case.event, case.algorithm, STATE_NAMES[case.state], case.condition)
        measured[key] = Proportion(index % 5, 4)
    machine = load_machine("reactor-drake")
    text = table_machine_text(measured, 4, 7)
    assert "4 episodes per case" in text and "seed 7" in text
    path = tmp_path / "twin.toml"
    path.write_text(text)
    twin = load_machine(path)
    regulate = twin.event("regulate").algorithms[0]
    index = [
        c
        for c in all_cases()
        if (c.event, c.algorithm, c.state, c.condition) == ("regulate", regulate.name, 1, "KF")
    ]
    assert index
    table = reliability_table({k: p.estimate for k, p in measured.items()}, machine)
    assert table[("sense", "TC", 0, "")] == 1.0
    assert len(table) == len(measured) + 6


def test_analyze_writes_the_agreement_the_optimum_and_the_table_twin(tmp_path, monkeypatch):
    """The command's plumbing on one episode per case (the model replaced by a fixed point)."""

    def fixed(keys, scenario=None):
        return {key: ModelPrediction(point=0.5, bound=0.0, method="fixed") for key in keys}

    monkeypatch.setattr(reactor_analyze, "model_predictions", fixed)
    out, table = tmp_path / "out", tmp_path / "twin.toml"
    argv = ["analyze", "--machine", "reactor-drake", "--episodes", "1", "--out", str(out)]
    assert main([*argv, "--table", str(table), "--no-progress"]) == 0
    optimum = json.loads((out / "optimum.json").read_text())
    assert set(optimum["monte_carlo"]) == {"clean", "fouled"}
    for state in ("clean", "fouled"):
        assert optimum["storm_monte_carlo"][state]["J"] == pytest.approx(
            optimum["monte_carlo"][state]["J"]
        )
    rows = (out / "agreement.csv").read_text().splitlines()
    assert len(rows) == 1 + sum(c.event in ("estimate", "regulate") for c in all_cases())
    assert load_machine(table).name == "reactor-drake-table"
    assert "What the linear model leaves out" in (out / "agreement.md").read_text()
    measured = (out / "measured.csv").read_text().splitlines()
    assert measured[0].split(",") == list(reactor_analyze.MEASURED_COLUMNS)
    assert len(measured) == 1 + len(all_cases())


def test_primitive_measures_a_reactor_case(capsys) -> None:
    argv = ["primitive", "estimate", "KF", "--machine", "reactor-drake", "--state", "fouled"]
    assert main([*argv, "--condition", "TC", "--episodes", "2", "--no-progress"]) == 0
    assert "estimate KF (fouled, sensors TC): R = 0.000" in capsys.readouterr().out
    assert main([*argv, "--condition", "nowhere", "--episodes", "2"]) == 2
    assert "needs a sensors among" in capsys.readouterr().err
    assert main(["primitive", "e1", "PI", "--condition", "KF", "--episodes", "1"]) == 2
    assert "--condition applies to the reactor" in capsys.readouterr().err


def test_a_controller_response_is_the_primitive_s_episode() -> None:
    """The report's trajectories run the phases the primitives run: the same outcome as the
    environment's for the same seed, a tuned PI after its relay experiment."""
    from analysis.reactor.responses import Stations, controller_response
    from systems.reactor.environment import ReactorEnvironment
    from systems.reactor.primitive_specs import trial_setup

    stations, environment = Stations(SCENARIO), ReactorEnvironment(None, SCENARIO)
    for controller, event in (("LQR", "regulate"), ("PI-ZN", "regulate-tuned")):
        response = controller_response(stations, 1, 5, controller)
        context = environment.start_episode(1, None, np.random.default_rng(5))
        for setup_event, algorithm in trial_setup(event, "KF"):
            environment.execute(1, setup_event, algorithm, context)
        outcome = environment.execute(1, event, controller, context)
        assert (response.outcome.success, response.outcome.error) == (
            outcome.success,
            outcome.error,
        )
        assert (response.tune is not None) == (event == "regulate-tuned")


def test_the_shortfall_names_the_part_the_model_misses() -> None:
    """LQR after the Kalman filter, clean: the model's final band and product band agree with
    Drake's episodes, its probability of staying below the safety limit is far lower (its spread
    of T_R after the set point step too wide); the spec's probability is at most each part's."""
    from analysis.reactor.models import regulate_prediction, regulation_parts
    from analysis.reactor.shortfall import shortfall_markdown, shortfalls

    model = regulation_parts(SCENARIO, 0, "LQR", "KF")
    point = regulate_prediction(SCENARIO, 0, "LQR", "KF").point
    assert point <= min(model[p] for p in ("final band", "safety limit", "product band")) + 1e-3
    row = AgreementRowStub(event="regulate", algorithm="LQR", state="clean", condition="KF")
    (found,) = shortfalls([row], SCENARIO, seed=0, episodes=12)
    assert found.worst_part == "safety limit"
    assert found.drake["safety limit"] - found.model["safety limit"] > 0.3
    assert abs(found.drake["final band"] - found.model["final band"]) < 0.2
    assert abs(found.model["mean there"] - found.drake["mean there"]) < 0.5
    assert found.model["spread there"] > 2 * found.drake["spread there"]
    assert "| LQR after KF, clean |" in shortfall_markdown([found])


@dataclass(frozen=True)
class AgreementRowStub:
    """The fields of an agreement row the shortfall reads (a rejected row)."""

    event: str
    algorithm: str
    state: str
    condition: str
    model_point: float = 0.38
    mc_estimate: float = 0.85
    agrees: bool = False


def test_the_monte_carlo_cache_is_read_back_only_for_the_same_measurement(tmp_path) -> None:
    from analysis.reactor.measure import measured_reliabilities

    cases = [c for c in all_cases() if c.event == "estimate" and c.condition == "TC"][:2]
    cache = tmp_path / "mc.json"
    first = measured_reliabilities(cases, 2, seed=4, cache=cache)
    stored = json.loads(cache.read_text())
    stored["proportions"][0]["successes"] = 7  # a changed file shows it was read
    cache.write_text(json.dumps(stored))
    again = measured_reliabilities(cases, 2, seed=4, cache=cache)
    assert again[next(iter(again))].successes == 7 and list(again) == list(first)
    other = measured_reliabilities(cases, 2, seed=5, cache=cache)  # another seed: measured
    assert other[next(iter(other))].successes <= 2
    cache.write_text("not json")
    with pytest.raises(ValueError, match="not a reactor Monte Carlo cache"):
        measured_reliabilities(cases, 2, seed=4, cache=cache)

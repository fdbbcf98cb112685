"""SUMO in the loop (`--agents sumo`) on a freshly synthesised SUMO town (one run, four scenarios)."""

from __future__ import annotations

import csv
import gzip
import json
import logging
import shutil
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.data import read_scenarios
from gendrive.data.synth import SynthConfig, synthesize
from gendrive.data.synth.sumo import SumoError
from gendrive.planning import get_planner
from gendrive.sim.agents import SumoAgents, SumoAgentsConfig, sumo_link
from gendrive.sim.agents.sumo_link import libsumo_problem
from gendrive.sim.evaluate import EvalConfig, Task, evaluate, evaluate_scenario
from gendrive.sim.metrics import MetricContext, run_metrics
from gendrive.sim.results import read_rows
from gendrive.sim.simulator import SimulationConfig, Simulator, initial_ego_state
from gendrive.testing import AgentSpec, make_scenario, straight_road


@pytest.fixture(scope="module")
def town(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("sumo_town") / "data"
    report = synthesize(path, 4, seed=3, config=SynthConfig(scenarios_per_run=4))
    assert report.written == 4 and not report.failures
    return path


def simulate(scenario, root: Path, planner: str = "log_replay", agents: str = "sumo", backend: str = "auto"):
    config = SimulationConfig(agents=agents, tracker="lqr", sumo_roots=(str(root),), sumo_backend=backend)
    return Simulator(config).run(scenario, get_planner(planner))


def collisions(history) -> int:
    result = run_metrics(MetricContext(history), ["no_ego_at_fault_collisions"])["no_ego_at_fault_collisions"]
    return result.details["number_of_collisions"]


def test_synth_saves_the_sumo_state_at_every_scenario_start_reproducibly(town):
    for scenario in read_scenarios(town):
        meta = scenario.metadata["sumo"]
        state = town / meta["state"]
        data = state.read_bytes()
        assert data[4:8] == b"\0\0\0\0"  # no gzip timestamp
        text = gzip.decompress(data).decode()
        assert "generated on" not in text and f'time="{meta["current_time"]:g}' in text.replace(".00", "")
    used = {scenario.metadata["sumo"]["state"] for scenario in read_scenarios(town)}
    saved = {p.relative_to(town).as_posix() for p in town.glob("networks/*/states/*.xml.gz")}
    assert saved == used  # states of windows no scenario was cut from are not kept


@pytest.mark.parametrize("planner", ["log_replay", "idm", "pdm_closed"])
def test_planners_run_under_sumo_agents_and_are_scored_cls_r_sumo(town, tmp_path, planner):
    summary = evaluate(EvalConfig(data=str(town), planner=planner, agents="sumo", limit=2), tmp_path / planner)
    assert summary["aggregation"] == "CLS-R (SUMO)" and summary["agents"] == "sumo"
    assert summary["scenarios_scored"] == 2 and summary["scenarios_errored"] == 0
    assert list(summary["config"]["simulation"]["sumo_roots"]) == [str(town.resolve())]


def test_sumo_replays_the_town_close_to_the_log_and_agents_appear_as_sumo_brings_them(town):
    scenario = next(iter(read_scenarios(town)))
    history = simulate(scenario, town)
    log, sim, first = scenario.agents, history.scenario.agents, scenario.current_index + 1
    n = log.num_agents
    assert sim.num_agents > n  # agents SUMO brought near later have rows of their own, valid from then on
    np.testing.assert_array_equal(sim.ids[:n], log.ids)
    np.testing.assert_array_equal(sim.x[:n, :first], log.x[:, :first])  # the logged history is kept
    assert not sim.valid[n:, :first].any() and sim.valid[n:].any(axis=1).all()
    both = log.valid[1:, first] & sim.valid[1:n, first]
    assert both.sum() >= 3
    gap = np.hypot(sim.x[1:n, first] - log.x[1:, first], sim.y[1:n, first] - log.y[1:, first])
    assert np.median(gap[both]) < 0.5  # the same town, one step on (loading a state is close, not exact)
    radius = np.hypot(sim.x - history.ego.center_x[0], sim.y - history.ego.center_y[0])
    assert np.all(radius[1:, first][sim.valid[1:, first]] < 80.0 + 2.0)  # observed within the sensor range
    np.testing.assert_array_equal(sim.x[0], log.x[0])  # the expert's track stays the log's


def test_a_hard_braking_ego_is_not_rear_ended_by_sumo_followers_where_log_replay_is(town):
    braked = 0
    for scenario in read_scenarios(town):
        if collisions(simulate(scenario, town, "stopped", agents="log")) == 0:
            continue
        braked += 1
        history = simulate(scenario, town, "stopped")  # the stopped planner brakes the ego to a standstill
        assert collisions(history) == 0, scenario.scenario_id
        assert np.abs(history.ego.vx[-1]) < 0.1
    assert braked >= 1  # the town has a scenario where the logged followers drive into the stopped ego


def test_same_scenario_same_rows(town, tmp_path):
    def rows(k: int) -> list[dict]:
        evaluate(EvalConfig(data=str(town), planner="idm", agents="sumo", limit=2), tmp_path / f"run{k}")
        with (tmp_path / f"run{k}" / "scenarios.csv").open() as f:
            return [{c: v for c, v in r.items() if not c.endswith(("_s", "_s_mean"))} for r in csv.DictReader(f)]

    first, second = rows(0), rows(1)
    assert len(first) == 2 and first == second  # every score, timings aside
    scenario = next(iter(read_scenarios(town)))
    assert_same_tracks(simulate(scenario, town).scenario.agents, simulate(scenario, town).scenario.agents)


def test_without_a_saved_state_the_configuration_is_run_to_the_scenario_start(town, tmp_path):
    copy = tmp_path / "data"
    shutil.copytree(town, copy)
    shutil.rmtree(next(copy.glob("networks/*/states")))
    scenario = next(iter(read_scenarios(copy)))
    rerun, loaded = simulate(scenario, copy).scenario.agents, simulate(scenario, town).scenario.agents
    first, n = scenario.current_index + 1, scenario.num_agents
    both = rerun.valid[1:n, first] & loaded.valid[1:n, first]
    gap = np.hypot(rerun.x[1:n, first] - loaded.x[1:n, first], rerun.y[1:n, first] - loaded.y[1:n, first])
    assert both.sum() >= 3 and np.median(gap[both]) < 0.5


def test_a_scenario_sumo_cannot_load_is_one_failed_row(town, tmp_path):
    not_synth = make_scenario(straight_road(), [AgentSpec(x=60, speed=10), AgentSpec(x=30, speed=10)])
    row = evaluate_scenario(Task(not_synth, "log_replay", simulation=SimulationConfig(agents="sumo")))
    assert "is not from `gendrive data synth`" in row["error"]
    # the SUMO files missing: every scenario fails with the reason, the run goes on and writes its files
    bare = tmp_path / "bare"
    bare.mkdir()
    for shard in town.glob("shard-*.arrow"):
        shutil.copy(shard, bare / shard.name)
    summary = evaluate(EvalConfig(data=str(bare), planner="log_replay", agents="sumo"), tmp_path / "out")
    assert summary["scenarios_given"] == 4 and summary["scenarios_errored"] == 4
    text = (tmp_path / "out" / "scenarios.csv").read_text()
    assert text.count("SUMO configuration networks/run-00000/town.sumocfg") == 4 and "not found under" in text


def test_cli_eval_agents_sumo(town, tmp_path):
    args = ["eval", "--data", str(town), "--planner", "log_replay", "--agents", "sumo", "--limit", "1", "-j", "1"]
    result = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "r")])
    assert result.exit_code == 0, result.output
    assert "CLS-R (SUMO)" in result.output
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["aggregation"] == "CLS-R (SUMO)" and summary["scenarios_scored"] == 1
    ran = "traci" if libsumo_problem() else "libsumo"  # what `auto` resolves to here, recorded per scenario
    assert summary["config"]["simulation"]["sumo_backend"] == "auto" and summary["sumo_backends"] == {ran: 1}
    assert [row["sumo_backend"] for row in read_rows(tmp_path / "r" / "scenarios.csv")] == [ran]


def assert_same_tracks(a, b) -> None:
    for name in ("ids", "types", "x", "y", "heading", "vx", "vy", "length", "width", "valid"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_libsumo_and_traci_give_the_same_trajectories(town):
    if why := libsumo_problem():
        pytest.skip(f"libsumo cannot be used here: {why}")
    for scenario in list(read_scenarios(town))[:2]:
        traci, libsumo = simulate(scenario, town, backend="traci"), simulate(scenario, town, backend="libsumo")
        assert_same_tracks(traci.scenario.agents, libsumo.scenario.agents)
        np.testing.assert_array_equal(traci.ego.center_x, libsumo.ego.center_x)


@pytest.fixture
def no_libsumo(monkeypatch):
    """libsumo made unimportable in this process (None in sys.modules) for one test, its cached probe reset."""
    monkeypatch.setitem(sys.modules, "libsumo", None)
    sumo_link._libsumo.cache_clear()
    sumo_link._log_fallback.cache_clear()
    yield
    sumo_link._libsumo.cache_clear()
    sumo_link._log_fallback.cache_clear()


def test_without_libsumo_traci_drives_sumo_and_a_log_line_says_why(town, no_libsumo, caplog):
    scenario = next(iter(read_scenarios(town)))
    with caplog.at_level(logging.WARNING, logger=sumo_link.__name__):
        history = simulate(scenario, town)
    (line,) = [r.getMessage() for r in caplog.records if r.name == sumo_link.__name__]
    assert "runs over TraCI" in line and "libsumo is not importable" in line and "pip install libsumo==" in line
    assert history.scenario.agents.valid[:, scenario.current_index + 1 :].any()
    assert history.config["sumo_backend"] == "traci"  # the backend that ran, not the `auto` asked for
    with pytest.raises(SumoError, match="libsumo SUMO backend cannot be used: libsumo is not importable"):
        simulate(scenario, town, backend="libsumo")


def test_a_second_simulation_beside_a_running_libsumo_one_goes_over_traci(town, caplog):
    if why := libsumo_problem():
        pytest.skip(f"libsumo cannot be used here: {why}")
    scenario = next(iter(read_scenarios(town)))
    vehicle = SimulationConfig().vehicle
    first = SumoAgents(scenario, (str(town),), vehicle)
    try:
        assert first.link.backend == "libsumo"
        with caplog.at_level(logging.WARNING, logger=sumo_link.__name__):
            second = SumoAgents(scenario, (str(town),), vehicle)
        second.close()
        assert second.link.backend == "traci" and "one per process" in caplog.text
        with pytest.raises(SumoError, match="already runs a simulation"):
            SumoAgents(scenario, (str(town),), vehicle, SumoAgentsConfig(backend="libsumo"))
    finally:
        first.close()
    assert libsumo_problem() == ""  # closed: the next simulation may use it again


def test_an_unknown_sumo_backend_is_refused():
    with pytest.raises(ValueError, match="sumo_backend must be one of auto, libsumo, traci"):
        SimulationConfig(agents="sumo", sumo_backend="socket")


def test_an_ego_whose_route_move_to_xy_replaced_is_routed_on_to_its_destination(town):
    scenario = next(iter(read_scenarios(town)))
    log, ego_row, start = scenario.agents, scenario.ego_index, scenario.current_index
    ego = initial_ego_state(scenario, SimulationConfig().vehicle)

    def logged(step: int):  # the ego at the log's pose of `step`
        x, y, h = (float(getattr(log, n)[ego_row, step]) for n in ("x", "y", "heading"))
        back = ego.vehicle.rear_axle_to_center
        return replace(ego, x=x - back * np.cos(h), y=y - back * np.sin(h), heading=h)

    agents = SumoAgents(scenario, (str(town),), SimulationConfig().vehicle)
    try:
        vehicle = agents.link.vehicle
        assert vehicle.getRoute(agents.ego_id)[-1] == agents.destination
        vehicle.setRoute(agents.ego_id, [vehicle.getRoadID(agents.ego_id)])  # what moveToXY does off the route
        agents.step(start, logged(start), logged(start + 1))
        assert vehicle.getRoute(agents.ego_id)[-1] == agents.destination
    finally:
        agents.close()

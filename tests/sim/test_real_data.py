"""Closed loop on real recordings (../shared/data): the expert scores high, a planner that never moves does not."""

import itertools

import numpy as np
import pytest
from tests.conftest import shared_data

from gendrive.data import read_scenarios
from gendrive.planning import get_planner
from gendrive.sim.metrics import CLS_METRICS, MetricContext, run_metrics, scenario_score
from gendrive.sim.simulator import SimulationConfig, Simulator


@pytest.fixture(scope="module")
def scenarios():
    found = list(itertools.islice(read_scenarios(shared_data("nuscenes_scenarionet_pkl")), 3))
    assert len(found) == 3, "the ScenarioNet reader should read the nuScenes scenes"
    return found


def scores(scenario, planner, tracker="lqr"):
    history = Simulator(SimulationConfig(tracker=tracker)).run(scenario, get_planner(planner))
    result = {k: v.score for k, v in run_metrics(MetricContext(history), list(CLS_METRICS)).items()}
    return {**result, "score": scenario_score(result)}


def test_log_replay_scores_high(scenarios):
    rows = [scores(s, "log_replay") for s in scenarios]
    assert np.mean([r["score"] for r in rows]) > 0.85
    assert all(r["no_ego_at_fault_collisions"] == 1.0 and r["ego_is_making_progress"] == 1.0 for r in rows)
    assert np.mean([r["ego_progress_along_expert_route"] for r in rows]) > 0.95


def test_a_planner_that_never_moves_makes_no_progress(scenarios):
    moving = [s for s in scenarios if np.ptp(s.agents.x[s.ego_index, s.current_index :]) > 20]
    assert moving, "expected the nuScenes egos to drive"
    for scenario in moving:
        row = scores(scenario, "stopped")
        assert row["ego_is_making_progress"] == 0.0 and row["score"] == 0.0

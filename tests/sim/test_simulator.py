import numpy as np
import pytest

from gendrive.control import Trajectory
from gendrive.planning import Planner, get_planner
from gendrive.sim.simulator import SimulationConfig, SimulationError, Simulator
from gendrive.testing import AgentSpec, make_scenario, straight_road


def scenario():
    return make_scenario(straight_road(), [AgentSpec(x=10, speed=10), AgentSpec(x=60, y=3.5, speed=8)])


@pytest.mark.parametrize("tracker", ["lqr", "ilqr"])
def test_log_replay_follows_the_log_closely(tracker):
    s = scenario()
    history = Simulator(SimulationConfig(tracker=tracker)).run(s, get_planner("log_replay"))
    assert history.num_samples == s.num_steps - s.current_index
    error = np.hypot(history.ego.center_x - s.agents.x[0, 20:], history.ego.center_y - s.agents.y[0, 20:])
    assert error.max() < 0.1
    np.testing.assert_allclose(history.times, np.arange(20, 171) * 0.1)


def test_replanning_rate_sets_the_number_of_plans():
    s = scenario()
    one_hz = Simulator(SimulationConfig(replan_interval_s=1.0, tracker="lqr")).run(s, get_planner("constant_velocity"))
    ten_hz = Simulator(SimulationConfig(replan_interval_s=0.1, tracker="lqr")).run(s, get_planner("constant_velocity"))
    assert len(one_hz.plans) == 16 and len(ten_hz.plans) == 151
    assert [step for step, _ in one_hz.plans][:3] == [20, 30, 40]


def test_a_stopped_planner_brings_the_ego_to_rest():
    history = Simulator(SimulationConfig(tracker="lqr")).run(scenario(), get_planner("stopped"))
    assert abs(history.ego.vx[-1]) < 0.1


class ShortPlanner(Planner):
    name = "short"

    def plan(self, planner_input):
        t = planner_input.time_s + np.arange(0, 2.0, 0.1)
        return Trajectory(t, 0 * t, 0 * t, 0 * t, 0 * t)


def test_too_short_a_plan_is_an_error_naming_the_planner():
    with pytest.raises(SimulationError, match="short"):
        Simulator().run(scenario(), ShortPlanner())


def test_a_horizon_stops_the_loop_and_cuts_the_log_it_is_scored_against():
    s = scenario()
    history = Simulator(SimulationConfig(tracker="lqr", horizon_s=4.0)).run(s, get_planner("log_replay"))
    assert history.num_samples == 41 and history.steps[-1] == s.current_index + 40
    assert history.scenario.num_steps == s.current_index + 41  # the metrics see the same 4 s of the log
    assert history.scenario.traffic_lights.state.shape[1] == history.scenario.num_steps
    np.testing.assert_array_equal(history.scenario.agents.x, s.agents.x[:, : s.current_index + 41])
    longer = Simulator(SimulationConfig(tracker="lqr", horizon_s=60.0)).run(s, get_planner("log_replay"))
    assert longer.num_samples == s.num_steps - s.current_index  # a horizon past the end runs the whole scenario


@pytest.mark.parametrize("horizon", [0.0, -1.0])
def test_a_horizon_that_is_not_positive_is_refused(horizon):
    with pytest.raises(ValueError, match="horizon_s must be positive"):
        SimulationConfig(horizon_s=horizon)

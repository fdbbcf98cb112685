import numpy as np
import pytest

from gendrive.data import read_scenarios
from gendrive.data.roadmap import SignalState, TrafficLights
from gendrive.data.scenario import AgentType
from gendrive.data.synth.job import SynthConfig, synthesize
from gendrive.planning import get_planner
from gendrive.sim.agents import IDMAgents, IDMAgentsConfig
from gendrive.sim.metrics import CLS_METRICS, MetricContext, run_metrics, scenario_score
from gendrive.sim.simulator import SimulationConfig, Simulator
from gendrive.testing import AgentSpec, four_way_intersection, make_scenario, straight_road

LQR = {"tracker": "lqr"}


def run(scenario, planner="stopped", agents="idm"):
    return Simulator(SimulationConfig(agents=agents, **LQR)).run(scenario, get_planner(planner))


def collisions(history) -> int:
    return run_metrics(MetricContext(history), ["no_ego_at_fault_collisions"])["no_ego_at_fault_collisions"].details[
        "number_of_collisions"
    ]


def braking_ego():
    """The ego at 10 m/s with a car 30 m behind it at the same speed (box centres)."""
    return make_scenario(straight_road(), [AgentSpec(x=60, speed=10), AgentSpec(x=30, speed=10)])


def test_an_idm_agent_behind_an_ego_that_brakes_hard_slows_down_and_does_not_rear_end_it():
    s = braking_ego()
    history = run(s)  # the stopped planner brakes the ego to a standstill
    follower, start = history.scenario.agents, s.current_index
    rear_of_ego = history.ego.center_x - history.ego.vehicle.length / 2
    front_of_follower = follower.x[1, start:] + s.agents.length[1] / 2
    assert np.all(front_of_follower < rear_of_ego)
    assert follower.speed[1, -1] < 0.1 and np.abs(history.ego.vx[-1]) < 0.1
    assert collisions(history) == 0
    # replaying the log, the same car drives on at 10 m/s into the ego
    logged = run(s, agents="log")
    assert logged.scenario is s and collisions(logged) >= 1


def test_an_agent_with_nothing_ahead_reaches_and_keeps_its_target_speed():
    limit = 15.0  # straight_road's speed limit: the agents' desired speed
    s = make_scenario(
        straight_road(num_lanes=3, length=600.0, speed_limit=limit),
        [AgentSpec(x=30, y=3.5, speed=12.0), AgentSpec(x=40, speed=6.0), AgentSpec(x=20, y=7.0, speed=limit)],
        route_lanes=[1],
    )
    tracks = run(s, "constant_velocity").scenario.agents  # the ego keeps up: every agent stays within the radius
    future = tracks.speed[:, s.current_index :]
    assert tracks.valid[1:, s.current_index :].all()
    assert future[1, -1] > 0.9 * limit and np.all(np.diff(future[1]) >= -1e-9)  # accelerates towards it
    assert future[1].max() <= limit + 1e-9
    np.testing.assert_allclose(future[2], limit, atol=1e-6)  # at it: stays there
    np.testing.assert_allclose(tracks.y[2, s.current_index :], 7.0)  # on its logged path


def test_agents_in_no_path_are_unaffected_and_open_loop_agents_replay_their_log():
    s = make_scenario(
        straight_road(speed_limit=8.0),
        [
            AgentSpec(x=60, speed=8),
            AgentSpec(x=35, speed=8),  # behind the ego
            AgentSpec(x=40, y=3.5, speed=8),  # in the other lane
            AgentSpec(x=90, y=-5.0, heading=np.pi / 2, speed=1.0, type=AgentType.PEDESTRIAN, length=0.6, width=0.6),
        ],
    )
    stopped, driving = run(s, "stopped").scenario.agents, run(s, "constant_velocity").scenario.agents
    assert stopped.valid[2, s.current_index :].all()
    np.testing.assert_array_equal(stopped.x[2], driving.x[2])
    np.testing.assert_array_equal(stopped.speed[2], driving.speed[2])
    assert not np.array_equal(stopped.x[1], driving.x[1])  # the follower does react
    for tracks in (stopped, driving):
        np.testing.assert_array_equal(tracks.x[3], s.agents.x[3])
        np.testing.assert_array_equal(tracks.y[3], s.agents.y[3])


def test_an_agent_appearing_later_enters_at_its_logged_state():
    s = make_scenario(
        straight_road(speed_limit=8.0),
        [AgentSpec(x=10, y=3.5, speed=8), AgentSpec(x=40, speed=8, valid_from=60)],
        route_lanes=[1],
    )
    tracks = run(s, "constant_velocity").scenario.agents
    assert not tracks.valid[1, s.current_index : 60].any() and tracks.valid[1, 60:].all()
    assert tracks.x[1, 60] == pytest.approx(s.agents.x[1, 60]) and tracks.speed[1, 60] == pytest.approx(8.0)


def test_agents_farther_than_the_radius_from_the_ego_are_removed():
    s = make_scenario(straight_road(), [AgentSpec(x=10, speed=0), AgentSpec(x=100, speed=10)])
    tracks = run(s).scenario.agents
    gone = np.flatnonzero(~tracks.valid[1, s.current_index :])[0] + s.current_index
    assert tracks.x[1, gone - 1] - 10 <= IDMAgentsConfig().radius < tracks.x[1, gone - 1] - 10 + 1.6
    assert not tracks.valid[1, gone:].any()


def test_an_agent_stops_at_a_red_light_its_log_drove_through():
    junction = four_way_intersection()
    lane = int(junction.incoming[1, 0])  # from the south, heading north
    stop = junction.stop_points[1, 0]
    path = junction.path(lane, junction.straight[1, 0], junction.outgoing[3, 0])
    num_steps = 171
    lights = TrafficLights(lane_index=[lane], state=np.full((1, num_steps), SignalState.RED), stop_point=stop[None])
    s = make_scenario(
        junction.map,
        [AgentSpec(x=-60, y=-1.75, speed=0.0), AgentSpec(path=path, path_s=5.0, speed=8.0)],
        traffic_lights=lights,
        route_lanes=[int(junction.incoming[0, 0])],
    )
    logged_front = s.agents.y[1, -1] + 2.4
    assert logged_front > stop[1] + 10  # the log runs the red light
    tracks = run(s).scenario.agents
    front = tracks.y[1, s.current_index :] + s.agents.length[1] / 2
    assert front.max() <= stop[1] + 0.1 and tracks.speed[1, -1] < 0.1


def test_a_log_ending_standing_holds_the_agent_where_the_log_left_it():
    s = make_scenario(straight_road(), [AgentSpec(x=10, speed=0.0), AgentSpec(x=50, y=3.5, speed=0.0)])
    tracks = run(s).scenario.agents
    np.testing.assert_allclose(tracks.x[1, s.current_index :], 50.0, atol=1e-6)


def test_the_config_has_the_devkit_parameters():
    cfg = IDMAgentsConfig()
    idm = cfg.idm
    assert (idm.fallback_target_velocity, idm.min_gap_to_lead_agent, idm.headway_time) == (10.0, 1.0, 1.5)
    assert (idm.accel_max, idm.decel_max, idm.acceleration_exponent) == (1.0, 2.0, 4.0)
    assert (cfg.minimum_path_length, cfg.radius, cfg.reactive_types) == (20.0, 100.0, (int(AgentType.VEHICLE),))


def test_unknown_agent_models_are_refused():
    with pytest.raises(ValueError, match="agents must be one of log, idm"):
        SimulationConfig(agents="sumo-ish")


@pytest.fixture(scope="module")
def sumo_scenarios(tmp_path_factory):
    """Two scenarios from one SUMO run of `gendrive data synth` (vehicles, pedestrians, signals)."""
    path = tmp_path_factory.mktemp("reactive-synth") / "data"
    assert synthesize(path, 2, seed=7, workers=1, config=SynthConfig(scenarios_per_run=2)).written == 2
    return list(read_scenarios(path))


@pytest.mark.parametrize("planner", ["log_replay", "idm", "pdm_closed", "constant_velocity"])
def test_every_planner_runs_unchanged_under_each_agent_model(sumo_scenarios, planner):
    s = sumo_scenarios[0]
    for agents in ("log", "idm"):
        history = Simulator(SimulationConfig(agents=agents)).run(s, get_planner(planner))
        scores = {k: r.score for k, r in run_metrics(MetricContext(history), list(CLS_METRICS)).items()}
        assert 0.0 <= scenario_score(scores) <= 1.0
        assert history.config["agents"] == agents and history.num_samples == s.num_steps - s.current_index


def test_reactive_agents_are_deterministic_and_move_on_their_logged_paths(sumo_scenarios):
    s = sumo_scenarios[1]
    a, b = (run(s, "idm").scenario.agents for _ in range(2))
    for name in ("x", "y", "heading", "vx", "vy", "valid"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    agents = IDMAgents(s)
    assert (s.agents.types[agents.rows] == AgentType.VEHICLE).all() and len(agents.rows) > 0
    start = s.current_index
    for row in agents.rows:  # every simulated position lies on the agent's logged path or its straight end
        valid = s.agents.valid[row]
        logged = np.stack([s.agents.x[row, valid], s.agents.y[row, valid]], -1)
        steps = np.flatnonzero(a.valid[row, start:]) + start
        simulated = np.stack([a.x[row, steps], a.y[row, steps]], -1)
        nearest = np.linalg.norm(simulated[:, None] - logged[None], axis=-1).min(axis=1, initial=np.inf)
        h = s.agents.heading[row, valid][-1]
        rel = simulated - logged[-1]
        on_continuation = (rel @ [np.cos(h), np.sin(h)] >= 0) & (np.abs(rel @ [-np.sin(h), np.cos(h)]) < 0.1)
        assert np.all((nearest < 1.0) | on_continuation)

"""A hand-made generated scene for the check and judge tests: the ego behind a stopped car on a two-lane road, with
one sample braking behind it, one driving into it and one leaving the road."""

from __future__ import annotations

import numpy as np

from gendrive.features import SMALL
from gendrive.prefs.scene import GeneratedScene
from gendrive.testing import AgentSpec, make_scenario, straight_road

BRAKES, HITS, LEAVES_ROAD = 0, 1, 2


def stopped_car_scene() -> GeneratedScene:
    """Ego at 8 m/s in lane 0; a stopped car 20 m ahead in lane 0; a car alongside in lane 1 at 8 m/s.

    Samples: BRAKES (stops within 8 m), HITS (keeps 8 m/s), LEAVES_ROAD (slows to 4 m/s and turns right, off the
    road's right edge at y = -1.75 m, clear of the stopped car).
    """
    road = straight_road(num_lanes=2, length=400.0)
    agents = [AgentSpec(x=60.0, speed=8.0), AgentSpec(x=80.0, speed=0.0), AgentSpec(x=60.0, y=3.5, speed=8.0)]
    scenario = make_scenario(road, agents, route_lanes=[0], scenario_id="stopped-car")
    step = scenario.current_index
    f = SMALL
    ego_actions = np.zeros((3, f.future_steps, 2))
    ego_actions[BRAKES, :, 0] = -4.0  # stopped after 2 s and 8 m (the speed is kept >= 0)
    ego_actions[LEAVES_ROAD, :2, 0] = -4.0  # 8 -> 4 m/s in 1 s
    ego_actions[LEAVES_ROAD, :4, 1] = -0.25  # then heading 0.5 rad to the right
    actions = np.zeros((3, f.num_predicted, f.future_steps, 2))
    actions[:, 0] = ego_actions
    return GeneratedScene.from_actions(scenario, step, actions, SMALL)

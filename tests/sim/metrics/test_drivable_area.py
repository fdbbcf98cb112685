from dataclasses import replace

import numpy as np
import pytest

from gendrive.data.drivable import derive_drivable_area
from gendrive.data.polylines import Polylines
from gendrive.data.roadmap import MapLines, RoadEdgeType
from gendrive.sim.history import logged_ego_history
from gendrive.sim.metrics import MetricContext, get_metric
from gendrive.testing import AgentSpec, make_scenario, straight_road

from .helpers import TIME, scene

METRIC = get_metric("drivable_area_compliance")


def test_driving_on_the_road_complies():
    assert METRIC.compute(scene(AgentSpec(x=20, speed=10))).score == 1.0


def test_a_corner_a_little_over_the_edge_is_tolerated():
    # road edge at y = -1.75; ego centre at y = -0.75: the right corners are 0.15 m over the edge (< 0.3 m)
    context = scene(AgentSpec(x=20, y=-0.75, speed=10))
    result = METRIC.compute(context)
    assert 0.1 < result.details["max_corner_distance_off_road"] < 0.3
    assert result.score == 1.0


def test_a_corner_off_the_drivable_area_fails():
    # the ego drifts right until its right corners are 0.5 m past the road edge
    y = -np.clip(TIME * 0.3, 0.0, 1.35)
    context = scene(AgentSpec(x=20, speed=10), ego_xy=(20 + 10 * TIME, y))
    result = METRIC.compute(context)
    assert result.details["max_corner_distance_off_road"] > 0.3
    assert result.score == 0.0


def _waymo_like(scenario):
    """The scene's road as a Waymo map gives it: centerlines without boundaries or drivable polygons, and oriented
    road edges (road on their left) bounding a 3 m shoulder right of lane 0: y from -4.75 to 5.25."""
    road = scenario.map
    lanes = replace(
        road.lanes,
        left_boundaries=Polylines.empty(len(road.lanes)),
        right_boundaries=Polylines.empty(len(road.lanes)),
    )
    xs = np.array([0.0, 300.0])
    edges = MapLines.build(
        ["right", "left"],
        [np.stack([xs, [-4.75, -4.75]], -1), np.stack([xs[::-1], [5.25, 5.25]], -1)],
        kinds=[RoadEdgeType.BOUNDARY, RoadEdgeType.BOUNDARY],
    )
    areas, source = derive_drivable_area(lanes)
    new_map = replace(road, lanes=lanes, road_edges=edges, drivable_areas=areas, drivable_source=source)
    return replace(scenario, map=new_map)


def _context(y: float) -> MetricContext:
    scenario = make_scenario(straight_road(), [AgentSpec(x=20, y=y, speed=10)])
    return MetricContext(logged_ego_history(_waymo_like(scenario)))


def test_on_a_map_with_road_edges_the_edges_decide_not_the_buffered_lanes():
    on_shoulder = _context(-2.9)  # right corners at y = -4.05: 0.25 m beyond the buffered lane, on the shoulder
    assert on_shoulder.map_index.road_edges is not None
    assert on_shoulder.map_index.drivable.distance(on_shoulder.ego_corners.reshape(-1, 2)).max() > 0.3
    assert METRIC.compute(on_shoulder).score == 1.0
    assert on_shoulder.map_index.on_drivable(on_shoulder.ego_corners.reshape(-1, 2)).all()  # PDM scoring agrees
    across = _context(-4.2)  # right corners at y = -5.35: 0.6 m across the right road edge
    result = METRIC.compute(across)
    assert result.details["max_corner_distance_off_road"] == pytest.approx(0.6, abs=0.01)
    assert result.score == 0.0

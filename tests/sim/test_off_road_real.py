"""Off-road on real maps, per source: the logged expert stays on the road; a point 1.5 m to its right past the road's
edge (a road edge on Waymo maps, the drivable outline elsewhere) is off it."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
import shapely.ops
from tests.conftest import shared_data

from gendrive.data import read_scenarios
from gendrive.data.map_index import MapIndex
from gendrive.geometry.boxes import box_corners
from gendrive.sim.metrics.drivable_area import MAX_VIOLATION_DISTANCE

ACROSS = 1.5  # [m] past the road's edge
REACH = 30.0  # [m] how far to the ego's right the road's edge is looked for
VERGE = 3.0  # [m] of verge beyond the edge (to the next edge crossed) for the point to be surely off the road

# folder, scenes read at most, whether oriented road edges decide off-road there
SOURCES = [
    ("womd_gpudrive_json", 80, True),
    ("womd_official_tfrecord", 10, True),
    ("nuscenes_scenarionet_pkl", 10, False),
    ("av2_motion_forecasting", 10, False),
    ("av2_sensor_logs", 10, False),
    ("ngsim_commonroad_xml", 80, False),
]


# share of scenes whose logged expert keeps every corner within 0.3 m of the road; NGSIM: 55 of 59 (the Lankershim
# lanelets leave out left-turn bays and parts of junctions that the recorded vehicles drive through)
EXPERT_ON_ROAD = {folder: 1.0 for folder, _, _ in SOURCES} | {"ngsim_commonroad_xml": 0.93}


def _with_future(folder: str, limit: int):
    scenes = [
        s
        for s, _ in zip(read_scenarios(shared_data(folder)), range(limit), strict=False)
        if s.num_steps > s.current_index + 1
    ]
    assert scenes, f"no scene with a future read from {folder}"
    return scenes


def _expert_corners(scenario) -> np.ndarray:
    tracks, e = scenario.agents, scenario.ego_index
    valid = tracks.valid[e]
    valid[: scenario.current_index] = False
    return box_corners(
        tracks.x[e][valid], tracks.y[e][valid], tracks.heading[e][valid], tracks.length[e], tracks.width[e]
    )


def _across_the_edge(scenario, index: MapIndex) -> np.ndarray | None:
    """(1, 2) the point ACROSS m past the first road edge (on Waymo maps; the drivable area's outline elsewhere) met
    by a ray from the ego's centre to its right; None when the ray meets no edge within `REACH` m or the verge
    beyond it is narrower than `VERGE` m (another edge follows)."""
    tracks, e, t = scenario.agents, scenario.ego_index, scenario.current_index
    center = np.array([tracks.x[e, t], tracks.y[e, t]])
    heading = float(tracks.heading[e, t])
    right = np.array([np.sin(heading), -np.cos(heading)])
    if index.road_edges is not None:
        lines = scenario.map.road_edges.polylines
        boundary = shapely.MultiLineString([lines[i] for i in range(len(lines)) if len(lines[i]) >= 2])
    else:  # the outline, with gaps under 1 m between pieces of the area (adjacent lanelets) closed
        closed = index.drivable.union.buffer(0.5).buffer(-0.5)
        boundary = shapely.MultiLineString([g.exterior for g in getattr(closed, "geoms", [closed])])
    ray = shapely.LineString([center, center + REACH * right])
    crossings = shapely.get_coordinates(ray.intersection(boundary))
    along = np.sort((crossings - center) @ right)
    if len(along) == 0 or (len(along) > 1 and along[1] - along[0] < VERGE):
        return None
    return (center + (along[0] + ACROSS) * right)[None]


@pytest.mark.parametrize(("folder", "limit", "by_edges"), SOURCES, ids=[s[0] for s in SOURCES])
def test_the_logged_expert_is_on_the_road_and_its_box_across_the_edge_is_off_it(folder, limit, by_edges):
    on_road, off_road, scenes = [], [], _with_future(folder, limit)
    for scenario in scenes:
        index = MapIndex.build(scenario.map)
        assert (index.road_edges is not None) == by_edges, scenario.scenario_id
        on_road.append(index.off_road_distance(_expert_corners(scenario).reshape(-1, 2)).max())
        moved = _across_the_edge(scenario, index)
        if moved is not None:
            off_road.append(index.off_road_distance(moved).max())
    on_road, off_road = np.asarray(on_road), np.asarray(off_road)
    print(folder, "expert off by >= 0.3 m:", np.round(on_road[on_road >= MAX_VIOLATION_DISTANCE], 2))
    assert len(off_road) >= len(scenes) / 2, f"{len(off_road)} of {len(scenes)} scenes with a verge"
    assert np.all(off_road > 0.0), np.round(off_road, 2)
    assert np.mean(on_road < MAX_VIOLATION_DISTANCE) >= EXPERT_ON_ROAD[folder]

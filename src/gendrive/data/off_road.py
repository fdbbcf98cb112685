"""Which rule decides off-road for a map: oriented road edges or drivable-area polygons.

One definition serves every stage that asks whether a point is on the road (the `drivable_area_compliance`
metric, PDM-Closed's scorer and the Gen-Drive planner's plan scoring through `MapIndex`, and the bird's-eye views
through `gendrive.report.map_layer`):

* maps whose sources give no drivable area and no lane boundaries (Waymo: the Scenario proto, GPUDrive JSON,
  ScenarioNet conversions of Waymo), but road edges: the edges decide, with the Waymo Open Dataset sim-agents
  metric's signed distance (`gendrive.geometry.road_edges`). Buffering the centerlines instead calls a right turn
  into a wide road, a bay or a car park "off road": on the 69 GPUDrive scenes with a future in ../shared/data the
  logged expert has a corner 0.3 m or more outside the buffered lanes in 23 of them and outside the road edges in
  none;
* every other map: the drivable-area polygons (given, or the union of lane polygons built from boundaries),
  together with the lanes (`MapIndex.drivable`). Their road edges are not used: nuScenes and Argoverse 2 edges are
  traced from drivable-area outlines without Waymo's orientation (the logged expert is "off" them by 3-11 m).
"""

from __future__ import annotations

from gendrive.data.roadmap import DrivableSource, RoadMap
from gendrive.geometry.road_edges import RoadEdgeSet


def decided_by_road_edges(road: RoadMap) -> bool:
    """True when the map's road edges decide off-road (see the module docstring)."""
    return len(road.road_edges) > 0 and road.drivable_source in (DrivableSource.LANE_CENTERLINES, DrivableSource.NONE)


def road_edge_set(road: RoadMap) -> RoadEdgeSet:
    """The map's road edges (every `RoadEdgeType`) indexed for signed-distance queries."""
    edges = road.road_edges.polylines
    return RoadEdgeSet(edges.points, edges.offsets)

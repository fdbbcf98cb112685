"""`MapIndex`: a scenario's map prepared for nuPlan's map queries (built once per scenario), read by the metrics
(`gendrive.sim.metrics`) and by map-aware planners (`gendrive.planning`).

nuPlan's metrics ask which lane or lane connectors contain a point, which roadblock a lane belongs to, whether a
point is in the drivable area or an intersection (nuplan-devkit @e9241677, `nuplan/planning/metrics/utils/
route_extractor.py`, `nuplan/common/maps/abstract_map.py`). gendrive maps carry lanes (with an `is_connector` flag)
but no roadblocks, so they are rebuilt:

* lane polygons: left + reversed right boundary where both are given, else the centerline buffered by 1.9 m
  (the rule `gendrive.data.drivable` derives drivable areas with); bike lanes are left out, as nuPlan's lane
  layer has none;
* roadblocks (nuPlan lane groups): connected components of the left/right-neighbour graph among non-connector
  lanes; roadblock connectors: connectors grouped by (roadblock before, roadblock after); a roadblock's polygon is
  the union of its lanes' polygons;
* drivable area: the map's drivable-area polygons, car parks and driveways (nuPlan's drivable layer holds its car
  parks), together with the lane polygons (in nuPlan lanes lie inside the drivable layer, so adding them only
  matters for sources whose drivable areas are partial); on maps whose oriented road edges decide off-road
  (`gendrive.data.off_road`: Waymo) the road edges' signed distance replaces it in `off_road_distance` and
  `on_drivable`, the two queries every off-road check goes through; a lane that ends (starts) without a successor
  (predecessor) at the border of the mapped area (within `BORDER_TOLERANCE` of the lanes' convex hull) is taken to
  go on beyond it: `MAP_BORDER_EXTENSION` more metres of its end cross-section count as drivable. Recordings
  outlast their maps: on the NGSIM US-101 scenes the lanelets stop where the recording area does, and at the last
  step a vehicle's front bumper is past them (1.3-1.9 m beyond the lane end for the logged ego in 3 of 59 scenes);
* intersections: `AreaType.INTERSECTION` areas and the polygons of intersection lanes and connectors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from gendrive.data.drivable import DEFAULT_HALF_WIDTH
from gendrive.data.off_road import decided_by_road_edges, road_edge_set
from gendrive.data.polylines import Adjacency
from gendrive.data.roadmap import AreaType, LaneType, RoadMap
from gendrive.geometry.regions import PolygonSet
from gendrive.geometry.road_edges import RoadEdgeSet

BORDER_TOLERANCE = 2.0  # [m] from the lanes' convex hull for a lane end to lie on the border of the mapped area
MAP_BORDER_EXTENSION = 10.0  # [m] a lane ending at that border is taken to continue straight on


class MapError(ValueError):
    """The map lacks what the metrics need (no lane and no drivable area)."""


@dataclass(eq=False)
class MapIndex:
    """Lanes (E of them, indices into `RoadMap.lanes`) with polygons, roadblocks and query structures.

    Attributes:
        lane_ids: (E,) index of each indexed lane in `RoadMap.lanes`.
        lanes: polygon set over the E lane polygons.
        is_connector: (E,) bool.
        successors, predecessors: E x E graphs (indices into the E indexed lanes).
        speed_limit: (E,) [m/s], NaN where unknown.
        centerlines: E (n_i, 2) baselines.
        centerline_geometries: (E,) the baselines as shapely line strings.
        roadblock: (E,) roadblock index of each lane.
        roadblocks: polygon set over the roadblocks.
        drivable: polygon set of the drivable area (areas and lanes).
        intersections: polygon set of intersection areas.
        road_edges: the oriented road edges when they decide off-road (`gendrive.data.off_road`), else None.
    """

    lane_ids: np.ndarray
    lanes: PolygonSet
    is_connector: np.ndarray
    successors: list[np.ndarray]
    predecessors: list[np.ndarray]
    speed_limit: np.ndarray
    centerlines: list[np.ndarray]
    centerline_geometries: np.ndarray
    roadblock: np.ndarray
    roadblocks: PolygonSet
    drivable: PolygonSet
    intersections: PolygonSet
    road_edges: RoadEdgeSet | None = None

    @classmethod
    def build(cls, road: RoadMap) -> MapIndex:
        lanes = road.lanes
        keep = np.flatnonzero(lanes.lane_type != LaneType.BIKE) if len(lanes) else np.zeros(0, np.int64)
        if len(keep) == 0 and len(road.drivable_areas) == 0:
            raise MapError("the map has no lanes and no drivable area; nuPlan's metrics cannot be computed")
        local = np.full(len(lanes), -1)
        local[keep] = np.arange(len(keep))
        polys = _lane_polygons(lanes, keep)
        succ = [_local(lanes.successors[i], local) for i in keep]
        pred = [_local(lanes.predecessors[i], local) for i in keep]
        is_connector = lanes.is_connector[keep]
        roadblock = _roadblocks(lanes.left_neighbors, lanes.right_neighbors, keep, local, is_connector, succ, pred)
        groups = [np.flatnonzero(roadblock == r) for r in range(roadblock.max() + 1)] if len(keep) else []
        intersection_polys = [p for p in road.areas.polygons.to_shapely()] if len(road.areas) else []
        intersection_polys = [
            p for p, kind in zip(intersection_polys, road.areas.kinds, strict=True) if kind == AreaType.INTERSECTION
        ]
        flagged = lanes.is_intersection[keep] | is_connector
        intersection_polys += [polys[i] for i in np.flatnonzero(flagged)]
        return cls(
            lane_ids=keep,
            lanes=PolygonSet(polys),
            is_connector=is_connector,
            successors=succ,
            predecessors=pred,
            speed_limit=lanes.speed_limit[keep].astype(np.float64),
            centerlines=[np.asarray(lanes.centerlines[i], np.float64) for i in keep],
            centerline_geometries=np.asarray([shapely.LineString(lanes.centerlines[i]) for i in keep], dtype=object),
            roadblock=roadblock,
            roadblocks=PolygonSet([shapely.union_all([polys[i] for i in g]) for g in groups]),
            drivable=PolygonSet(
                list(road.drivable_areas.polygons.to_shapely())
                + _drivable_extras(road)
                + polys
                + _beyond_the_map(lanes, keep, succ, pred)
            ),
            intersections=PolygonSet(intersection_polys),
            road_edges=road_edge_set(road) if decided_by_road_edges(road) else None,
        )

    def off_road_distance(self, points: np.ndarray) -> np.ndarray:
        """(P,) how far [m] points (P, 2) lie off the road: 0 on it, inf when nothing on the map is drivable."""
        points = np.asarray(points, np.float64).reshape(-1, 2)
        if self.road_edges is not None:
            return np.maximum(self.road_edges.signed_distance(points), 0.0)
        return self.drivable.distance(points)

    def on_drivable(self, points: np.ndarray) -> np.ndarray:
        """(P,) bool: points (P, 2) on the road (a drivable polygon holds or touches them; on the road side of the
        nearest road edge, or on it)."""
        points = np.asarray(points, np.float64).reshape(-1, 2)
        if self.road_edges is not None:
            return self.road_edges.signed_distance(points) <= 0.0
        inside = np.zeros(len(points), dtype=bool)
        inside[self.drivable.containing(points)[0]] = True
        return inside

    def local(self, lane_indices: np.ndarray) -> np.ndarray:
        """Indices into the E indexed lanes of `RoadMap.lanes` indices (-1 for lanes left out, e.g. bike lanes)."""
        lookup = np.full(int(self.lane_ids.max(initial=-1)) + 1, -1, dtype=np.int64)
        lookup[self.lane_ids] = np.arange(len(self.lane_ids))
        lane_indices = np.asarray(lane_indices, dtype=np.int64)
        inside = (lane_indices >= 0) & (lane_indices < len(lookup))
        return np.where(inside, lookup[np.where(inside, lane_indices, 0)], -1)


def _lane_polygons(lanes, indices) -> list:
    left, right = lanes.left_boundaries, lanes.right_boundaries
    out = []
    for i in indices:
        if len(left[i]) >= 2 and len(right[i]) >= 2:
            poly = shapely.Polygon(np.concatenate([left[i], right[i][::-1]]))
            out.append(poly if poly.is_valid else shapely.make_valid(poly))
        else:
            out.append(shapely.buffer(shapely.LineString(lanes.centerlines[i]), DEFAULT_HALF_WIDTH, cap_style="flat"))
    return out


def _beyond_the_map(lanes, keep, succ: list[np.ndarray], pred: list[np.ndarray]) -> list:
    """Rectangles continuing the lanes that run off the mapped area (see the module docstring).

    A lane's end cross-section is its two boundaries' last points (first points at its start), or the centerline's
    end point +- `DEFAULT_HALF_WIDTH` where the source gives no boundaries; it is swept `MAP_BORDER_EXTENSION`
    metres along the centerline's last (first) segment.
    """
    if len(keep) == 0:
        return []
    hull = shapely.MultiPoint(lanes.centerlines.points).convex_hull.boundary
    out = []
    for e, lane in enumerate(keep):
        line = np.asarray(lanes.centerlines[lane], np.float64)
        if len(line) < 2:
            continue
        for at_end, neighbours in ((True, succ[e]), (False, pred[e])):
            if len(neighbours):
                continue
            tip, before = (line[-1], line[-2]) if at_end else (line[0], line[1])
            if hull.distance(shapely.Point(tip)) > BORDER_TOLERANCE:
                continue
            ahead = (tip - before) / max(np.linalg.norm(tip - before), 1e-9)
            left, right = lanes.left_boundaries[lane], lanes.right_boundaries[lane]
            pick = -1 if at_end else 0
            if len(left) >= 2 and len(right) >= 2:
                a, b = np.asarray(left[pick], np.float64), np.asarray(right[pick], np.float64)
            else:
                normal = np.array([-ahead[1], ahead[0]]) * DEFAULT_HALF_WIDTH
                a, b = tip + normal, tip - normal
            sweep = ahead * MAP_BORDER_EXTENSION
            out.append(shapely.Polygon([a, b, b + sweep, a + sweep]).buffer(0))
    return out


def _drivable_extras(road: RoadMap) -> list:
    """Car parks and driveways, which nuPlan's drivable layer includes (its `carpark_area`s)."""
    if not len(road.areas):
        return []
    polys = road.areas.polygons.to_shapely()
    return [p for p, kind in zip(polys, road.areas.kinds, strict=True) if kind in (AreaType.CARPARK, AreaType.DRIVEWAY)]


def _local(targets: np.ndarray, local: np.ndarray) -> np.ndarray:
    mapped = local[targets]
    return mapped[mapped >= 0]


def _roadblocks(left: Adjacency, right: Adjacency, keep, local, is_connector, succ, pred) -> np.ndarray:
    """(E,) roadblock index: neighbour components for lanes, (before, after) groups for connectors."""
    num = len(keep)
    if num == 0:
        return np.zeros(0, np.int64)
    rows, cols = [], []
    for graph in (left, right):
        for e, lane in enumerate(keep):
            for n in _local(graph[lane], local):
                if not is_connector[e] and not is_connector[n]:
                    rows.append(e)
                    cols.append(n)
    adjacency = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(num, num))
    _, component = connected_components(adjacency, directed=False)
    out = np.where(is_connector, -1, component)
    keys: dict[tuple[int, int], int] = {}
    next_id = int(component.max()) + 1
    for e in np.flatnonzero(is_connector):
        before = int(component[pred[e][0]]) if len(pred[e]) else -1 - e
        after = int(component[succ[e][0]]) if len(succ[e]) else -1 - e
        if (before, after) not in keys:
            keys[(before, after)] = next_id
            next_id += 1
        out[e] = keys[(before, after)]
    _, dense = np.unique(out, return_inverse=True)
    return dense.astype(np.int64)

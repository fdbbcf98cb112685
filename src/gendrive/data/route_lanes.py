"""The lanes the ego drives along its route from where it is: its starting lane, then the route's lanes in turn.

Shared by the route centreline of the IDM and PDM-Closed planners (`gendrive.planning.centerline`) and the route
polylines of a training sample (`gendrive.features.route`), after nuPlan's IDM planner (nuplan-devkit @e9241677,
`nuplan/planning/simulation/planner/idm_planner.py`: starting edge, breadth-first search over the route's lanes)
and tuplan_garage's PDM (autonomousvision/tuplan_garage @b51d5d04, `abstract_pdm_planner.py::_get_starting_lane`,
`utils/graph_search/dijkstra.py`):

1. the starting lane is the lane best matching the ego's pose (distance to the centreline plus twice the heading
   error, `gendrive.data.route.lane_candidates`), a route lane being preferred unless it matches clearly worse
   (by `ROUTE_PREFERENCE`);
2. a shortest-path search (lane lengths as costs) along successors that stay on the route's lanes reaches the lane
   latest in the route (Dijkstra's "deepest path" when the route's end is not reachable). `Route.lane_indices` may
   be a driving sequence (matched routes) or every lane of the route's roadblocks or edges (nuPlan missions, SUMO
   routes): both work, and the sequence never changes lanes sideways.

Beyond the route's latest lane, callers go on with `gendrive.data.route.extend_route` (the straightest successors).
"""

from __future__ import annotations

import heapq

import numpy as np

from gendrive.data.roadmap import Lanes
from gendrive.data.route import MAX_MATCH_DISTANCE, lane_candidates
from gendrive.geometry.polylines import cumulative_length

#: how far from a lane's centreline the ego may be and still start on it [m] (a wider search than route matching)
START_LANE_DISTANCE = 2 * MAX_MATCH_DISTANCE
#: a route lane is preferred to a better-matching lane off the route when its matching cost (distance [m] plus twice
#: the heading error [rad]) is at most this much worse
ROUTE_PREFERENCE = 1.0
#: maximal number of lanes searched along the route (tuplan_garage's `search_depth`)
SEARCH_DEPTH = 30


def starting_lanes(lanes: Lanes, route: np.ndarray, xy: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """The lane the ego starts on at each pose: the best-matching route lane near it, else the best lane of the map.

    Args:
        lanes: the map's lanes.
        route: (L_r,) route lane indices (`Route.lane_indices`).
        xy: (P, 2) the ego's positions [m].
        heading: (P,) its headings [rad].

    Returns:
        (P,) int64 lane indices, -1 where no lane lies within `START_LANE_DISTANCE` with a heading within 60
        degrees.
    """
    found, cost = lane_candidates(lanes, xy, heading, k=8, max_distance=START_LANE_DISTANCE)
    finite = np.isfinite(cost)
    preferred = finite & np.isin(found, route) & (cost <= cost[:, :1] + ROUTE_PREFERENCE)
    first = np.where(preferred.any(axis=1), np.argmax(preferred, axis=1), 0)  # candidates are sorted by cost
    return np.where(finite[:, 0], found[np.arange(len(found)), first], -1).astype(np.int64)


def starting_lane(lanes: Lanes, route: np.ndarray, x: float, y: float, heading: float) -> int | None:
    """`starting_lanes` of one pose (x, y [m], heading [rad]); None where no lane matches."""
    lane = int(starting_lanes(lanes, route, np.array([[x, y]]), np.array([heading]))[0])
    return None if lane < 0 else lane


def route_lane_sequence(lanes: Lanes, route: np.ndarray, start: int) -> list[int]:
    """Lanes from `start` along successors on the route to the lane latest in the route (Dijkstra by length).

    Args:
        lanes: the map's lanes.
        route: (L_r,) route lane indices in driving order (repeats allowed; the first occurrence counts).
        start: the starting lane.

    Returns:
        The lane sequence, `start` first; just [start] when `start` is not a route lane.
    """
    rank: dict[int, int] = {}
    for i, lane in enumerate(route.tolist()):
        rank.setdefault(lane, i)
    if start not in rank:
        return [start]
    lengths = {}
    dist, parent, depth = {start: 0.0}, {start: -1}, {start: 1}
    queue, done = [(0.0, start)], set()
    while queue:
        d, lane = heapq.heappop(queue)
        if lane in done:
            continue
        done.add(lane)
        if depth[lane] >= SEARCH_DEPTH:
            continue
        if lane not in lengths:
            lengths[lane] = float(cumulative_length(lanes.centerlines[lane])[-1])
        for nxt in lanes.successors[lane].tolist():
            if nxt in rank and nxt not in done and d + lengths[lane] < dist.get(nxt, np.inf):
                dist[nxt], parent[nxt], depth[nxt] = d + lengths[lane], lane, depth[lane] + 1
                heapq.heappush(queue, (dist[nxt], nxt))
    end = max(done, key=lambda lane: (rank[lane], -dist[lane]))
    sequence = [end]
    while parent[sequence[-1]] >= 0:
        sequence.append(parent[sequence[-1]])
    return sequence[::-1]

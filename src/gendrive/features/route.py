"""Route polylines of a sample: R pieces of the ego's route from where the ego is, in driving order.

`FeatureConfig.route_order` says which pieces:

- `driven`: those of the lane sequence the ego drives, the one the IDM and PDM planners follow
  (`gendrive.data.route_lanes`): the starting lane (the best-matching route lane near the ego), its successors on
  the route's lanes up to the route's latest lane, then the straightest successors
  (`gendrive.data.route.extend_route`) as far as R pieces need; from the starting lane's piece under the ego (the
  one whose span holds the ego's projection onto the lane) on. A route holding every lane of each edge or
  roadblock (SUMO, nuPlan) so gives the lanes the ego itself drives through each edge. Like the planners'
  centreline, the sequence never changes lanes sideways: where the route needs a lane change (an on-ramp lane
  ending, an exit taken from another lane), the pieces run on along the ego's own lane. Where no route lane matches
  the ego (no route, or the ego off it), the `lanes` order is used.
- `lanes`: every route lane's pieces, lane by lane in route order, from the route piece nearest the ego on (the
  ordering before `route_order` existed; with whole-edge routes it runs on into the ego's neighbour lanes, behind
  it).

The lane sequence depends on the starting lane only, so it is computed once per starting lane and scenario.
"""

from __future__ import annotations

import numpy as np

from gendrive.data.roadmap import Lanes
from gendrive.data.route import extend_route
from gendrive.data.route_lanes import route_lane_sequence, starting_lanes
from gendrive.features.map_pieces import MapPieces
from gendrive.features.spec import FeatureConfig
from gendrive.geometry.polylines import project_points


def route_pieces(pieces: MapPieces, route_lanes: np.ndarray) -> np.ndarray:
    """All pieces of the given lanes, lane by lane in the given order, each lane's pieces from its start.

    Args:
        pieces: the scenario's map pieces.
        route_lanes: (L_r,) int64 lane indices in driving order.

    Returns:
        (K,) int64 piece indices.
    """
    route_lanes = np.asarray(route_lanes, dtype=np.int64)
    start = pieces.lane_piece_start[route_lanes]
    count = pieces.lane_piece_start[route_lanes + 1] - start
    rank = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    return np.repeat(start, count) + rank


def route_ahead(pieces: MapPieces, route: np.ndarray, xy: np.ndarray, count: int) -> np.ndarray:
    """The first `count` route pieces from the one nearest to the ego onwards (pieces behind it are dropped).

    Args:
        pieces: the scenario's map pieces.
        route: (K,) route piece indices in driving order (`route_pieces`).
        xy: (2,) ego position, global frame [m].
        count: R.

    Returns:
        (<= count,) int64 piece indices.
    """
    if len(route) == 0:
        return route
    d2 = np.min(np.sum((pieces.pieces.points[route] - xy) ** 2, axis=-1), axis=1)
    first = int(np.argmin(d2))
    return route[first : first + count]


class RouteSelector:
    """Picks the route pieces of each sample of one scenario (see the module docstring).

    Args:
        pieces: the scenario's map pieces.
        lanes: the scenario's lanes.
        route: (L_r,) route lane indices (`Route.lane_indices`).
        config: R (`num_route_polylines`), `polyline_length` and `route_order`.
    """

    def __init__(self, pieces: MapPieces, lanes: Lanes, route: np.ndarray, config: FeatureConfig) -> None:
        self.pieces, self.lanes = pieces, lanes
        self.route = np.asarray(route, dtype=np.int64)
        self.count, self.order = config.num_route_polylines, config.route_order
        # lanes shorter than a piece still give a piece each, so R pieces never need more than R piece lengths
        self.extend = config.num_route_polylines * config.polyline_length
        self.lane_order = route_pieces(pieces, self.route)
        self._driven: dict[int, np.ndarray] = {}

    def driven_pieces(self, start: int) -> np.ndarray:
        """(K,) int64 pieces of the lanes driven from route lane `start`, its own first (cached per lane)."""
        if start not in self._driven:
            sequence = route_lane_sequence(self.lanes, self.route, start)
            sequence += extend_route(self.lanes, sequence[-1], self.extend, set(sequence))
            self._driven[start] = route_pieces(self.pieces, np.asarray(sequence))
        return self._driven[start]

    def starting_lanes(self, poses: np.ndarray) -> np.ndarray:
        """The route lane each sample starts from (`gendrive.data.route_lanes.starting_lanes`), searched in one
        batch.

        Args:
            poses: (S, 3) the ego's global x, y [m] and heading [rad] at each sample (the samples' `frame`).

        Returns:
            (S,) int64 lane indices; -1 where the `lanes` order applies (chosen, no route, or no route lane
            matching the ego).
        """
        if self.order != "driven" or len(self.route) == 0 or len(poses) == 0:
            return np.full(len(poses), -1, dtype=np.int64)
        start = starting_lanes(self.lanes, self.route, poses[:, :2], poses[:, 2])
        return np.where(np.isin(start, self.route), start, -1)

    def select(self, poses: np.ndarray) -> list[np.ndarray]:
        """The R route pieces of each sample.

        Args:
            poses: (S, 3) the ego's global x, y [m] and heading [rad] at each sample (the samples' `frame`).

        Returns:
            S arrays of (<= R,) int64 piece indices in driving order.
        """
        starts = self.starting_lanes(poses)
        out = [np.zeros(0, np.int64)] * len(poses)
        for row in np.flatnonzero(starts < 0).tolist():
            out[row] = route_ahead(self.pieces, self.lane_order, poses[row, :2], self.count)
        for lane in np.unique(starts[starts >= 0]).tolist():
            # the starting lane's piece under the ego: the one whose arc-length span holds the ego's projection
            # (past the lane's end, the next lane's first piece, if any)
            rows = np.flatnonzero(starts == lane)
            arc = project_points(poses[rows, :2], self.lanes.centerlines[lane]).arc_length
            own = slice(self.pieces.lane_piece_start[lane], self.pieces.lane_piece_start[lane + 1])
            driven = self.driven_pieces(lane)
            first = np.minimum(np.searchsorted(self.pieces.pieces.arc_end[own], arc, side="right"), len(driven) - 1)
            for row, k in zip(rows.tolist(), first.tolist(), strict=True):
                out[row] = driven[k : k + self.count]
        return out

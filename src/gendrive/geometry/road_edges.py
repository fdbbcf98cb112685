"""Signed distance of points to oriented road-edge polylines: negative on the road, positive off it.

The definition is the Waymo Open Dataset sim-agents metric's (waymo-open-dataset, Apache-2.0,
`src/waymo_open_dataset/wdl_limited/sim_agents_metrics/map_metric_features.py`,
`_compute_signed_distance_to_polylines`; restated here, not copied):

* road edges are oriented with the road on their port (left) side, so a point on the starboard side of its nearest
  segment is off the road: the sign is that of cross(point - start, end - start), positive to the right;
* the distance is the planar distance to the nearest segment of any edge;
* where the point projects before a segment's start (after its end), the sign also looks at the previous (next)
  segment of the same polyline: at a locally convex vertex (cross(d_prev, d) > 0, a left turn) the point is off
  the road if it is to the right of either segment (the larger sign), at a concave one only if it is to the right
  of both (the smaller). This keeps the sign consistent whichever of the two segments meeting at a vertex is
  reported as the nearest;
* a polyline whose ends lie within 1 m of each other (`CYCLIC_TOLERANCE`, the reference's
  `_CYCLIC_MAP_FEATURE_TOLERANCE_M2` = 1 m^2) is a closed ring: its first segment follows its last.

The reference picks the nearest segment by a 3D distance with the height stretched, to skip edges of other levels
(overpasses); gendrive maps are planar, so the nearest segment is the planar one.

Instead of the reference's dense points x segments matrix, the nearest segment is found in two stages: the
segments are sampled every `SAMPLE_SPACING` m into a k-d tree; each query point takes the segments of its
`CANDIDATES` nearest samples and the closest of them, at distance r. A segment nearer than r has a sample within
r + SAMPLE_SPACING / 2, so when the farthest of the candidate samples lies beyond that the answer is exact, and it
is never more than SAMPLE_SPACING / 2 too far. Within `EXACT_WITHIN` m of an edge, where the road's boundary and
the metrics' 0.3 m threshold are decided, the points not proven exact that way are answered by an R-tree of the
segments (shapely's `STRtree.query_nearest`, about 8 times slower per point). Farther out the sign is that of a
segment at most SAMPLE_SPACING / 2 farther than the nearest, which only differs from the nearest one's between
edges that disagree about the point, at the same distance from both.
"""

from __future__ import annotations

import numpy as np
import shapely
from scipy.spatial import cKDTree

CYCLIC_TOLERANCE = 1.0  # [m] between a polyline's first and last point for it to be a closed ring
_DEGENERATE = 1e-9  # [m^2] squared length below which a segment is dropped
SAMPLE_SPACING = 0.25  # [m] between the samples of a segment in the k-d tree
CANDIDATES = 4  # nearest samples whose segments are tested exactly
EXACT_WITHIN = 2.0  # [m] from an edge, the nearest segment is always the exact one


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


class RoadEdgeSet:
    """S oriented segments of a map's road edges, indexed for nearest-segment queries.

    Attributes:
        start, end, direction: (S, 2) each segment's start, end and end - start [m].
        edge: (S,) the edge (polyline) each segment belongs to.
        prev, next: (S,) the neighbouring segment along the same edge, -1 for none (closed rings wrap around).
        tree: R-tree over the segments (the exact fallback).
        samples: k-d tree over points every `SAMPLE_SPACING` m along the segments; `sample_segment` their segment.

    Args:
        points: (V, 2) vertices of all edges, packed [m].
        offsets: (E + 1,) start of each edge's vertices in `points`.
    """

    def __init__(self, points: np.ndarray, offsets: np.ndarray) -> None:
        points = np.asarray(points, np.float64).reshape(-1, 2)
        offsets = np.asarray(offsets, np.int64)
        owner = np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))
        # a segment joins vertex v and v + 1 of the same edge; zero-length ones are dropped
        first = np.arange(len(points) - 1)
        first = first[owner[:-1] == owner[1:]] if len(points) > 1 else first[:0]
        length2 = np.sum((points[first + 1] - points[first]) ** 2, axis=-1)
        first = first[length2 > _DEGENERATE]
        self.start = points[first]
        self.end = points[first + 1]
        self.direction = self.end - self.start
        seg_owner = owner[first]
        self.edge = seg_owner
        # neighbours along the same edge (-1: none); closed rings wrap around
        same_prev = np.r_[False, seg_owner[1:] == seg_owner[:-1]]
        same_next = np.r_[seg_owner[:-1] == seg_owner[1:], False]
        index = np.arange(len(first))
        self.prev = np.where(same_prev, index - 1, -1)
        self.next = np.where(same_next, index + 1, -1)
        if len(first):
            heads = np.flatnonzero(~same_prev)
            tails = np.flatnonzero(~same_next)  # the tail of the run starting at heads[i] is tails[i]
            closed = np.linalg.norm(self.end[tails] - self.start[heads], axis=-1) < CYCLIC_TOLERANCE
            closed &= tails > heads
            self.prev[heads[closed]] = tails[closed]
            self.next[tails[closed]] = heads[closed]
        self.tree = shapely.STRtree(shapely.linestrings(np.stack([self.start, self.end], axis=1)))
        pieces = np.ceil(np.sqrt(length2[length2 > _DEGENERATE]) / SAMPLE_SPACING).astype(np.int64)
        self.sample_segment = np.repeat(np.arange(len(first)), pieces + 1)
        run_start = np.repeat(np.cumsum(pieces + 1) - (pieces + 1), pieces + 1)
        fraction = (np.arange(len(self.sample_segment)) - run_start) / np.repeat(pieces, pieces + 1)
        seg = self.sample_segment
        self.samples = cKDTree(self.start[seg] + self.direction[seg] * fraction[:, None]) if len(seg) else None

    def __len__(self) -> int:
        return len(self.start)

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """(P,) signed distance [m] of points (P, 2) to the nearest edge: < 0 on the road, > 0 off it.

        +inf for every point when the set holds no segment (nothing says the point is on a road).
        """
        points = np.asarray(points, np.float64).reshape(-1, 2)
        if len(self) == 0:
            return np.full(len(points), np.inf)
        if len(points) == 0:
            return np.zeros(0)
        nearest, t, distance = self._nearest_segment(points)
        to_point = points - self.start[nearest]
        direction = self.direction[nearest]
        side = np.sign(_cross(to_point, direction))  # +1 starboard (off road), -1 port
        sign = np.where(t < 0.0, self._vertex_sign(nearest, self.prev[nearest], points, side, before=True), side)
        sign = np.where(t > 1.0, self._vertex_sign(nearest, self.next[nearest], points, side, before=False), sign)
        return sign * distance

    def _segment_distance(self, points: np.ndarray, seg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Projection parameter t and distance [m] of points (P, 2) (or (P, 1, 2)) to segments seg (P, ...)."""
        to_point = points - self.start[seg]
        direction = self.direction[seg]
        t = np.sum(to_point * direction, axis=-1) / np.sum(direction**2, axis=-1)
        return t, np.linalg.norm(to_point - direction * np.clip(t, 0.0, 1.0)[..., None], axis=-1)

    def _nearest_segment(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P,) nearest segment of each point, its projection parameter t and the distance [m] (module docstring)."""
        k = min(CANDIDATES, self.samples.n)
        sample_distance, sample = self.samples.query(points, k=k)
        sample_distance, sample = sample_distance.reshape(len(points), k), sample.reshape(len(points), k)
        candidates = self.sample_segment[sample]  # (P, k)
        t, distance = self._segment_distance(points[:, None], candidates)
        best = np.argmin(distance, axis=-1)
        rows = np.arange(len(points))
        nearest, t, distance = candidates[rows, best], t[rows, best], distance[rows, best]
        unsure = (sample_distance[:, -1] < distance + SAMPLE_SPACING / 2) & (k < self.samples.n)
        unsure = np.flatnonzero(unsure & (distance < EXACT_WITHIN))
        if len(unsure):
            _, seg = self.tree.query_nearest(shapely.points(points[unsure]), all_matches=False)
            nearest[unsure] = seg
            t[unsure], distance[unsure] = self._segment_distance(points[unsure], seg)
        return nearest, t, distance

    def _vertex_sign(
        self, seg: np.ndarray, other: np.ndarray, points: np.ndarray, side: np.ndarray, before: bool
    ) -> np.ndarray:
        """Sign at the vertex shared with the previous (`before`) or next segment `other` (-1: none: `side`)."""
        has = other >= 0
        other = np.where(has, other, seg)
        other_side = np.sign(_cross(points - self.start[other], self.direction[other]))
        first, second = (other, seg) if before else (seg, other)
        convex = _cross(self.direction[first], self.direction[second]) > 0.0
        joined = np.where(convex, np.maximum(side, other_side), np.minimum(side, other_side))
        return np.where(has, joined, side)

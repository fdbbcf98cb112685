"""`AgentPaths`: the logged paths of agents on a uniform arc-length grid, for agents that follow their log at a
speed of their own (reactive IDM agents, `gendrive.sim.agents.idm_agents`).

A path is the agent's logged box-centre positions from the step it enters the simulation to its last valid step,
resampled every `spacing` metres of arc length (vertex k lies at arc length k * spacing along the logged polyline),
then continued straight along the last logged heading, so that an agent going faster than its log never runs out of
path. Headings are the logged ones interpolated over arc length, not the polyline's tangent: an agent standing still
keeps its logged heading however its positions jitter.

The uniform grid makes every per-step query a gather with fixed-width windows, vectorised over agents and pairs;
bounding boxes of windows come from sparse tables of running minima and maxima (two look-ups per window).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from gendrive.data.scenario import AgentTracks
from gendrive.geometry.angles import unwrap_angle, wrap_angle

#: consecutive logged positions closer than this are one point of the path [m]
_SAME_POINT = 1e-6


@dataclass(frozen=True, eq=False)
class AgentPaths:
    """P paths of V vertices each.

    Attributes:
        x, y: (P, V) vertices [m]; vertex k at arc length k * `spacing`.
        heading: (P, V) the logged heading at each vertex, unwrapped along the path [rad].
        length: (P,) arc length of the logged part [m] (beyond it the path goes straight on).
        spacing: arc length between vertices [m].
    """

    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    length: np.ndarray
    spacing: float

    @cached_property
    def num_vertices(self) -> int:
        return self.x.shape[1]

    def _bracket(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u = s / self.spacing
        k = np.minimum(np.maximum(np.floor(u).astype(np.int64), 0), self.num_vertices - 2)
        return k, np.minimum(np.maximum(u - k, 0.0), 1.0)

    def pose(self, rows: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Box centre and heading at arc lengths `s` (n,) on paths `rows` (n,), linearly between vertices.

        Returns:
            x, y [m] and heading [rad] (wrapped), each (n,).
        """
        k, f = self._bracket(np.asarray(s, np.float64))
        out = [
            values[rows, k] + f * (values[rows, k + 1] - values[rows, k]) for values in (self.x, self.y, self.heading)
        ]
        return out[0], out[1], wrap_angle(out[2])

    def vertex_values(self, values: np.ndarray, rows: np.ndarray, s: np.ndarray) -> np.ndarray:
        """`values` (P, V) read at the vertex nearest to arc length `s` (n,) on paths `rows` (n,)."""
        k = np.minimum(np.maximum(np.rint(np.asarray(s) / self.spacing).astype(np.int64), 0), self.num_vertices - 1)
        return values[rows, k]

    def _first(self, start: np.ndarray) -> np.ndarray:
        return np.minimum(np.maximum(np.floor(start / self.spacing).astype(np.int64), 0), self.num_vertices - 2)

    @cached_property
    def _tables(self) -> np.ndarray:
        """(L, 4, P, V) sparse tables: level l holds min x, max x, min y, max y over vertices k .. k + 2^l - 1."""
        levels = [np.stack([self.x, -self.x, self.y, -self.y])]
        width = 1
        while 2 * width <= self.num_vertices:
            prev = levels[-1]
            shifted = np.concatenate([prev[..., width:], prev[..., -1:].repeat(width, axis=-1)], axis=-1)
            levels.append(np.minimum(prev, shifted))
            width *= 2
        return np.stack(levels)

    def window_bounds(self, start: np.ndarray, size: int) -> np.ndarray:
        """(4, P) min x, max x, min y, max y [m] of each path's `size` segments from arc length `start` (P,) on."""
        first = self._first(start)
        count = min(size + 1, self.num_vertices)
        level = int(np.log2(count))
        last = np.minimum(first + count - 1, self.num_vertices - 1)
        table = self._tables[level]  # (4, P, V)
        rows = np.arange(len(first))
        bounds = np.minimum(table[:, rows, first], table[:, rows, np.maximum(last - (1 << level) + 1, 0)])
        bounds[1::2] *= -1.0
        return bounds

    @cached_property
    def _z(self) -> np.ndarray:
        """(P, V) vertices as complex numbers x + iy (one numpy call per 2-D operation)."""
        return self.x + 1j * self.y

    def project(
        self, rows: np.ndarray, start: np.ndarray, size: int, points: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Project points (n, 2) on paths `rows` (n,), searching their `size` segments from arc length `start` (n,)
        on: the nearest vertex there, then the nearer of the two segments at it.

        Returns:
            s: (n,) arc length of the foot point [m]; lateral: (n,) signed offset, positive to the left [m];
            heading: (n,) direction of the segment [rad].
        """
        first = self._first(start)
        idx = np.minimum(first[:, None] + np.arange(size + 1), self.num_vertices - 1)  # (n, W + 1)
        z = points[:, 0] + 1j * points[:, 1]
        nearest = first + np.argmin(np.abs(z[:, None] - self._z[rows[:, None], idx]), axis=1)
        # the segments before and after the nearest vertex, as (2, n)
        a = np.minimum(np.stack([np.maximum(nearest - 1, 0), nearest]), self.num_vertices - 2)
        z0 = self._z[rows, a]
        u = self._z[rows, a + 1] - z0
        rel = (z - z0) * np.conj(u)  # along * |u| + i lateral * |u|
        u_len = np.maximum(np.abs(u), 1e-12)
        t = np.minimum(np.maximum(rel.real / u_len**2, 0.0), 1.0)
        pick = np.argmin(np.abs(z - z0 - t * u), axis=0), np.arange(len(z))  # the nearer segment
        return (a[pick] + t[pick]) * self.spacing, (rel.imag / u_len)[pick], np.angle(u[pick])

    def nearest_logged_vertex(self, points: np.ndarray, max_distance: float) -> tuple[np.ndarray, np.ndarray]:
        """Distance from points (R, 2) to the nearest vertex of each path's logged part, and its arc length, for
        distances up to `max_distance` (KD-trees over both sets).

        Returns:
            distance [m] (inf beyond `max_distance`) and arc length [m] (NaN there), each (P, R).
        """
        num_p, num_r = len(self.length), len(points)
        dist, arc = np.full((num_p, num_r), np.inf), np.full((num_p, num_r), np.nan)
        path, vertex = np.nonzero(np.arange(self.num_vertices) * self.spacing <= self.length[:, None] + self.spacing)
        if num_p == 0 or num_r == 0:
            return dist, arc
        vertices = np.stack([self.x[path, vertex], self.y[path, vertex]], axis=-1)
        pairs = cKDTree(points).sparse_distance_matrix(cKDTree(vertices), max_distance, output_type="ndarray")
        if len(pairs) == 0:
            return dist, arc
        key = path[pairs["j"]] * num_r + pairs["i"]
        order = np.lexsort((pairs["v"], key))
        _, first = np.unique(key[order], return_index=True)
        best = order[first]  # per (path, point) the nearest vertex
        rows, cols = path[pairs["j"][best]], pairs["i"][best]
        dist[rows, cols] = pairs["v"][best]
        arc[rows, cols] = vertex[pairs["j"][best]] * self.spacing
        return dist, arc

    def flat_vertices(self) -> np.ndarray:
        """(P * V, 2) every vertex, path after path."""
        return np.stack([self.x.reshape(-1), self.y.reshape(-1)], axis=-1)


def logged_paths(
    tracks: AgentTracks, rows: np.ndarray, entry: np.ndarray, extension: float, spacing: float = 1.0
) -> AgentPaths:
    """The paths of agents `rows` (P,) from their entry steps `entry` (P,) on (module docstring).

    Args:
        tracks: the recording.
        rows: agent indices.
        entry: the step each agent enters at (valid there).
        extension: straight continuation beyond the longest logged part [m] (every path gets at least this).
        spacing: vertex spacing [m].
    """
    num_p = len(rows)
    pieces = []
    for row, first in zip(rows, entry, strict=True):  # once per scenario, not per step
        steps = first + np.flatnonzero(tracks.valid[row, first:])
        xy = np.stack([tracks.x[row, steps], tracks.y[row, steps]], axis=-1)
        step_len = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        keep = np.concatenate([[True], step_len > _SAME_POINT])
        s = np.concatenate([[0.0], np.cumsum(step_len)])[keep]
        pieces.append((s, xy[keep], unwrap_angle(tracks.heading[row, steps].astype(np.float64))[keep]))
    length = np.array([s[-1] for s, _, _ in pieces]) if num_p else np.zeros(0)
    num_v = int(np.ceil(((length.max() if num_p else 0.0) + extension) / spacing)) + 2
    grid = np.arange(num_v) * spacing
    x, y, heading = (np.empty((num_p, num_v)) for _ in range(3))
    for p, (s, points, h) in enumerate(pieces):
        inside = grid <= s[-1]
        beyond = grid[~inside] - s[-1]
        heading[p, inside] = np.interp(grid[inside], s, h)
        heading[p, ~inside] = h[-1]
        x[p, inside] = np.interp(grid[inside], s, points[:, 0])
        y[p, inside] = np.interp(grid[inside], s, points[:, 1])
        x[p, ~inside] = points[-1, 0] + beyond * np.cos(h[-1])
        y[p, ~inside] = points[-1, 1] + beyond * np.sin(h[-1])
    return AgentPaths(x=x, y=y, heading=heading, length=length, spacing=spacing)

"""The route centreline: the lane sequence the ego follows from where it is, as one evenly resampled `Path`.

Shared by the IDM and PDM-Closed planners, after nuPlan's IDM planner (nuplan-devkit @e9241677,
`nuplan/planning/simulation/planner/idm_planner.py`: centreline = the lanes' baselines joined) and tuplan_garage's
PDM (autonomousvision/tuplan_garage @b51d5d04, `abstract_pdm_planner.py::_get_discrete_centerline`):

1. the starting lane is the lane best matching the ego's rear axle, a route lane being preferred
   (`gendrive.data.route_lanes.starting_lane`);
2. the lanes from there along successors that stay on the route's lanes up to the lane latest in the route
   (`gendrive.data.route_lanes.route_lane_sequence`: a driving sequence or every lane of the route's roadblocks
   both work);
3. the path goes on along successors, the straightest at each fork (`gendrive.data.route.extend_route`), until it
   reaches `ahead` metres past the ego; with no lane at all it is the straight line along the ego's heading;
4. the lanes' centrelines are joined, cut `behind` metres before the ego and resampled every `spacing` metres.

Like both references, the path never changes lanes sideways.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gendrive.control.state import EgoState
from gendrive.data.roadmap import Lanes
from gendrive.data.route import extend_route
from gendrive.data.route_lanes import route_lane_sequence, starting_lane
from gendrive.data.scenario import Scenario
from gendrive.geometry.angles import wrap_angle
from gendrive.geometry.polylines import cumulative_length, project_points
from gendrive.planning.path import Path


def _joined(lanes: Lanes, sequence: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """The centrelines of `sequence` joined (repeated junction points dropped), with each vertex's lane."""
    parts = [np.asarray(lanes.centerlines[lane], dtype=np.float64) for lane in sequence]
    xy = np.concatenate(parts)
    owner = np.repeat(np.asarray(sequence, dtype=np.int64), [len(p) for p in parts])
    keep = np.concatenate([[True], np.linalg.norm(np.diff(xy, axis=0), axis=1) > 1e-6])
    return xy[keep], owner[keep]


def _resampled(xy: np.ndarray, owner: np.ndarray, start: float, stop: float, spacing: float):
    """Vertices every `spacing` metres between arc lengths start and stop of the polyline, with their lanes."""
    s = cumulative_length(xy)
    grid = np.arange(max(start, 0.0), min(stop, s[-1]) + 1e-9, spacing)
    if len(grid) < 2:
        grid = np.array([0.0, s[-1]])
    seg = np.clip(np.searchsorted(s, grid, side="right") - 1, 0, len(s) - 2)
    out = np.stack([np.interp(grid, s, xy[:, 0]), np.interp(grid, s, xy[:, 1])], axis=-1)
    # a vertex belongs to the lane of the segment it lies on; a segment joining two lanes belongs to the next one
    lane = np.where(grid - s[seg] > 1e-9, owner[seg + 1], owner[seg])
    return out, lane


def straight_path(x: float, y: float, heading: float, behind: float, ahead: float, spacing: float) -> Path:
    """The straight line along `heading` through (x, y), from `behind` metres back to `ahead` metres on."""
    t = np.arange(-behind, ahead + 1e-9, spacing)
    xy = np.stack([x + t * np.cos(heading), y + t * np.sin(heading)], axis=-1)
    return Path(xy, np.full(len(t), -1), np.full(len(t), np.nan))


def route_centerline(
    scenario: Scenario,
    x: float,
    y: float,
    heading: float,
    ahead: float = 200.0,
    behind: float = 20.0,
    spacing: float = 0.5,
) -> Path:
    """The centreline the ego at rear-axle pose (x, y, heading) follows (see the module docstring).

    Args:
        scenario: the scene (its map and route).
        x, y: rear-axle position [m].
        heading: [rad].
        ahead: length wanted beyond the ego [m] (shorter where the map ends).
        behind: length kept behind the ego [m].
        spacing: vertex spacing [m].
    """
    lanes = scenario.map.lanes
    start = starting_lane(lanes, scenario.route.lane_indices, x, y, heading) if len(lanes) else None
    if start is None:
        return straight_path(x, y, heading, behind, ahead, spacing)
    sequence = route_lane_sequence(lanes, scenario.route.lane_indices, start)
    xy, owner = _joined(lanes, sequence)
    s_ego = float(project_points(np.array([x, y]), xy).arc_length)
    missing = s_ego + ahead - cumulative_length(xy)[-1]
    if missing > 0:
        more = extend_route(lanes, sequence[-1], missing, set(sequence))
        if more:
            xy, owner = _joined(lanes, sequence + more)
    vertices, lane = _resampled(xy, owner, s_ego - behind, s_ego + ahead, spacing)
    return Path(vertices, lane, lanes.speed_limit[lane].astype(np.float64))


@dataclass(frozen=True)
class CenterlineConfig:
    """When and how the route centreline is (re)built.

    Attributes:
        ahead: length wanted ahead of the ego [m].
        behind: length kept behind it [m].
        spacing: vertex spacing [m].
        min_ahead: rebuild when less than this is left ahead and the map could give more [m].
        max_offset: rebuild when the ego's rear axle is farther than this from the path [m].
    """

    ahead: float = 250.0
    behind: float = 20.0
    spacing: float = 0.5
    min_ahead: float = 120.0
    max_offset: float = 3.0


class CenterlineTracker:
    """Keeps one centreline per scenario and rebuilds it when the ego leaves it or nears its end."""

    def __init__(self, config: CenterlineConfig) -> None:
        self.config = config
        self.path: Path | None = None
        self._scenario_id: str | None = None
        self._complete = False  # the map gave less than `ahead`: rebuilding cannot lengthen it

    def reset(self) -> None:
        self.path, self._scenario_id = None, None

    def update(self, scenario: Scenario, ego: EgoState) -> Path:
        """The centreline for the ego's rear axle now."""
        cfg = self.config
        x, y, heading = float(ego.x), float(ego.y), float(ego.heading)
        if self.path is not None and self._scenario_id == scenario.scenario_id:
            s, d = self.path.project(np.array([x, y]))
            left = self.path.length - float(s)
            aligned = abs(wrap_angle(float(self.path.heading_at(s)) - heading)) < np.pi / 3
            if abs(float(d)) <= cfg.max_offset and aligned and (left >= cfg.min_ahead or self._complete):
                return self.path
        self.path = route_centerline(scenario, x, y, heading, cfg.ahead, cfg.behind, cfg.spacing)
        s, _ = self.path.project(np.array([x, y]))
        self._complete = self.path.length - float(s) < cfg.ahead - 1.0
        self._scenario_id = scenario.scenario_id
        return self.path

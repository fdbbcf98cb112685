"""What an IDM driver along a path must keep behind: forecast agents in its corridor, red lights, the path's end.

nuPlan's IDM planner and PDM-Closed look for objects intersecting the ego's corridor (the path ahead buffered by
half the ego's width, nuplan-devkit @e9241677 `abstract_idm_planner.py::_get_expanded_ego_path`, tuplan_garage
@b51d5d04 `pdm_generator.py::_get_driving_corridor`); the nearest one ahead is the IDM leader, red lights on the
route are leaders standing still and, with nothing ahead, the end of the path is one (`_get_free_road_leading_idm_
state`). Here an agent's box is placed on the path through its centre's projection: along the path it spans
s +- (l/2 |cos r| + w/2 |sin r|) and across it d +- (l/2 |sin r| + w/2 |cos r|), r being its heading relative to the
path (exact on straight stretches). It blocks a path of lateral offset o when that span reaches within half the
ego's width of o; its speed along the path is its velocity projected on the path's heading (the devkit projects on
the ego's heading).

Red lights: a lane on the path whose signal is red now stops the ego at the signal's stop point (its projection),
or where the lane starts on the path when the source gives no stop point; a light the ego's front has passed is
ignored (PDM-Closed ignores red lanes the ego is already on).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gendrive.data.roadmap import SignalState, TrafficLights
from gendrive.planning.forecast import AgentForecast
from gendrive.planning.path import Path

#: a stop point farther than this from the path does not belong to it [m]
STOP_POINT_MAX_OFFSET = 3.0


@dataclass(frozen=True, eq=False)
class PathObstacles:
    """L obstacles (agents, then red lights) on P paths over K + 1 steps, in each path's arc length.

    Attributes:
        near: (P, L, K + 1) arc length of the obstacle's nearest extent along the path [m].
        center: (P, L, K + 1) arc length of its centre [m] (an obstacle is ahead when this exceeds the ego's).
        speed: (P, L, K + 1) speed along the path [m/s].
        blocking: (P, L, K + 1) bool, the obstacle is in the path's corridor.
        end: (P,) arc length of each path's end [m].
    """

    near: np.ndarray
    center: np.ndarray
    speed: np.ndarray
    blocking: np.ndarray
    end: np.ndarray


def box_extent_on_path(
    length: np.ndarray, width: np.ndarray, relative_heading: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Half extents of boxes along and across a path through their centres (module docstring; exact on straight
    stretches): l/2 |cos r| + w/2 |sin r| and l/2 |sin r| + w/2 |cos r|.

    Args:
        length, width: box sizes [m]; relative_heading: r, box heading minus path heading [rad]; broadcastable.

    Returns:
        (along_half, across_half) [m].
    """
    cos, sin = np.abs(np.cos(relative_heading)), np.abs(np.sin(relative_heading))
    half_l, half_w = length / 2, width / 2
    return half_l * cos + half_w * sin, half_l * sin + half_w * cos


def red_light_stops(base: Path, lights: TrafficLights, step: int, passed: float) -> np.ndarray:
    """(R,) arc lengths on `base` where the ego must stop for lanes of the path that are red at `step`.

    Args:
        base: the path.
        lights: the scene's signals.
        step: the current step.
        passed: arc length of the ego's front bumper: stops behind it are ignored [m].
    """
    if len(lights) == 0:
        return np.zeros(0)
    red = lights.state[:, step] == SignalState.RED
    on_path = np.isin(lights.lane_index, base.lane)
    rows = np.flatnonzero(red & on_path)
    if len(rows) == 0:
        return np.zeros(0)
    first_vertex = np.array([np.argmax(base.lane == lights.lane_index[r]) for r in rows])
    stops = base.s[first_vertex]
    given = np.all(np.isfinite(lights.stop_point[rows]), axis=1)
    if given.any():
        s, d = base.project(lights.stop_point[rows[given]])
        stops[given] = np.where(np.abs(d) <= STOP_POINT_MAX_OFFSET, s, stops[given])
    return stops[stops >= passed]


def path_obstacles(
    base: Path,
    paths: list[Path],
    forecast: AgentForecast,
    red_stops: np.ndarray,
    corridor_start: np.ndarray,
    corridor_length: float,
    ego_width: float,
) -> PathObstacles:
    """The obstacles of P paths shifted from `base` (see the module docstring).

    Args:
        base: the centreline the paths were shifted from (`Path.shifted`); agents are projected on it.
        paths: P paths (shifted copies of `base`, or `base` itself).
        forecast: agents over K + 1 steps.
        red_stops: (R,) arc lengths on `base` of red-light stops.
        corridor_start: (P,) arc length of the ego on each path when the corridor is built [m].
        corridor_length: corridor length ahead of it [m].
        ego_width: [m].
    """
    num_p, num_k = len(paths), forecast.num_steps
    s_base, d = base.project(np.stack([forecast.x, forecast.y], axis=-1))  # (A, K + 1)
    path_heading = base.heading_at(s_base)
    rel = forecast.heading[:, None] - path_heading
    along_half, across_half = box_extent_on_path(forecast.length[:, None], forecast.width[:, None], rel)
    speed = forecast.vx[:, None] * np.cos(path_heading) + forecast.vy[:, None] * np.sin(path_heading)
    offsets = np.array([p.offset - base.offset for p in paths])[:, None, None]
    # arc lengths on each shifted path through the shared vertices
    center = np.stack([np.interp(s_base, base.s, p.s) for p in paths])  # (P, A, K + 1)
    near = np.stack([np.interp(s_base - along_half, base.s, p.s) for p in paths])
    far = np.stack([np.interp(s_base + along_half, base.s, p.s) for p in paths])
    start = corridor_start[:, None, None]
    blocking = (np.abs(d[None] - offsets) <= across_half[None] + ego_width / 2) & (far >= start)
    blocking &= near <= start + corridor_length
    if len(red_stops):
        stops = np.stack([np.interp(red_stops, base.s, p.s) for p in paths])[..., None]  # (P, R, 1)
        stops = np.broadcast_to(stops, (num_p, len(red_stops), num_k))
        near = np.concatenate([near, stops], axis=1)
        center = np.concatenate([center, stops], axis=1)
        speed = np.concatenate([np.broadcast_to(speed, (num_p, *speed.shape)), np.zeros(stops.shape)], axis=1)
        blocking = np.concatenate([blocking, np.ones(stops.shape, dtype=bool)], axis=1)
    else:
        speed = np.broadcast_to(speed, (num_p, *speed.shape))
    return PathObstacles(
        near=np.ascontiguousarray(near),
        center=np.ascontiguousarray(center),
        speed=np.ascontiguousarray(speed),
        blocking=np.ascontiguousarray(blocking),
        end=np.array([p.length for p in paths]),
    )

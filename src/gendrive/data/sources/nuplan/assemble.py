"""A nuPlan-family log (all its frames, at the source rate) -> 10 Hz `Scenario` windows around chosen frames.

Both nuPlan readers (`.db` logs at 20 Hz, OpenScene / NAVSIM pickles at 2 Hz) first turn a log into a `LogTracks`
(global frame, box centres) and then cut windows out of it with `build_scenario`:

- the window has `history_s` seconds before the current frame and `future_s` after it, on gendrive's 10 Hz grid
  centred on the current frame's timestamp; ego and agents are resampled onto it with `gendrive.data.resample`
  (linear in time, headings on the unwrapped angle; a step is valid only when both neighbouring source samples are
  valid and at most `max_gap_s` apart). From 2 Hz sources every step between two frames, the future included, is
  therefore an interpolation;
- the ego is agent 0, id `ego`; agents are the tracks seen in the window;
- the map is the city map cropped to the box around the ego's positions in the window, grown by `map_margin_m`;
- traffic lights are kept for the lane connectors of the cropped map that have a status in the window, each grid
  step taking the status of the nearest source frame (UNKNOWN when none is within `max_gap_s`);
- the route is the lanes and connectors of the scene's route roadblocks (`CityMap.route_lanes`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gendrive.data.errors import ReadError, ScenarioError
from gendrive.data.resample import resample_tracks
from gendrive.data.roadmap import RoadMap, Route, RouteSource, SignalState, TrafficLights
from gendrive.data.scenario import AgentTracks, AgentType, Scenario
from gendrive.data.sources.nuplan.map import CityMap
from gendrive.data.sources.nuplan.schema import PACIFICA_HEIGHT, PACIFICA_LENGTH, PACIFICA_WIDTH, REAR_AXLE_TO_CENTER

DT = 0.1  # [s] gendrive's step
EGO_ID = "ego"


@dataclass(frozen=True, eq=False)
class LogTracks:
    """One log's ego and boxes at the source rate, in the global (map) frame, positions at box centres.

    Attributes:
        times: (F,) float64 frame timestamps [s], increasing.
        tokens: (F,) str frame tokens (nuPlan lidar_pc tokens, hex).
        ego: dict x, y, heading, vx, vy -> (F,) float64 (centre, global frame [m], [rad], [m/s]); ego_valid (F,).
        box_frame, box_track: (B,) int64 frame and track index of every box, sorted by frame.
        box: dict x, y, heading, vx, vy, length, width, height -> (B,) float64.
        track_ids: (N,) str; track_types: (N,) int8 `AgentType`; track_size: (N, 3) length, width, height [m]
            from the source's track table, NaN where it gives none.
        light_frame, light_connector, light_state: (L,) int64 frame, int64 lane-connector fid, int8 `SignalState`.
        dropped_boxes: number of boxes dropped for non-finite values.
    """

    times: np.ndarray
    tokens: np.ndarray
    ego: dict[str, np.ndarray]
    ego_valid: np.ndarray
    box_frame: np.ndarray
    box_track: np.ndarray
    box: dict[str, np.ndarray]
    track_ids: np.ndarray
    track_types: np.ndarray
    track_size: np.ndarray
    light_frame: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    light_connector: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    light_state: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))
    dropped_boxes: int = 0


@dataclass(frozen=True)
class Window:
    """How much of the log a scenario spans and how it is resampled.

    Attributes:
        history_s: seconds before the current frame [s].
        future_s: seconds after it [s].
        max_gap_s: the largest gap between source samples interpolated across [s].
        map_margin_m: margin around the ego's positions that the map crop keeps [m].
    """

    history_s: float
    future_s: float
    max_gap_s: float
    map_margin_m: float

    def __post_init__(self) -> None:
        for name in ("history_s", "future_s", "max_gap_s", "map_margin_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a non-negative number, got {value}")

    @property
    def history_steps(self) -> int:
        return round(self.history_s / DT)

    @property
    def future_steps(self) -> int:
        return round(self.future_s / DT)

    def fits(self, times: np.ndarray, frame: np.ndarray) -> np.ndarray:
        """(K,) bool: the whole window around each frame lies within the log's time span."""
        t = times[frame]
        return (t - self.history_s >= times[0] - 1e-6) & (t + self.future_s <= times[-1] + 1e-6)


class WindowedLogConfig:
    """Shared behaviour of the nuPlan and OpenScene reader configs (frozen dataclasses with `maps_root`,
    `history_s`, `future_s`, `max_gap_s` and `map_margin_m` fields): `maps_root` stored as a string so the
    config stays JSON-serialisable, and the window fields validated on construction."""

    maps_root: str | None
    history_s: float
    future_s: float
    max_gap_s: float
    map_margin_m: float

    def __post_init__(self) -> None:
        if self.maps_root is not None:  # a Path is accepted
            object.__setattr__(self, "maps_root", str(self.maps_root))
        self.window  # noqa: B018  (validates the window fields)

    @property
    def window(self) -> Window:
        return Window(self.history_s, self.future_s, self.max_gap_s, self.map_margin_m)


def ego_from_rear_axle(
    x: np.ndarray, y: np.ndarray, heading: np.ndarray, vx: np.ndarray, vy: np.ndarray, yaw_rate: np.ndarray
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """nuPlan ego states at the rear axle -> box-centre states in the global frame.

    Args:
        x, y: (F,) rear-axle position [m]; heading (F,) [rad].
        vx, vy: (F,) rear-axle velocity in the vehicle frame [m/s] (nuPlan's ego_pose.vx/vy, "local coordinates").
        yaw_rate: (F,) [rad/s], NaN where unknown (then taken as 0).

    Returns:
        (dict x, y, heading, vx, vy -> (F,) centre states, global velocity; (F,) bool valid where all are finite).
        The centre is `REAR_AXLE_TO_CENTER` ahead of the axle; its velocity is v_rear + omega x (d, 0), the
        devkit's `get_velocity_shifted`.
    """
    c, s = np.cos(heading), np.sin(heading)
    lateral = vy + np.nan_to_num(yaw_rate) * REAR_AXLE_TO_CENTER
    ego = {
        "x": x + REAR_AXLE_TO_CENTER * c,
        "y": y + REAR_AXLE_TO_CENTER * s,
        "heading": heading,
        "vx": c * vx - s * lateral,
        "vy": s * vx + c * lateral,
    }
    valid = np.all(np.isfinite(np.stack(list(ego.values()))), axis=0)
    return {k: np.where(valid, v, 0.0) for k, v in ego.items()}, valid


def stride_frames(times: np.ndarray, window: Window, stride_s: float) -> np.ndarray:
    """Current frames every `stride_s` seconds, starting at the first frame whose window fits in the log; each is
    the fitting frame nearest its target time."""
    if stride_s <= 0:
        raise ValueError(f"stride_s must be positive, got {stride_s}")
    fitting = np.flatnonzero(window.fits(times, np.arange(len(times))))
    if len(fitting) == 0:
        return fitting
    targets = np.arange(times[fitting[0]], times[fitting[-1]] + 1e-9, stride_s)
    return np.unique(fitting[nearest(times[fitting], targets)])


def nearest(times: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Index of the time nearest each target (`times` increasing)."""
    right = np.clip(np.searchsorted(times, targets), 0, len(times) - 1)
    left = np.clip(right - 1, 0, len(times) - 1)
    return np.where(np.abs(times[left] - targets) <= np.abs(times[right] - targets), left, right)


@dataclass(frozen=True)
class FrameInfo:
    """What a reader adds to the tracks for the scenario around one frame.

    Attributes:
        scenario_id: unique within the source.
        roadblock_ids: the route's roadblock ids in driving order (may be empty).
        goal: (2,) mission goal [m], NaN when unknown.
        tags: scenario tags.
        metadata: JSON-serialisable extras.
    """

    scenario_id: str
    roadblock_ids: list[str]
    goal: np.ndarray
    tags: tuple[str, ...]
    metadata: dict[str, Any]


def build_scenarios(
    path: Path,
    log: LogTracks,
    frames: np.ndarray,
    window: Window,
    city: CityMap | None,
    source: str,
    map_name: str,
    describe: Callable[[int], FrameInfo],
) -> Iterator[Scenario]:
    """The scenarios around `frames` (see `build_scenario`), the invalid ones reported together at the end.

    Raises:
        ReadError: no frame was given (the log is too short for one window), or some scenarios were invalid
            (raised after the valid ones were yielded, naming each bad frame).
    """
    if len(frames) == 0:
        span, need = log.times[-1] - log.times[0], window.history_s + window.future_s
        raise ReadError(path, f"no scenario fits: the log spans {span:.1f} s, a scenario needs {need:.1f} s")
    failures = []
    for frame in frames:
        info = describe(int(frame))
        try:
            yield build_scenario(log, int(frame), window, city, source, map_name, info)
        except ScenarioError as exc:
            failures.append(f"frame {log.tokens[frame]}: {exc}")
    if failures:
        raise ReadError(path, f"{len(failures)} of {len(frames)} scenarios invalid: " + "; ".join(failures[:5]))


def build_scenario(
    log: LogTracks,
    frame: int,
    window: Window,
    city: CityMap | None,
    source: str,
    map_name: str,
    info: FrameInfo,
) -> Scenario:
    """The scenario around source frame `frame` (see the module docstring).

    Args:
        log: the whole log.
        frame: index of the current frame.
        window: span and resampling.
        city: the city map, None to build a scenario without a map.
        source, map_name: copied to the `Scenario`.
        info: id, route, goal, tags and metadata (resampling facts are added to the metadata).
    """
    t_now = log.times[frame]
    grid = t_now + DT * np.arange(-window.history_steps, window.future_steps + 1)
    lo = int(np.searchsorted(log.times, grid[0] - window.max_gap_s))
    hi = int(np.searchsorted(log.times, grid[-1] + window.max_gap_s, side="right"))
    times = log.times[lo:hi]

    ego, ego_ok = resample_tracks(
        times, {k: v[None, lo:hi] for k, v in log.ego.items()}, log.ego_valid[None, lo:hi], grid, window.max_gap_s
    )
    agents, types, sizes, ids = _window_agents(log, lo, hi, grid, window.max_gap_s)
    tracks = AgentTracks(
        ids=np.concatenate([[EGO_ID], ids]),
        types=np.concatenate([[AgentType.VEHICLE], types]),
        length=np.concatenate([[PACIFICA_LENGTH], sizes[:, 0]]),
        width=np.concatenate([[PACIFICA_WIDTH], sizes[:, 1]]),
        height=np.concatenate([[PACIFICA_HEIGHT], sizes[:, 2]]),
        valid=np.concatenate([ego_ok, agents["valid"]]),
        **{k: np.concatenate([ego[k], agents[k]]) for k in ("x", "y", "heading", "vx", "vy")},
    )
    road_map, lights, route = RoadMap(), TrafficLights.empty(len(grid)), Route.empty()
    if city is not None:
        xy = np.stack([ego["x"][0][ego_ok[0]], ego["y"][0][ego_ok[0]]], axis=-1)
        if len(xy) == 0:  # no valid ego step: the Scenario check below reports it
            xy = np.zeros((1, 2))
        box = np.concatenate([xy.min(axis=0) - window.map_margin_m, xy.max(axis=0) + window.map_margin_m])
        road_map, new_index = city.crop(box)
        lights = _traffic_lights(log, lo, hi, grid, window.max_gap_s, city, new_index, road_map)
        route = Route(
            lane_indices=city.route_lanes(info.roadblock_ids, new_index),
            source=int(RouteSource.MISSION),
            goal=info.goal,
        )
    elif np.all(np.isfinite(info.goal)):
        route = Route(lane_indices=np.zeros(0, np.int64), source=int(RouteSource.MISSION), goal=info.goal)
    return Scenario(
        scenario_id=info.scenario_id,
        source=source,
        agents=tracks,
        ego_index=0,
        current_index=window.history_steps,
        map=road_map,
        traffic_lights=lights,
        route=route,
        dt=DT,
        map_name=map_name,
        tags=info.tags,
        metadata={
            **info.metadata,
            "timestamp_s": float(t_now),
            "source_rate_hz": float(round(1.0 / np.median(np.diff(times)), 3)) if len(times) > 1 else 0.0,
            "dropped_nonfinite_boxes_in_log": int(log.dropped_boxes),
        },
    )


def _window_agents(
    log: LogTracks, lo: int, hi: int, grid: np.ndarray, max_gap_s: float
) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray]:
    """Dense (A, T) resampled tracks of the agents boxed in frames [lo, hi), with types, sizes (A, 3) and ids;
    agents never valid on the grid are left out."""
    b0, b1 = np.searchsorted(log.box_frame, [lo, hi])
    frames = log.box_frame[b0:b1] - lo
    track_of_box = log.box_track[b0:b1]
    uniq, agent = np.unique(track_of_box, return_inverse=True)
    num_agents, num_frames = len(uniq), hi - lo
    dense = {}
    valid = np.zeros((num_agents, num_frames), dtype=bool)
    valid[agent, frames] = True
    for key in ("x", "y", "heading", "vx", "vy"):
        arr = np.zeros((num_agents, num_frames))
        arr[agent, frames] = log.box[key][b0:b1]
        dense[key] = arr
    out, ok = resample_tracks(log.times[lo:hi], dense, valid, grid, max_gap_s)
    # size: the track table's, else the mean of the track's boxes in the window
    sizes = log.track_size[uniq].copy()
    counts = np.maximum(np.bincount(agent, minlength=num_agents), 1)
    for j, key in enumerate(("length", "width", "height")):
        mean = np.bincount(agent, weights=np.nan_to_num(log.box[key][b0:b1]), minlength=num_agents) / counts
        bad = ~(np.isfinite(sizes[:, j]) & (sizes[:, j] > 0))
        sizes[bad, j] = mean[bad]
    seen = ok.any(axis=1)
    out = {k: v[seen] for k, v in out.items()}
    out["valid"] = ok[seen]
    return out, log.track_types[uniq][seen], np.nan_to_num(sizes[seen]).clip(min=0.0), log.track_ids[uniq][seen]


def _traffic_lights(
    log: LogTracks,
    lo: int,
    hi: int,
    grid: np.ndarray,
    max_gap_s: float,
    city: CityMap,
    new_index: np.ndarray,
    road_map: RoadMap,
) -> TrafficLights:
    """Signal states of the cropped map's lane connectors over the grid (nearest source frame)."""
    sel = (log.light_frame >= lo) & (log.light_frame < hi)
    if not sel.any():
        return TrafficLights.empty(len(grid))
    city_lane = city.connector_lanes(log.light_connector[sel])
    lane = np.where(city_lane >= 0, new_index[np.maximum(city_lane, 0)], -1)
    keep = lane >= 0
    frames, lane, state = log.light_frame[sel][keep] - lo, lane[keep], log.light_state[sel][keep]
    lanes, row = np.unique(lane, return_inverse=True)
    dense = np.full((len(lanes), hi - lo), SignalState.UNKNOWN, dtype=np.int8)
    dense[row, frames] = state
    src = nearest(log.times[lo:hi], grid)  # hi > lo: some light is in the window
    close = np.abs(log.times[lo:hi][src] - grid) <= max_gap_s
    states = np.where(close[None], dense[:, src], SignalState.UNKNOWN).astype(np.int8)
    starts = road_map.lanes.centerlines.points[road_map.lanes.centerlines.offsets[lanes]]
    return TrafficLights(lane_index=lanes, state=states, stop_point=starts)

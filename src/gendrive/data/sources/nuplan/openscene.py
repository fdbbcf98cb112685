"""OpenScene / NAVSIM log pickles (nuPlan at 2 Hz, the data the paper trains on) -> 10 Hz scenarios.

A log pickle is a list of frame dicts, one per 2 Hz key frame (every 10th nuPlan lidar_pc), written by OpenScene's
`DriveEngine/process_data/create_openscene_metadata.py` (OpenDriveLab/OpenScene @72860746) and read by NAVSIM's
`navsim/common/dataclasses.py` (autonomousvision/navsim @0a380a90). The keys used here:

- `token`, `timestamp` [us], `log_name`, `scene_token`, `map_location` (the nuPlan location, e.g.
  `us-nv-las-vegas-strip`), `roadblock_ids` (the scene's route, list of str);
- `ego2global_translation` (3,) and `ego2global_rotation` (4,) quaternion w, x, y, z: the nuPlan ego pose (rear
  axle); `ego_dynamic_state` [vx, vy, ax, ay] in the vehicle frame; `can_bus` (18,) whose entry 15 is the yaw rate
  (OpenScene `helpers/canbus.py`), used when present;
- `anns`: `gt_boxes` (N, 7) x, y, z, length, width, height, yaw **in the ego frame** (positions R_ego^T (p - t),
  yaw minus the ego yaw), `gt_names` (N,) nuPlan categories, `gt_velocity_3d` (N, 3) **in the lidar frame**
  (v R_ego^-T R_lidar2ego^-T), `track_tokens` (N,) per-track ids; the reader undoes both transforms, with
  `lidar2ego_rotation` (4,) when the frame has it and identity otherwise;
- `traffic_lights`: list of (lane_connector_id, is_red); not-red is read as GREEN, as NAVSIM's own scenario
  builder does (`navsim/planning/scenario_builder/navsim_scenario.py`).

Frames are resampled from 2 Hz to gendrive's 10 Hz (`assemble`): every 10 Hz step between two key frames, in the
history and in the future alike, is a linear interpolation, so the 10 Hz future of an OpenScene scenario is
interpolated, not recorded. Scenarios are cut every `stride_s` seconds with `history_s` (2 s) before and
`future_s` (5 s) after the current frame, the paper's training segments (§IV-A: 2 s history, 5 s future); a 1 s
stride gives about the paper's 450k segments from OpenScene's training logs. Pickles load through
`gendrive.data.safe_pickle.safe_load` only. The map comes from the same nuPlan GeoPackage reader as the `.db`
logs, found the same way (`locate`); the route is the lanes of the frame's `roadblock_ids`. Tested on fixture
files that follow the published structure only (tests/data/nuplan_fixtures.py): no real OpenScene file is here.
"""

from __future__ import annotations

import pickle
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gendrive.data.errors import ReadError
from gendrive.data.options import replace_fields
from gendrive.data.roadmap import SignalState
from gendrive.data.safe_pickle import first_opcode, safe_load
from gendrive.data.scenario import Scenario
from gendrive.data.sources.assemble import EgoRule
from gendrive.data.sources.base import Source
from gendrive.data.sources.nuplan.assemble import (
    FrameInfo,
    LogTracks,
    WindowedLogConfig,
    build_scenarios,
    ego_from_rear_axle,
    stride_frames,
)
from gendrive.data.sources.nuplan.logs import city_map_for
from gendrive.data.sources.nuplan.schema import CATEGORY_TO_AGENT_TYPE
from gendrive.geometry.angles import quaternion_matrix, quaternion_yaw, unwrap_angle

FRAME_KEYS = (
    "token",
    "timestamp",
    "log_name",
    "scene_token",
    "map_location",
    "roadblock_ids",
    "ego2global_translation",
    "ego2global_rotation",
    "ego_dynamic_state",
    "traffic_lights",
    "anns",
)
ANN_KEYS = ("gt_boxes", "gt_names", "gt_velocity_3d", "track_tokens")
CAN_BUS_YAW_RATE = 15  # index of angular_rate_z in OpenScene's can_bus vector


@dataclass(frozen=True)
class OpenSceneConfig(WindowedLogConfig):
    """How the OpenScene / NAVSIM reader slices logs and finds maps.

    Attributes:
        maps_root: nuPlan maps folder; None looks it up (see `gendrive.data.sources.nuplan.locate`).
        history_s: history before the current frame [s] (the paper: 2).
        future_s: future after the current frame [s] (the paper: 5).
        stride_s: time between the current frames of consecutive scenarios [s].
        map_margin_m: the map crop keeps this much around the ego's positions in the window [m].
        max_gap_s: the largest gap between key frames that is interpolated across [s] (key frames are 0.5 s apart;
            a frame OpenScene dropped leaves a 1 s gap, which is not bridged).
        require_map: when False, a log whose map cannot be found still yields (map-less) scenarios.
    """

    maps_root: str | None = None
    history_s: float = 2.0
    future_s: float = 5.0
    stride_s: float = 1.0
    map_margin_m: float = 100.0
    max_gap_s: float = 0.6
    require_map: bool = True


def looks_like_list_pickle(path: Path) -> bool:
    """True when the file is a pickle whose top-level object is a list (cheap: reads 16 bytes)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(16)
    except OSError:
        return False
    first = first_opcode(head)
    return first is not None and first[0] == "EMPTY_LIST"


def _frames(path: Path) -> list[dict[str, Any]]:
    try:
        frames = safe_load(path)
    except pickle.UnpicklingError as exc:
        raise ReadError(path, f"cannot unpickle ({exc})") from exc
    except (EOFError, ValueError, TypeError, AttributeError, ImportError, IndexError, KeyError) as exc:
        raise ReadError(path, f"truncated or corrupt pickle ({type(exc).__name__}: {exc})") from exc
    if not isinstance(frames, list) or not frames:
        raise ReadError(
            path, f"an OpenScene log pickle is a non-empty list of frame dicts, got {type(frames).__name__}"
        )
    for i, frame in enumerate(frames):
        if not isinstance(frame, dict):
            raise ReadError(path, f"frame {i} is a {type(frame).__name__}, not a dict")
        missing = [k for k in FRAME_KEYS if k not in frame]
        if missing:
            raise ReadError(path, f"frame {i} lacks key(s) {', '.join(missing)}")
        missing = [k for k in ANN_KEYS if k not in frame["anns"]]
        if missing:
            raise ReadError(path, f"frame {i}: anns lacks key(s) {', '.join(missing)}")
    return frames


def _vector(frames: list[dict], key: str, size: int, path: Path) -> np.ndarray:
    try:
        out = np.asarray([np.asarray(f[key], dtype=np.float64).reshape(-1)[:size] for f in frames], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ReadError(path, f"{key}: not numeric vectors of {size} ({exc})") from exc
    if out.shape != (len(frames), size):
        raise ReadError(path, f"{key}: expected {size} values per frame")
    return out


def log_tracks(frames: list[dict], path: Path) -> LogTracks:
    """The frames of one log as `LogTracks` (global frame, box centres).

    Raises:
        ReadError: inconsistent annotations (lengths, shapes), unknown categories, or timestamps out of order.
    """
    stamps = np.asarray([float(f["timestamp"]) for f in frames], dtype=np.float64)
    if np.any(np.diff(stamps) <= 0):
        raise ReadError(path, "frame timestamps are not strictly increasing")
    times = (stamps - stamps[0]) * 1e-6
    t_e2g = _vector(frames, "ego2global_translation", 3, path)
    q_e2g = _vector(frames, "ego2global_rotation", 4, path)
    dyn = _vector(frames, "ego_dynamic_state", 2, path)
    heading = quaternion_yaw(*q_e2g.T)
    if all("can_bus" in f and np.size(f["can_bus"]) > CAN_BUS_YAW_RATE for f in frames):
        yaw_rate = np.asarray([float(np.asarray(f["can_bus"]).reshape(-1)[CAN_BUS_YAW_RATE]) for f in frames])
    else:
        yaw_rate = np.gradient(unwrap_angle(np.nan_to_num(heading)), times) if len(times) > 1 else np.zeros(1)
    ego, ego_valid = ego_from_rear_axle(t_e2g[:, 0], t_e2g[:, 1], heading, dyn[:, 0], dyn[:, 1], yaw_rate)

    boxes, vels, names, tokens, frame_of_box = [], [], [], [], []
    for i, f in enumerate(frames):
        anns = f["anns"]
        b = np.asarray(anns["gt_boxes"], dtype=np.float64).reshape(-1, 7)
        v = np.asarray(anns["gt_velocity_3d"], dtype=np.float64).reshape(-1, 3)
        n, t = list(anns["gt_names"]), list(anns["track_tokens"])
        if not (len(b) == len(v) == len(n) == len(t)):
            raise ReadError(
                path, f"frame {i}: anns have {len(b)} boxes, {len(v)} velocities, {len(n)} names, {len(t)} tracks"
            )
        boxes.append(b)
        vels.append(v)
        names.extend(str(x) for x in n)
        tokens.extend(str(x) for x in t)
        frame_of_box.append(np.full(len(b), i, dtype=np.int64))
    box = np.concatenate(boxes) if boxes else np.zeros((0, 7))
    vel = np.concatenate(vels) if vels else np.zeros((0, 3))
    frame = np.concatenate(frame_of_box) if frame_of_box else np.zeros(0, np.int64)
    unknown = sorted(set(names) - set(CATEGORY_TO_AGENT_TYPE))
    if unknown:
        raise ReadError(path, f"unknown categories {unknown} (known: {sorted(CATEGORY_TO_AGENT_TYPE)})")

    # ego frame -> global: p = R_e2g p_ego + t_e2g; velocity from the lidar frame: v = R_e2g R_l2e v_lidar
    r_e2g = quaternion_matrix(*q_e2g.T)
    q_l2e = np.asarray(
        [np.asarray(f.get("lidar2ego_rotation", (1.0, 0.0, 0.0, 0.0)), dtype=np.float64).reshape(4) for f in frames]
    )
    r_l2e = quaternion_matrix(*q_l2e.T)
    pos = np.einsum("bij,bj->bi", r_e2g[frame], box[:, :3]) + t_e2g[frame]
    vel_global = np.einsum("bij,bj->bi", r_e2g[frame] @ r_l2e[frame], vel)
    values = {
        "x": pos[:, 0],
        "y": pos[:, 1],
        "heading": box[:, 6] + heading[frame],
        "vx": vel_global[:, 0],
        "vy": vel_global[:, 1],
        "length": box[:, 3],
        "width": box[:, 4],
        "height": box[:, 5],
    }
    finite = np.all(np.isfinite(np.stack([values[k] for k in ("x", "y", "heading", "vx", "vy")])), axis=0)
    track_ids, track = np.unique(np.asarray(tokens, dtype=np.str_), return_inverse=True)
    first = np.full(len(track_ids), len(names), dtype=np.int64)
    np.minimum.at(first, track, np.arange(len(names)))
    track_types = np.asarray([CATEGORY_TO_AGENT_TYPE[names[j]] for j in first], dtype=np.int8)

    lights = [(i, int(lc), bool(red)) for i, f in enumerate(frames) for lc, red in f["traffic_lights"]]
    light = np.asarray(lights, dtype=np.int64).reshape(-1, 3)
    return LogTracks(
        times=times,
        tokens=np.asarray([str(f["token"]) for f in frames], dtype=np.str_),
        ego=ego,
        ego_valid=ego_valid,
        box_frame=frame[finite],
        box_track=track[finite],
        box={k: v[finite] for k, v in values.items()},
        track_ids=track_ids,
        track_types=track_types,
        track_size=np.full((len(track_ids), 3), np.nan),
        light_frame=light[:, 0],
        light_connector=light[:, 1],
        light_state=np.where(light[:, 2] == 1, SignalState.RED, SignalState.GREEN).astype(np.int8),
        dropped_boxes=int(np.sum(~finite)),
    )


def read_openscene_log(path: str | Path, config: OpenSceneConfig | None = None) -> Iterator[Scenario]:
    """Yield the scenarios of one OpenScene / NAVSIM log pickle (see the module docstring).

    Raises:
        ReadError: the pickle or its map cannot be read, the log is too short for one scenario, or some scenarios
            were invalid (after the valid ones were yielded).
    """
    config = config or OpenSceneConfig()
    path = Path(path)
    frames = _frames(path)
    tracks = log_tracks(frames, path)
    window = config.window
    location = str(frames[0]["map_location"])
    city = city_map_for(location, path, config.maps_root, config.require_map)
    current = stride_frames(tracks.times, window, config.stride_s)

    def describe(i: int) -> FrameInfo:
        frame = frames[i]
        token = str(frame["token"])
        roadblocks = [str(r) for r in frame["roadblock_ids"]]
        return FrameInfo(
            scenario_id=f"{frame['log_name']}_{token}",
            roadblock_ids=roadblocks,
            goal=np.full(2, np.nan),
            tags=(),
            metadata={
                "source_file": str(path),
                "log_name": str(frame["log_name"]),
                "token": token,
                "scene_token": str(frame["scene_token"]),
                "route_roadblock_ids": roadblocks,
                "ego_rule": EgoRule.LOGGED,
                "map_file": str(city.path) if city is not None else "",
                "interpolated_from_hz": 2.0,
                "reader_config": asdict(config),
            },
        )

    yield from build_scenarios(path, tracks, current, window, city, "openscene", location, describe)


class OpenSceneSource(Source):
    """OpenScene / NAVSIM log pickles (lists of 2 Hz frame dicts), read with `read_openscene_log`."""

    name = "openscene"
    description = "OpenScene / NAVSIM log pickles (nuPlan at 2 Hz, resampled to 10 Hz) with nuPlan .gpkg maps"

    def __init__(self, config: OpenSceneConfig | None = None):
        self.config = config or OpenSceneConfig()

    def with_options(self, **options: Any) -> OpenSceneSource:
        """A copy reading with these fields of `OpenSceneSource.config` replaced."""
        return OpenSceneSource(replace_fields(self.config, options, f"format {self.name!r}"))

    def claims(self, path: Path) -> bool:
        return path.is_file() and path.suffix == ".pkl" and looks_like_list_pickle(path)

    def read(self, path: Path) -> Iterator[Scenario]:
        yield from read_openscene_log(path, self.config)

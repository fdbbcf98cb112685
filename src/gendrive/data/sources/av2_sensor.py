"""The `av2_sensor` source: Argoverse 2 sensor-dataset logs cut into scenarios.

A log is a directory holding `annotations*.feather` (3D cuboids per lidar sweep, ~10 Hz, **in the ego frame**),
`city_SE3_egovehicle.feather` (ego poses in the city frame at the sensors' rate) and `map/log_map_archive_*.json`
(columns: argoverse/av2-api src/av2/datasets/sensor/av2_sensor_dataloader.py and its unit-test data).

Conversion:
- City-frame boxes: centre = R_ego @ t_box + t_ego, heading = yaw of R_ego @ R_box, with the ego pose of the
  cuboid's sweep (the pose whose timestamp is nearest, within `POSE_TOLERANCE`; av2-api looks poses up by exact
  sweep timestamp). Box size: the track's median. Categories map to `AgentType` as in `_CATEGORIES`.
- The ego is an agent too, id "AV" (the name AV2 forecasting gives it): its poses are those of the egovehicle
  frame, whose origin is the rear axle (av2-api tests/unit/map/test_map_api.py: "city_SE3_ego, i.e. height of rear
  axle"), so the box centre is moved `EGO_REAR_AXLE_TO_CENTER` forward. Its size is `EGO_SIZE`, the EGO_VEHICLE
  cuboid that av2-api's scenario-mining test logs carry (tests/unit/evaluation/scenario_mining/data/*/
  annotations_with_ego.feather: 4.877 x 2.0 x 1.473 m), or a log's own EGO_VEHICLE cuboid when it has one.
  `annotations_with_ego.feather` is the annotation file plus one EGO_VEHICLE cuboid per sweep, fixed at the
  ego-frame origin: those rows give the ego size and are not read as a separate agent (they would duplicate it).
- Time: AV2 sweeps are not exactly 10 Hz (99.5-100.2 ms apart) but stay within 1.05 ms of a 10 Hz grid
  from the first sweep in the logs here, so each sweep is taken as its grid step (`gendrive.data.resample.
  uniform_grid`: every sweep and its cuboids are kept, the last one included; `facts["sweeps_snapped_to_grid"]`),
  and the ego poses are interpolated at the sweeps' own times. A log whose sweeps stray further is resampled onto
  the grid instead. Either way a track is interpolated across at most one missed sweep (`MAX_GAP`,
  `resample_tracks`); velocities are central finite differences on the grid.
- Scenarios: the grid is cut into windows of `LogSlicing.history` + `future` seconds (current step at `history`),
  one every `stride` seconds; an agent is kept in a window when it is valid at some step of it. The map is the
  log's (`gendrive.data.sources.av2_map`), the route is matched from the ego's future
  (`assemble.finish_scenario`), there are no traffic lights.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.feather as feather

from gendrive.data.errors import ReadError, ScenarioError
from gendrive.data.options import replace_fields
from gendrive.data.resample import finite_difference_velocity, resample_tracks, uniform_grid
from gendrive.data.roadmap import RoadMap, TrafficLights
from gendrive.data.scenario import AgentTracks, AgentType, Scenario
from gendrive.data.sources.assemble import EgoRule, finish_scenario
from gendrive.data.sources.av2_map import city_name, find_map_file, read_av2_map
from gendrive.data.sources.base import Source, register

SOURCE = "av2_sensor"
DT = 0.1  # [s]
POSE_FILE = "city_SE3_egovehicle.feather"
POSE_TOLERANCE = 0.01  # [s] farthest an ego pose may be from a sweep timestamp
MAX_GAP = 0.25  # [s] longest gap between two annotated sweeps that resampling interpolates across
EGO_ID = "AV"
EGO_CATEGORY = "EGO_VEHICLE"
EGO_SIZE = (4.877, 2.0, 1.473)  # [m] length, width, height (see the module docstring)
# [m] rear axle to box centre of the AV2 Ford Fusion Hybrid, estimated from the vehicle model by
# autonomousvision/py123d (get_av2_ford_fusion_hybrid_parameters, rear_axle_to_center_longitudinal)
EGO_REAR_AXLE_TO_CENTER = 1.339
_CUBOID_COLUMNS = ("timestamp_ns", "track_uuid", "category", "length_m", "width_m", "height_m")
_POSE_COLUMNS = ("qw", "qx", "qy", "qz", "tx_m", "ty_m", "tz_m")

# av2-api src/av2/datasets/sensor/constants.py AnnotationCategories -> AgentType
_CATEGORY_GROUPS = {
    AgentType.VEHICLE: (
        "REGULAR_VEHICLE LARGE_VEHICLE BUS ARTICULATED_BUS SCHOOL_BUS BOX_TRUCK TRUCK TRUCK_CAB VEHICULAR_TRAILER "
        "RAILED_VEHICLE"
    ),
    AgentType.PEDESTRIAN: "PEDESTRIAN OFFICIAL_SIGNALER STROLLER WHEELCHAIR",
    AgentType.CYCLIST: "BICYCLE BICYCLIST MOTORCYCLE MOTORCYCLIST WHEELED_DEVICE WHEELED_RIDER",
    AgentType.STATIC: (
        "BOLLARD CONSTRUCTION_BARREL CONSTRUCTION_CONE SIGN STOP_SIGN MOBILE_PEDESTRIAN_CROSSING_SIGN "
        "MESSAGE_BOARD_TRAILER TRAFFIC_LIGHT_TRAILER"
    ),
}
_CATEGORIES = {
    category: agent_type for agent_type, names in _CATEGORY_GROUPS.items() for category in names.split()
}  # DOG, ANIMAL and anything unknown: OTHER


@dataclass(frozen=True)
class LogSlicing:
    """How a long log is cut into scenarios.

    Attributes:
        history: seconds before the current step [s].
        future: seconds after it [s].
        stride: seconds between the starts of consecutive scenarios [s].
    """

    history: float = 2.0
    future: float = 8.0
    stride: float = 5.0

    def __post_init__(self) -> None:
        for name in ("history", "future", "stride"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value >= 0):
                raise ValueError(f"LogSlicing.{name} must be a non-negative number of seconds, got {value!r}")
        if self.stride == 0:
            raise ValueError("LogSlicing.stride must be positive")

    def steps(self, dt: float) -> tuple[int, int, int]:
        """(steps per scenario, current index, stride in steps) on a grid of `dt` seconds."""
        current = round(self.history / dt)
        return current + round(self.future / dt) + 1, current, max(round(self.stride / dt), 1)


def quaternion_to_rotation(q: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices from (..., 4) unit quaternions (qw, qx, qy, qz)."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def _read_table(path: Path, columns: tuple[str, ...]) -> dict[str, np.ndarray]:
    try:
        table = feather.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise ReadError(path, f"not a feather table: {exc}") from exc
    missing = [c for c in columns if c not in table.column_names]
    if missing:
        raise ReadError(path, f"missing columns {missing}")
    return {c: table.column(c).to_numpy(zero_copy_only=False) for c in columns}


def annotation_file(log: Path) -> Path | None:
    """`annotations.feather`, else another `annotations*.feather` (e.g. `annotations_with_ego.feather`)."""
    plain = log / "annotations.feather"
    others = sorted(log.glob("annotations*.feather"))
    return plain if plain.exists() else (others[0] if others else None)


@dataclass(frozen=True)
class Log:
    """A whole log on the 10 Hz grid: the agents (the ego last), the map, and facts for metadata."""

    log_id: str
    agents: AgentTracks
    map: RoadMap
    city: str
    facts: dict


def read_log(log: Path) -> Log:
    """Read a sensor log into full-length tracks on a uniform 10 Hz grid (see the module docstring)."""
    annotations = annotation_file(log)
    if annotations is None or not (log / POSE_FILE).exists():
        raise ReadError(log, f"not an Argoverse 2 sensor log: needs annotations*.feather and {POSE_FILE}")
    map_file = find_map_file(log)
    if map_file is None:
        raise ReadError(log, "no map/log_map_archive_*.json")
    cuboids = _read_table(annotations, (*_CUBOID_COLUMNS, *_POSE_COLUMNS))
    poses = _read_table(log / POSE_FILE, ("timestamp_ns", *_POSE_COLUMNS))
    if len(poses["timestamp_ns"]) == 0:
        raise ReadError(log / POSE_FILE, "no ego poses")
    is_ego = cuboids["category"] == EGO_CATEGORY
    ego_size = (
        tuple(float(np.median(cuboids[c][is_ego])) for c in ("length_m", "width_m", "height_m"))
        if is_ego.any()
        else EGO_SIZE
    )
    others = {k: v[~is_ego] for k, v in cuboids.items()}
    if len(others["timestamp_ns"]) == 0:
        raise ReadError(annotations, "no annotated objects")

    order = np.argsort(poses["timestamp_ns"], kind="stable")
    pose_ns = poses["timestamp_ns"][order].astype(np.int64)
    pose_rot = quaternion_to_rotation(np.stack([poses[c][order] for c in ("qw", "qx", "qy", "qz")], -1))
    pose_t = np.stack([poses[c][order] for c in ("tx_m", "ty_m", "tz_m")], -1).astype(np.float64)

    sweeps, sweep_of_row = np.unique(others["timestamp_ns"].astype(np.int64), return_inverse=True)
    nearest = _nearest(pose_ns, sweeps)
    has_pose = np.abs(pose_ns[nearest] - sweeps) <= POSE_TOLERANCE * 1e9
    t0 = sweeps[0]
    sweep_times = (sweeps - t0) * 1e-9  # [s]

    # cuboids in the city frame
    rot_box = quaternion_to_rotation(np.stack([others[c] for c in ("qw", "qx", "qy", "qz")], -1))
    t_box = np.stack([others[c] for c in ("tx_m", "ty_m", "tz_m")], -1).astype(np.float64)
    row_pose = nearest[sweep_of_row]
    centre = np.einsum("nij,nj->ni", pose_rot[row_pose], t_box) + pose_t[row_pose]
    rot_city = pose_rot[row_pose] @ rot_box
    yaw = np.arctan2(rot_city[:, 1, 0], rot_city[:, 0, 0])

    track_ids, track_of_row = np.unique(others["track_uuid"].astype(str), return_inverse=True)
    num_tracks, num_sweeps = len(track_ids), len(sweeps)
    ok_row = has_pose[sweep_of_row]
    values = {k: np.zeros((num_tracks, num_sweeps)) for k in ("x", "y", "heading")}
    valid = np.zeros((num_tracks, num_sweeps), bool)
    rows, cols = track_of_row[ok_row], sweep_of_row[ok_row]
    values["x"][rows, cols], values["y"][rows, cols] = centre[ok_row, 0], centre[ok_row, 1]
    values["heading"][rows, cols] = yaw[ok_row]
    valid[rows, cols] = True

    stamps, grid, snapped = uniform_grid(sweep_times, DT)
    tracks, track_valid = resample_tracks(stamps, values, valid, grid, max_gap=MAX_GAP)

    # the ego: rear-axle poses resampled at the time each grid step was swept, moved forward to the box centre
    ego_yaw = np.arctan2(pose_rot[:, 1, 0], pose_rot[:, 0, 0])
    ego, ego_valid = resample_tracks(
        (pose_ns - t0) * 1e-9,
        {"x": pose_t[None, :, 0], "y": pose_t[None, :, 1], "heading": ego_yaw[None]},
        np.ones((1, len(pose_ns)), bool),
        np.interp(grid, stamps, sweep_times),
        max_gap=MAX_GAP,
    )
    ego["x"] = ego["x"] + EGO_REAR_AXLE_TO_CENTER * np.cos(ego["heading"]) * ego_valid
    ego["y"] = ego["y"] + EGO_REAR_AXLE_TO_CENTER * np.sin(ego["heading"]) * ego_valid

    x = np.concatenate([tracks["x"], ego["x"]])
    y = np.concatenate([tracks["y"], ego["y"]])
    all_valid = np.concatenate([track_valid, ego_valid])
    vx, vy = finite_difference_velocity(x, y, all_valid, DT)
    categories = _first_per_track(others["category"].astype(str), track_of_row, num_tracks)
    sizes = [
        np.append(_median_per_track(others[c].astype(np.float64), track_of_row, num_tracks), s)
        for c, s in zip(("length_m", "width_m", "height_m"), ego_size, strict=True)
    ]
    agents = AgentTracks(
        ids=[*track_ids.tolist(), EGO_ID],
        types=[*(_CATEGORIES.get(c, AgentType.OTHER) for c in categories), AgentType.VEHICLE],
        length=sizes[0],
        width=sizes[1],
        height=sizes[2],
        x=x,
        y=y,
        heading=np.concatenate([tracks["heading"], ego["heading"]]),
        vx=vx,
        vy=vy,
        valid=all_valid,
    )
    facts = {
        "annotations_file": annotations.name,
        "first_sweep_ns": int(t0),
        "sweeps": int(num_sweeps),
        "sweeps_without_pose": int(np.sum(~has_pose)),
        "sweeps_snapped_to_grid": snapped,
        "ego_size_from": EGO_CATEGORY + " cuboids" if is_ego.any() else "EGO_SIZE",
    }
    return Log(log.name, agents, read_av2_map(map_file), city_name(map_file), facts)


def _nearest(sorted_ns: np.ndarray, query_ns: np.ndarray) -> np.ndarray:
    """Index of the nearest entry of `sorted_ns` for every query."""
    right = np.clip(np.searchsorted(sorted_ns, query_ns), 1, len(sorted_ns) - 1) if len(sorted_ns) > 1 else None
    if right is None:
        return np.zeros(len(query_ns), np.int64)
    left = right - 1
    return np.where(np.abs(sorted_ns[left] - query_ns) <= np.abs(sorted_ns[right] - query_ns), left, right)


def _median_per_track(values: np.ndarray, track: np.ndarray, num_tracks: int) -> np.ndarray:
    order = np.lexsort((values, track))
    counts = np.bincount(track, minlength=num_tracks)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    return values[order][starts + (counts - 1) // 2]


def _first_per_track(values: np.ndarray, track: np.ndarray, num_tracks: int) -> np.ndarray:
    first = np.full(num_tracks, len(track))
    np.minimum.at(first, track, np.arange(len(track)))
    return values[first]


def cut_scenarios(log: Log, slicing: LogSlicing, source_dir: Path) -> Iterator[Scenario]:
    """The scenarios of a log, one per window (see the module docstring); windows that fail are reported together
    in one `ReadError` after the good ones."""
    length, current, stride = slicing.steps(DT)
    total = log.agents.num_steps
    if total < length:
        raise ReadError(
            source_dir,
            f"the log spans {(total - 1) * DT:.1f} s, shorter than one scenario of "
            f"{slicing.history + slicing.future:.1f} s; shorten LogSlicing.history/future",
        )
    failures = []
    for k, start in enumerate(range(0, total - length + 1, stride)):
        try:
            yield _window(log, k, start, length, current, slicing, source_dir)
        except ScenarioError as exc:
            failures.append(f"window {k} at {start * DT:.1f} s: {exc}")
    if failures:
        raise ReadError(
            source_dir, f"{len(failures)} scenario(s) unreadable: " + "; ".join(failures), records=len(failures)
        )


def _window(log: Log, k: int, start: int, length: int, current: int, slicing: LogSlicing, source_dir: Path) -> Scenario:
    window = log.agents.slice_steps(start, start + length)
    keep = np.flatnonzero(window.valid.any(axis=1))
    if len(keep) == 0 or keep[-1] != log.agents.num_agents - 1:
        raise ScenarioError("no ego pose in this window")
    agents = window.take(keep)
    return finish_scenario(
        source_dir,
        scenario_id=f"{log.log_id}_{k:03d}",
        source=SOURCE,
        agents=agents,
        ego_index=len(keep) - 1,  # the ego is the last agent of a log
        ego_rule=EgoRule.LOGGED,  # the recording vehicle (city_SE3_egovehicle poses)
        current_index=current,
        road_map=log.map,
        traffic_lights=TrafficLights.empty(length),
        dt=DT,
        map_name=log.city,
        metadata={
            "log_id": log.log_id,
            "window_start_s": round(start * DT, 3),
            "slicing": asdict(slicing),
            **log.facts,
        },
    )


class Av2SensorLogs(Source):
    """Argoverse 2 sensor logs; `slicing` says how each log is cut (the registered instance uses the defaults)."""

    name = SOURCE
    description = "Argoverse 2 sensor-dataset log folders (annotations + ego poses + map), cut into scenarios"

    def __init__(self, slicing: LogSlicing | None = None):
        self.slicing = slicing or LogSlicing()

    def with_options(self, **options: Any) -> Av2SensorLogs:
        """A copy reading with these fields of `Av2SensorLogs.slicing` replaced."""
        return Av2SensorLogs(replace_fields(self.slicing, options, f"format {self.name!r}"))

    def claims(self, path: Path) -> bool:
        return path.is_dir() and (path / POSE_FILE).exists() and annotation_file(path) is not None

    def read(self, path: Path) -> Iterator[Scenario]:
        yield from cut_scenarios(read_log(path), self.slicing, path)


register(Av2SensorLogs())

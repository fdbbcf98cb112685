"""ScenarioNet / MetaDrive `ScenarioDescription` pickles (`sd_*.pkl`): nuScenes, Waymo, nuPlan, AV2 conversions.

Format (metadrive `metadrive/scenario/scenario_description.py`; converters in metadriverse/scenarionet
`scenarionet/converter/{nuscenes,waymo,nuplan,argoverse2}/utils.py`): a dict with `id`, `length` (T), `metadata`
(`ts` (T,) [s], `sdc_id`, `dataset`, `scenario_id`, optionally `current_time_index`, `tracks_to_predict`,
`objects_of_interest`, `map`), `tracks` {id: {type, state: {position (T, 2|3), heading (T,), velocity (T, 2),
valid (T,), length/width/height (T,) or (T, 1) or size (T, 3)}}}, `map_features` {id: {type, polyline and/or
polygon, ...}} and `dynamic_map_states` {id: {lane, stop_point, state: {object_state: [name] * T}}}. Pickles load
through `gendrive.data.safe_pickle.safe_load` only (MetaDrive's dict subclasses become plain dicts).

MetaDrive's older layout (version "MetaDrive v0.3.0.1", before the ScenarioDescription; the exact sources are cited
at `_FIRST_LEVEL_KEYS`) has no `metadata` dict: `ts` and `sdc_track_index` (the SDC's track id) sit at the top
level, `length` may be missing (the step count is then `len(ts)`), `heading` and `valid` are (T, 1) and crosswalks
are typed CROSS_WALK. Such a pickle is read as if its top-level keys other than the ScenarioDescription's own were
`metadata`, `sdc_track_index` as `sdc_id`. Its traffic lights (a lane id and a Waymo state number per step) are
not read: they are counted in `metadata["unmatched_traffic_lights"]`.

Which `.pkl` files are scenarios: those ScenarioNet's own name test passes (`is_scenario_file_name`), and a file of
any other name whose content is one: a pickle of a dict (by its first opcode, `safe_pickle.pickles_a_dict`) that
the restricted unpickler loads as a ScenarioDescription of either layout (so a renamed file is read twice).
ScenarioNet's dataset indexes, `dataset_summary.pkl` and `dataset_mapping.pkl`, are never scenarios (nor loaded).

Agents: every track; type VEHICLE/PEDESTRIAN/CYCLIST as is, TRAFFIC_CONE/TRAFFIC_BARRIER/TRAFFIC_OBJECT -> STATIC,
anything else OTHER. The box size is the median over the track's valid steps. Velocities are taken as given (by
finite differences when a track has none). The ego is `metadata.sdc_id` (`ego_rule` `EgoRule.LOGGED`; without
one, `longest_moving_vehicle`, `EgoRule.LONGEST_MOVING_VEHICLE`). ScenarioNet's nuScenes converter gives the ego
the size [4.08, 1.73, 1.56] but reads it as [width, length, height] like the annotations, so its length and width
come out swapped; for nuScenes they are swapped back when the ego is wider than long (recorded in
`metadata["fixed_ego_size"]`).

Current step: `metadata.current_time_index` when given (Waymo, AV2 conversions), otherwise 2 s of history (index
20 at 10 Hz, Gen-Drive's history length) as nuScenes scenes carry none (`metadata["current_rule"]` says which).
Time: `metadata.ts`. A scene whose stamps are 10 Hz steps from the first one, within
`gendrive.data.resample.SNAP_TOLERANCE` (clock jitter), is read step for step; one at another rate, or with missing
steps, is resampled onto a 10 Hz grid from its first stamp with `gendrive.data.resample.resample_tracks` (its
stamps snapped to the grid first when they lie within that tolerance; traffic-light states are held from the latest
source sample).

Map-feature types (MetaDrive `metadrive/type.py`) -> `RoadMap`:

| ScenarioNet type | gendrive |
|---|---|
| LANE_SURFACE_STREET, LANE_FREEWAY | `lanes`, `LaneType.VEHICLE` |
| LANE_SURFACE_UNSTRUCTURE (nuScenes lane connectors) | `lanes`, VEHICLE, `is_connector` and `is_intersection` |
| LANE_BIKE_LANE / LANE_UNKNOWN | `lanes`, `LaneType.BIKE` / `LaneType.UNKNOWN` |
| ROAD_LINE_<KIND> (BROKEN_SINGLE_WHITE, ...), UNKNOWN_LINE | `road_lines`, `RoadLineType.<KIND>` / UNKNOWN |
| ROAD_EDGE_BOUNDARY, ROAD_EDGE_MEDIAN, UNKNOWN | `road_edges`, `RoadEdgeType` BOUNDARY, MEDIAN, UNKNOWN |
| ROAD_EDGE_SIDEWALK (polygon) | `areas`, `AreaType.WALKWAY` |
| CROSSWALK | `crosswalks` |
| SPEED_BUMP / DRIVEWAY | `areas`, `AreaType.SPEED_BUMP` / `AreaType.DRIVEWAY` |
| STOP_SIGN | `stop_signs` (position, controlled `lane` ids) |
| anything else | skipped, counted in `metadata["skipped_map_features"]` |

Lanes: centerline = `polyline`; graph from `entry_lanes` / `exit_lanes` and `left_neighbor` / `right_neighbor`
(lists of ids, or Waymo's dicts with `feature_id`); ids outside the map are dropped. When no lane of the scene
has `entry_lanes`/`exit_lanes` (the nuScenes files here), successors are inferred from geometry
(`gendrive.data.route.infer_successors`). Speed limit from `speed_limit_mph` (x 0.44704) or `speed_limit_kmh`
(/ 3.6), NaN when absent or <= 0; the nuScenes converter writes a placeholder 100 km/h on lane connectors, read
as unknown. Older nuScenes conversions type connectors LANE_SURFACE_STREET: there a lane without a `polygon` is a
connector (the converter gives polygons to `lane` records only). Waymo's `left_boundaries` / `right_boundaries`
are references to road lines, not polylines, so lane boundaries stay unknown.

Drivable area: the nuScenes and nuPlan converters write the outline of the source's drivable area as closed
`boundary_<i>` lines typed ROAD_LINE_SOLID_SINGLE_WHITE; those are road edges (BOUNDARY), and the area they
enclose (even-odd rule: a ring inside an even number of others is an exterior, one level deeper a hole) is
the drivable area (`DrivableSource.SOURCE`). Without such an outline it is derived from the lanes, lane
`polygon`s included (`gendrive.data.drivable`).

Traffic lights: `dynamic_map_states` -> per-lane `SignalState` (names folded by
`gendrive.data.sources.assemble.signal_state`); lights on lanes outside the map are counted in
`metadata["unmatched_traffic_lights"]`.
"""

from __future__ import annotations

import pickle
import re
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from gendrive.data.errors import ReadError
from gendrive.data.polylines import as_xy
from gendrive.data.resample import finite_difference_velocity, resample_tracks, uniform_grid
from gendrive.data.roadmap import AreaType, LaneType, RoadEdgeType, RoadLineType, TrafficLights
from gendrive.data.safe_pickle import pickles_a_dict, safe_load
from gendrive.data.scenario import AgentTracks, AgentType, Scenario
from gendrive.data.sources.assemble import EgoRule, finish_scenario, longest_moving_vehicle, signal_state
from gendrive.data.sources.base import Source, register
from gendrive.data.sources.files import head_bytes, read_bytes
from gendrive.data.sources.map_builder import MapBuilder

DT = 0.1  # [s] gendrive's step
HISTORY_STEPS = 20  # current index when the source gives none: 2 s of history at 10 Hz
MPH = 0.44704  # [m/s] per mile per hour
KMH = 1 / 3.6  # [m/s] per km/h
_NUSCENES_PLACEHOLDER_KMH = 100  # scenarionet/converter/nuscenes/utils.py: lane connectors' "speed_limit_kmh"

_AGENT_TYPES = {
    "VEHICLE": AgentType.VEHICLE,
    "PEDESTRIAN": AgentType.PEDESTRIAN,
    "CYCLIST": AgentType.CYCLIST,
    "TRAFFIC_CONE": AgentType.STATIC,
    "TRAFFIC_BARRIER": AgentType.STATIC,
    "TRAFFIC_OBJECT": AgentType.STATIC,
}
_LANE_TYPES = {
    "LANE_SURFACE_STREET": LaneType.VEHICLE,
    "LANE_FREEWAY": LaneType.VEHICLE,
    "LANE_SURFACE_UNSTRUCTURE": LaneType.VEHICLE,
    "LANE_BIKE_LANE": LaneType.BIKE,
    "LANE_UNKNOWN": LaneType.UNKNOWN,
}
_EDGE_TYPES = {
    "ROAD_EDGE_BOUNDARY": RoadEdgeType.BOUNDARY,
    "ROAD_EDGE_MEDIAN": RoadEdgeType.MEDIAN,
    "UNKNOWN": RoadEdgeType.UNKNOWN,
}
_AREA_TYPES = {
    "ROAD_EDGE_SIDEWALK": AreaType.WALKWAY,
    "SPEED_BUMP": AreaType.SPEED_BUMP,
    "DRIVEWAY": AreaType.DRIVEWAY,
}
_SOURCE_NAMES = {"waymo": "womd"}  # ScenarioNet dataset name -> gendrive source name, where they differ
_OUTLINE_ID = re.compile(r"boundary_\d+$")
_REQUIRED_KEYS = ("tracks", "map_features", "metadata")
# The ScenarioDescription's first-level keys other than `metadata` (metadrive-simulator
# metadrive/scenario/scenario_description.py, `ScenarioDescription.FIRST_LEVEL_KEYS`). The layout before it,
# metadrive-simulator @bb6e52d7 (2023-03-27, EDITION "MetaDrive v0.3.0.1"; metadrive/utils/waymo_utils/script/
# convert_waymo_to_metadrive.py::parse_data, metadrive/utils/waymo_utils/utils.py::extract_tracks and
# metadrive/scenario/utils.py::convert_recorded_scenario_exported), had no `metadata`: `ts` (a list) and
# `sdc_track_index` (`tracks[sdc_track_index].id`, an id despite the name) at the top level, no `length` from the
# Waymo converter, `heading` and `valid` shaped (T, 1). @d11ea487 (the ScenarioDescription) moved them into
# `metadata`, `sdc_track_index` as `sdc_id`.
_FIRST_LEVEL_KEYS = ("id", "version", "length", "tracks", "map_features", "dynamic_map_states")
_LEGACY_SDC_KEY = "sdc_track_index"
_CROSSWALK_TYPES = ("CROSSWALK", "CROSS_WALK")  # the second: @bb6e52d7 utils.py::extract_crosswalk
# ScenarioNet's dataset index files (`ScenarioDescription.DATASET.SUMMARY_FILE` / `MAPPING_FILE`)
_INDEX_FILES = ("dataset_summary.pkl", "dataset_mapping.pkl")
_HEAD_BYTES = 128  # enough for a pickle's first opcodes, a ScenarioDescription class name included


def is_scenario_file_name(name: str) -> bool:
    """ScenarioNet's own test (`ScenarioDescription.is_scenario_file`): `sd_*.pkl` or an all-digit `*.pkl` name;
    `dataset_summary.pkl` and `dataset_mapping.pkl` are not scenarios."""
    if not name.endswith(".pkl"):
        return False
    stem = name[: -len(".pkl")]
    return stem.startswith("sd_") or stem.isdigit()


class ScenarioNetPickle(Source):
    name = "scenarionet"
    description = "ScenarioNet / MetaDrive ScenarioDescription pickles (sd_*.pkl; nuScenes, Waymo, nuPlan, AV2)"

    def claims(self, path: Path) -> bool:
        if not path.is_file() or not path.name.endswith(".pkl") or path.name in _INDEX_FILES:
            return False
        return is_scenario_file_name(path.name) or is_description_pickle(path)

    def read(self, path: Path) -> Iterator[Scenario]:
        yield scenario_from_description(load_description(path), path)


def is_description_pickle(path: Path) -> bool:
    """True when the file, whatever its name, is a ScenarioDescription pickle: a dict by its first opcode (other
    pickles are not loaded), then loaded by the restricted unpickler with the keys of either layout."""
    if not pickles_a_dict(head_bytes(path, _HEAD_BYTES)):
        return False
    try:
        load_description(path)
    except ReadError:
        return False
    return True


def load_description(path: Path) -> dict:
    """The `ScenarioDescription` dict of a pickle, loaded by the restricted unpickler; one in MetaDrive's older
    layout comes back in the current one (`_in_current_layout`).

    Raises:
        ReadError: truncated or corrupt pickle, a forbidden global, or not a ScenarioDescription.
    """
    data = read_bytes(path)
    try:
        desc = safe_load(data)
    except pickle.UnpicklingError as exc:
        reason = f"unsafe pickle: {exc}" if "refused" in str(exc) else f"not a readable pickle ({exc})"
        raise ReadError(path, reason) from exc
    except EOFError as exc:
        raise ReadError(path, "truncated pickle (the data ends early)") from exc
    except (ValueError, TypeError, KeyError, IndexError, AttributeError, OverflowError, MemoryError) as exc:
        raise ReadError(path, f"corrupt pickle ({type(exc).__name__}: {exc})") from exc
    if not isinstance(desc, dict):
        raise ReadError(path, f"not a ScenarioNet ScenarioDescription: the pickle holds a {type(desc).__name__}")
    desc = _in_current_layout(desc)
    missing = [k for k in _REQUIRED_KEYS if not isinstance(desc.get(k), dict)]
    if missing:
        raise ReadError(path, f"not a ScenarioNet ScenarioDescription: no {', '.join(missing)} dict")
    return desc


def _in_current_layout(desc: dict) -> dict:
    """`desc` itself, or a description in MetaDrive's older layout (no `metadata` dict, `ts` at the top level)
    rewritten in the current one: its top-level keys other than `_FIRST_LEVEL_KEYS` become `metadata`,
    `sdc_track_index` as `sdc_id`."""
    if isinstance(desc.get("metadata"), dict) or "ts" not in desc:
        return desc
    meta = {k: v for k, v in desc.items() if k not in _FIRST_LEVEL_KEYS}
    if _LEGACY_SDC_KEY in meta:
        meta["sdc_id"] = meta.pop(_LEGACY_SDC_KEY)
    return {**{k: desc[k] for k in _FIRST_LEVEL_KEYS if k in desc}, "metadata": meta}


def scenario_from_description(desc: dict, path: Path) -> Scenario:
    """Convert a loaded `ScenarioDescription` dict (see the module docstring for every rule)."""
    meta = desc["metadata"]
    dataset = str(meta.get("dataset", "scenarionet"))
    track_ids = [str(k) for k in desc["tracks"]]
    if not track_ids:
        raise ReadError(path, "the scenario has no tracks")
    num_steps = int(desc.get("length") or len(np.asarray(meta.get("ts", []))))
    times = np.asarray(meta.get("ts", np.arange(num_steps) * DT), dtype=np.float64).reshape(-1)
    if len(times) != num_steps:
        raise ReadError(path, f"metadata.ts has {len(times)} stamps for {num_steps} steps")
    source_dt = float(np.median(np.diff(times))) if num_steps > 1 else DT
    agents = _tracks(desc["tracks"], num_steps, source_dt, path)
    if "current_time_index" in meta:
        current, current_rule = int(meta["current_time_index"]), "metadata.current_time_index"
    else:
        current, current_rule = min(HISTORY_STEPS, num_steps - 1), f"{HISTORY_STEPS} steps (2 s) of history"
    builder = _road_map(desc["map_features"], dataset)
    lights, unmatched = _traffic_lights(desc.get("dynamic_map_states") or {}, builder.lane_index(), num_steps)
    agents, lights, current, resampled = _to_10hz(agents, lights, times, current)

    metadata: dict[str, Any] = {
        "dataset": dataset,
        "current_rule": current_rule,
        "tracks_to_predict": [str(t) for t in meta.get("tracks_to_predict", {}) or []],
        "objects_of_interest": [str(t) for t in meta.get("objects_of_interest", []) or []],
    }
    if resampled:
        metadata["resampled_from_dt"] = source_dt
    if +builder.skipped:
        metadata["skipped_map_features"] = dict(+builder.skipped)
    if unmatched:
        metadata["unmatched_traffic_lights"] = unmatched
    sdc = meta.get("sdc_id")
    if sdc is not None:
        if str(sdc) not in track_ids:
            raise ReadError(path, f"metadata.sdc_id {sdc!r} is not one of the tracks")
        ego, ego_rule = track_ids.index(str(sdc)), EgoRule.LOGGED
    else:
        ego, ego_rule = longest_moving_vehicle(agents, current), EgoRule.LONGEST_MOVING_VEHICLE
    if dataset == "nuscenes" and agents.width[ego] > agents.length[ego]:
        agents = _swap_size(agents, ego)
        metadata["fixed_ego_size"] = "length and width swapped back (ScenarioNet nuScenes converter)"
    return finish_scenario(
        path,
        scenario_id=str(meta.get("scenario_id") or desc.get("id") or path.stem),
        source=_SOURCE_NAMES.get(dataset, dataset),
        agents=agents,
        ego_index=ego,
        ego_rule=ego_rule,
        current_index=current,
        road_map=builder.build(),
        traffic_lights=lights,
        dt=DT,
        map_name=str(meta.get("map") or meta.get("city") or ""),
        metadata=metadata,
        lane_polygons=builder.lane_polygons,
    )


def _state_array(state: dict, key: str, num_steps: int, width: int, path: Path, track: str) -> np.ndarray | None:
    if key not in state:
        return None
    arr = np.asarray(state[key], dtype=np.float64)
    arr = arr.reshape(len(arr), -1) if arr.ndim else arr.reshape(1, 1)
    if arr.shape[0] != num_steps or arr.shape[1] < width:
        raise ReadError(path, f"track {track!r}: state {key!r} has shape {arr.shape}, expected ({num_steps}, {width})")
    return arr[:, :width]


def _tracks(tracks: dict, num_steps: int, dt: float, path: Path) -> AgentTracks:
    """All tracks as (A, T) arrays, at the source's step `dt` [s] (one pass over the track dict: it holds one dict
    of arrays per track)."""
    ids, types, pos, heading, vel, valid, size = [], [], [], [], [], [], []
    for tid, track in tracks.items():
        state = track.get("state") if isinstance(track, dict) else None
        if not isinstance(state, dict) or "position" not in state or "heading" not in state:
            raise ReadError(path, f"track {tid!r} has no state with position and heading")
        ids.append(str(tid))
        types.append(_AGENT_TYPES.get(str(track.get("type")), AgentType.OTHER))
        pos.append(_state_array(state, "position", num_steps, 2, path, tid))
        heading.append(_state_array(state, "heading", num_steps, 1, path, tid)[:, 0])
        v = _state_array(state, "velocity", num_steps, 2, path, tid)
        vel.append(np.full((num_steps, 2), np.nan) if v is None else v)
        ok = _state_array(state, "valid", num_steps, 1, path, tid)
        valid.append(np.ones(num_steps, bool) if ok is None else ok[:, 0] > 0.5)
        if "size" in state:
            size.append(_state_array(state, "size", num_steps, 3, path, tid))
        else:
            dims = [_state_array(state, k, num_steps, 1, path, tid) for k in ("length", "width", "height")]
            size.append(np.concatenate([np.zeros((num_steps, 1)) if d is None else d for d in dims], axis=1))
    pos, vel, valid, size = np.stack(pos), np.stack(vel), np.stack(valid), np.stack(size)
    x, y = pos[..., 0], pos[..., 1]
    vx, vy = vel[..., 0], vel[..., 1]
    no_velocity = np.isnan(vx).all(axis=1)
    if no_velocity.any():
        fx, fy = finite_difference_velocity(x, y, valid, dt)
        vx, vy = np.where(no_velocity[:, None], fx, vx), np.where(no_velocity[:, None], fy, vy)
    # box size: median over valid steps (0 for a track that is never valid)
    box, seen = np.zeros((len(ids), 3)), valid.any(axis=1)
    box[seen] = np.nanmedian(np.where(valid[seen][..., None], size[seen], np.nan), axis=1)
    return AgentTracks(
        ids=ids,
        types=types,
        length=box[:, 0],
        width=box[:, 1],
        height=box[:, 2],
        x=x,
        y=y,
        heading=np.stack(heading),
        vx=vx,
        vy=vy,
        valid=valid,
    )


def _swap_size(agents: AgentTracks, index: int) -> AgentTracks:
    length, width = agents.length.copy(), agents.width.copy()
    length[index], width[index] = agents.width[index], agents.length[index]
    return replace(agents, length=length, width=width)


def _id_list(value: Any) -> list[str]:
    """Ids from None, one id, or a list / array of ids; Waymo's neighbour dicts give their `feature_id`
    (scenarionet/converter/waymo/utils.py::extract_neighbors)."""
    if value is None:
        return []
    items = list(value) if isinstance(value, (list, tuple, np.ndarray)) else [value]
    return [str(v["feature_id"]) if isinstance(v, dict) else str(v) for v in items]


def _speed_limit(feature: dict, dataset: str, connector: bool) -> float:
    if "speed_limit_mph" in feature:
        value = float(feature["speed_limit_mph"]) * MPH
    elif "speed_limit_kmh" in feature:
        kmh = float(feature["speed_limit_kmh"])
        placeholder = dataset == "nuscenes" and connector and kmh == _NUSCENES_PLACEHOLDER_KMH
        value = np.nan if placeholder else kmh * KMH
    else:
        value = np.nan
    return value if value > 0 else np.nan


def _road_map(features: dict, dataset: str) -> MapBuilder:
    """A `MapBuilder` holding every map feature, mapped as in the module docstring's table."""
    builder = MapBuilder()
    outline: list[np.ndarray] = []
    typed = [(str(fid), f, str(f.get("type", ""))) for fid, f in features.items() if isinstance(f, dict)]
    builder.skipped["untyped"] += len(features) - len(typed)
    # older nuScenes conversions type connectors as streets: a lane without a polygon is a connector there
    polygonless_connectors = dataset == "nuscenes" and not any(t == "LANE_SURFACE_UNSTRUCTURE" for _, _, t in typed)
    for fid, feature, ftype in typed:
        if ftype in _LANE_TYPES:
            polygon = feature.get("polygon")
            connector = ftype == "LANE_SURFACE_UNSTRUCTURE" or (polygonless_connectors and polygon is None)
            stated = "entry_lanes" in feature or "exit_lanes" in feature
            builder.add_lane(
                fid,
                feature.get("polyline", []),
                speed_limit=_speed_limit(feature, dataset, connector),
                lane_type=_LANE_TYPES[ftype],
                is_intersection=connector,
                is_connector=connector,
                successors=_id_list(feature.get("exit_lanes")) if stated else None,
                predecessors=_id_list(feature.get("entry_lanes")) if stated else None,
                left_neighbors=_id_list(feature.get("left_neighbor")),
                right_neighbors=_id_list(feature.get("right_neighbor")),
                polygon=polygon,
            )
        elif _OUTLINE_ID.match(fid) and ftype == "ROAD_LINE_SOLID_SINGLE_WHITE":
            builder.add_road_edge(fid, feature.get("polyline", []), RoadEdgeType.BOUNDARY)
            outline.append(as_xy(feature.get("polyline", [])))
        elif ftype.startswith("ROAD_LINE_") or ftype == "UNKNOWN_LINE":
            kind = RoadLineType.__members__.get(ftype.removeprefix("ROAD_LINE_"), RoadLineType.UNKNOWN)
            builder.add_road_line(fid, feature.get("polyline", []), kind)
        elif ftype in _EDGE_TYPES:
            builder.add_road_edge(fid, feature.get("polyline", []), _EDGE_TYPES[ftype])
        elif ftype in _CROSSWALK_TYPES:
            builder.add_crosswalk(fid, feature.get("polygon", feature.get("polyline", [])))
        elif ftype in _AREA_TYPES:
            builder.add_area(fid, feature.get("polygon", feature.get("polyline", [])), _AREA_TYPES[ftype])
        elif ftype == "STOP_SIGN":
            builder.add_stop_sign(fid, feature.get("position", []), _id_list(feature.get("lane")))
        else:
            builder.skipped[ftype or "untyped"] += 1
    _add_outline_area(builder, outline)
    return builder


def _add_outline_area(builder: MapBuilder, rings: list[np.ndarray]) -> None:
    """The area enclosed by closed outline rings, by the even-odd rule, as the source's drivable area; nothing when
    the outline is missing or not closed.

    The rings bound a union of polygons, so they never cross: a ring inside an even number of others is an
    exterior, and its holes are the rings one level deeper that it contains.
    """
    if not rings or not all(len(r) >= 4 and np.abs(r[0] - r[-1]).max() <= 1e-6 for r in rings):
        return
    probe = np.stack([r[0] for r in rings])
    inside = np.stack([shapely.contains_xy(shapely.Polygon(r), probe[:, 0], probe[:, 1]) for r in rings])
    np.fill_diagonal(inside, False)  # inside[i, j]: ring j lies inside ring i
    depth = inside.sum(axis=0)
    for k in np.flatnonzero(depth % 2 == 0):
        holes = np.flatnonzero(inside[k] & (depth == depth[k] + 1))
        builder.add_drivable_area(f"drivable_{k}", rings[k], [rings[h] for h in holes])


def _traffic_lights(states: dict, lane_index: dict[str, int], num_steps: int) -> tuple[TrafficLights, int]:
    lanes, rows, stops, unmatched = [], [], [], 0
    for light in states.values():
        lane = light.get("lane", light.get("metadata", {}).get("lane_id")) if isinstance(light, dict) else None
        if lane is None or str(lane) not in lane_index:
            unmatched += 1
            continue
        names = list((light.get("state") or {}).get("object_state") or [])
        names = (names + [None] * num_steps)[:num_steps]
        unique, inverse = np.unique(np.asarray([str(n) if n else "" for n in names]), return_inverse=True)
        rows.append(np.asarray([signal_state(u) for u in unique], dtype=np.int8)[inverse])
        stop = light.get("stop_point")
        stops.append(as_xy(stop)[0] if stop is not None and np.size(stop) >= 2 else np.full(2, np.nan))
        lanes.append(lane_index[str(lane)])
    if not lanes:
        return TrafficLights.empty(num_steps), unmatched
    return TrafficLights(lane_index=lanes, state=np.stack(rows), stop_point=np.stack(stops)), unmatched


def _to_10hz(
    agents: AgentTracks, lights: TrafficLights, times: np.ndarray, current: int
) -> tuple[AgentTracks, TrafficLights, int, bool]:
    """The scene on a 10 Hz grid starting at its first stamp: as it is when every stamp is a step of it (within
    `resample.SNAP_TOLERANCE`), else resampled (module docstring)."""
    stamps, new_times, snapped = uniform_grid(times, DT)
    if snapped and len(new_times) == len(times):
        return agents, lights, current, False
    values = {k: getattr(agents, k) for k in ("x", "y", "heading", "vx", "vy")}
    max_gap = 2.5 * float(np.median(np.diff(stamps)))
    out, valid = resample_tracks(stamps, values, agents.valid, new_times, max_gap=max_gap)
    tracks = replace(agents, **out, valid=valid)
    held = np.clip(np.searchsorted(stamps, new_times + 1e-6, side="right") - 1, 0, len(times) - 1)
    lights = TrafficLights(lane_index=lights.lane_index, state=lights.state[:, held], stop_point=lights.stop_point)
    new_current = int(np.argmin(np.abs(new_times - stamps[current])))
    return tracks, lights, new_current, True


register(ScenarioNetPickle())

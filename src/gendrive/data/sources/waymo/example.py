"""WOMD's tf.Example flavour (`motion_data_*.tfrecord`, the dataset's `tf_example/` folders) -> gendrive `Scenario`.

Format: every record is a serialized `tf.train.Example` (tensorflow/tensorflow:
tensorflow/core/example/{example,feature}.proto, restated in `womd.proto`): a map from a key to a flat float, int64
or bytes list. Keys and shapes are Waymo's feature description (waymo-research/waymo-open-dataset
tutorial/tutorial_motion.ipynb, commit 1f7525229e2b2853b94a92ce44a7961cddf9aa71; waymo.com/open/data/motion/tfexample):

- `state/id`, `state/type` (float-coded ints), `state/is_sdc`, `state/tracks_to_predict`, and in the released files
  `state/objects_of_interest` and `state/difficulty_level`: (A,) per agent slot, A = 128. Slots beyond the scene's
  agents hold -1 and are never valid; scenes with more agents keep 128 of them.
- `state/{past,current,future}/{x,y,bbox_yaw,velocity_x,velocity_y,length,width,height,valid}`: (A, 10), (A, 1),
  (A, 80), float32 (valid int64): 91 steps at 10 Hz, the current one index 10 (the past length is read from the
  shapes, not assumed).
- `roadgraph_samples/{xyz,id,type,valid}`: (N, 3), (N, 1) x 3, N = 20000 (30000 in later releases): points about
  0.5 m apart along every map feature; a feature's samples, in order, are its polyline (a polygon's outline for
  crosswalks and speed bumps, one point for a stop sign). A map with more samples than N is cut off.
- `traffic_light_state/{past,current,future}/{state,x,y,id,valid}`: (10, 16), (1, 16), (80, 16): up to 16 signals per
  step; `id` is the controlled lane's feature id, `state` a `TrafficSignalLaneState.State` number, x/y the stop point.
- `scenario/id`: bytes.

Roadgraph `type` (waymo-research/waymax waymax/datatypes/roadgraph.py `MapElementIds`, commit
a69f169a60e5e2c7c00a4b354f6bf79d169e2ac3; DRIVEWAY = 20 from WOMD v1.2 in Emerge-Lab/gpudrive
gpudrive/datatypes/roadgraph.py, commit f9e09d65da6f1458381254c2deb575db3abaa251): 0-3 lane centers (the number is
`LaneCenter.LaneType`), 5-13 road lines (`RoadLineType` + 5), 14-16 road edges (`RoadEdgeType` + 14), 17 stop sign,
18 crosswalk, 19 speed bump, 20 driveway. GPUDrive JSON's `map_element_id` follows the same numbers.

Mapping, where it differs from the `Scenario` flavour (`convert`):
- Agents: the slots valid at some step, ids `state/id`; types and box sizes as in `convert`. Positions are float32
  in this flavour (about 0.03 mm at 500 m from the origin).
- Ego: the `state/is_sdc` slot (`EgoRule.LOGGED`); exactly one must be flagged.
- Map: lanes have no graph, neighbours, speed limits or junction flags in this flavour, so `MapBuilder` infers
  successors from endpoint proximity (`gendrive.data.route.infer_successors`), as for GPUDrive JSON. Road edges go
  to `RoadMap.road_edges` in their sampled order. Stop signs do not name their lanes. The drivable area is derived
  from the lanes and the route matched from the ego's logged future (`assemble.finish_scenario`).
- Traffic lights: every valid (step, signal) observation, folded as in `convert.lights_from_states`.
- Metadata: `tracks_to_predict` [{track_id, difficulty}], `objects_of_interest` [track ids], `signals_without_lane`,
  `skipped_map_features` (elements of too few points, unknown types), and `roadgraph_full` (every sample slot is
  used: the map is probably cut off at its edge).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gendrive.data.errors import ScenarioError
from gendrive.data.roadmap import AreaType, LaneType, RoadEdgeType, RoadLineType, TrafficLights
from gendrive.data.scenario import AgentTracks, Scenario
from gendrive.data.sources.assemble import EgoRule, finish_scenario
from gendrive.data.sources.map_builder import MapBuilder
from gendrive.data.sources.waymo.convert import (
    AGENT_TYPES,
    DT,
    LANE_TYPES,
    SOURCE,
    box_size_step,
    lights_from_states,
)
from gendrive.data.sources.waymo.schema import Example

_PERIODS = ("past", "current", "future")
_STATE_KEYS = ("x", "y", "bbox_yaw", "velocity_x", "velocity_y", "length", "width", "height", "valid")
_LIGHT_KEYS = {"state": np.int64, "id": np.int64, "x": np.float64, "y": np.float64}  # traffic_light_state/*/KEY
# roadgraph sample types (module docstring)
_LANES = range(0, 4)
_ROAD_LINES = range(5, 14)
_ROAD_EDGES = range(14, 17)
_STOP_SIGN, _CROSSWALK, _SPEED_BUMP, _DRIVEWAY = 17, 18, 19, 20
_AREAS = {_SPEED_BUMP: AreaType.SPEED_BUMP, _DRIVEWAY: AreaType.DRIVEWAY}


class _Features:
    """The features of one `tf.Example`, each decoded to numpy on first use, with its size checked."""

    def __init__(self, data: bytes) -> None:
        self._map = Example.FromString(data).features.feature

    def __contains__(self, key: str) -> bool:
        return key in self._map

    def array(self, key: str, rows: int, dtype: type = np.float32, cols: int | None = None) -> np.ndarray:
        """The float or int64 list of `key` as a (rows, n / rows) array, or (rows, cols) when `cols` is given.

        Raises:
            ScenarioError: the key is missing, holds bytes, or its length is not rows x cols (a multiple of rows).
        """
        if key not in self._map:
            raise ScenarioError(f"no {key!r} feature")
        feature = self._map[key]
        kind = feature.WhichOneof("kind")
        if kind not in ("float_list", "int64_list"):
            raise ScenarioError(f"feature {key!r} holds {kind or 'nothing'}, expected numbers")
        values = np.array(getattr(feature, kind).value, dtype=dtype)
        if cols is not None and len(values) != rows * cols:
            raise ScenarioError(f"feature {key!r} has {len(values)} values, expected {rows} x {cols}")
        if rows == 0 or len(values) % rows:
            raise ScenarioError(f"feature {key!r} has {len(values)} values, not a multiple of {rows}")
        return values.reshape(rows, -1)

    def text(self, key: str) -> str:
        """The first entry of a bytes feature, decoded; "" when absent."""
        feature = self._map.get(key)
        values = feature.bytes_list.value if feature is not None else []
        return values[0].decode("utf-8", errors="replace") if len(values) else ""


def _agents(features: _Features, num_slots: int) -> tuple[AgentTracks, np.ndarray, int]:
    """The tracks of the slots valid at some step, the kept slot indices (into the A slots) and the current step
    index (the number of past steps)."""
    lengths = [features.array(f"state/{p}/x", num_slots).shape[1] for p in _PERIODS]
    col = {
        key: np.concatenate(
            [
                features.array(f"state/{p}/{key}", num_slots, np.int64 if key == "valid" else np.float32, cols=n)
                for p, n in zip(_PERIODS, lengths, strict=True)
            ],
            axis=1,
        )
        for key in _STATE_KEYS
    }
    current = lengths[0]
    valid = col["valid"] != 0
    keep = np.flatnonzero(valid.any(axis=1))
    if len(keep) == 0:
        raise ScenarioError("no agent is valid at any step")
    col = {key: values[keep] for key, values in col.items()}
    valid = valid[keep]
    size_step = box_size_step(valid, current)
    rows = np.arange(len(keep))
    types = features.array("state/type", num_slots).reshape(-1)[keep].astype(np.int64)
    agents = AgentTracks(
        ids=[str(i) for i in features.array("state/id", num_slots).reshape(-1)[keep].astype(np.int64).tolist()],
        types=AGENT_TYPES[np.clip(types, 0, len(AGENT_TYPES) - 1)],
        length=col["length"][rows, size_step],
        width=col["width"][rows, size_step],
        height=col["height"][rows, size_step],
        x=col["x"],
        y=col["y"],
        heading=col["bbox_yaw"],
        vx=col["velocity_x"],
        vy=col["velocity_y"],
        valid=valid,
    )
    return agents, keep, current


def _flags(features: _Features, key: str, num_slots: int) -> np.ndarray:
    """(A,) bool of a per-slot flag feature; all False when the feature is absent."""
    if key not in features:
        return np.zeros(num_slots, dtype=bool)
    return features.array(key, num_slots, np.int64).reshape(-1) > 0


def _road_map(features: _Features) -> tuple[MapBuilder, bool]:
    """A `MapBuilder` holding every roadgraph feature (in order of first sample), and whether every sample slot is
    used."""
    builder = MapBuilder()
    ids = features.array("roadgraph_samples/id", 1, np.int64).reshape(-1)
    num_samples = len(ids)
    if num_samples == 0:
        return builder, False
    xyz = features.array("roadgraph_samples/xyz", num_samples, cols=3)
    kinds = features.array("roadgraph_samples/type", num_samples, np.int64).reshape(-1)
    valid = features.array("roadgraph_samples/valid", num_samples, np.int64).reshape(-1) > 0
    xy, ids, kinds = xyz[valid, :2], ids[valid], kinds[valid]
    order = np.argsort(ids, kind="stable")  # each feature's samples together, in sample order
    unique, first, counts = np.unique(ids, return_index=True, return_counts=True)
    polylines = np.split(xy[order], np.cumsum(counts)[:-1])
    for k in np.argsort(first).tolist():
        feature_id, kind, points = int(unique[k]), int(kinds[first[k]]), polylines[k]
        if kind in _LANES:
            builder.add_lane(feature_id, points, lane_type=LANE_TYPES.get(kind, LaneType.UNKNOWN))
        elif kind in _ROAD_LINES:
            builder.add_road_line(feature_id, points, RoadLineType(kind - _ROAD_LINES.start))
        elif kind in _ROAD_EDGES:
            builder.add_road_edge(feature_id, points, RoadEdgeType(kind - _ROAD_EDGES.start))
        elif kind == _STOP_SIGN:
            builder.add_stop_sign(feature_id, points[0])
        elif kind == _CROSSWALK:
            builder.add_crosswalk(feature_id, points)
        elif kind in _AREAS:
            builder.add_area(feature_id, points, _AREAS[kind])
        else:
            builder.skipped[f"roadgraph type {kind}"] += 1
    return builder, bool(valid.all())


def _traffic_lights(
    features: _Features, index_of: dict[str, int], current: int, num_steps: int
) -> tuple[TrafficLights, int]:
    """`convert.lights_from_states` over every valid observation of `traffic_light_state/*`; a period the record
    lacks (`future` in the tutorial's feature description) is steps without observations."""
    spans = {"past": (0, current), "current": (current, 1), "future": (current + 1, num_steps - current - 1)}
    dtypes = {"step": np.int64, **_LIGHT_KEYS}
    parts = {key: [np.zeros(0, dtype)] for key, dtype in dtypes.items()}
    for period, (start, length) in spans.items():
        prefix = f"traffic_light_state/{period}"
        if length == 0 or f"{prefix}/valid" not in features:
            continue
        valid = features.array(f"{prefix}/valid", length, np.int64) > 0
        rows, cols = np.nonzero(valid)
        parts["step"].append(start + rows)
        for key, dtype in _LIGHT_KEYS.items():
            parts[key].append(features.array(f"{prefix}/{key}", length, dtype, cols=valid.shape[1])[rows, cols])
    step, state, lane_id, sx, sy = (np.concatenate(parts[key]) for key in dtypes)
    return lights_from_states(step, lane_id, state, sx, sy, np.ones(len(step), bool), index_of, num_steps)


def scenario_from_example(data: bytes, path: Path, record_index: int) -> Scenario:
    """Convert one serialized WOMD `tf.Example`, record `record_index` of the file `path` (see the module docstring).

    Raises:
        google.protobuf.message.DecodeError: `data` is not a `tf.Example`.
        ScenarioError: a feature is missing or misshapen, no single agent is flagged `is_sdc`, the map is empty.
    """
    features = _Features(data)
    num_slots = features.array("state/id", 1).shape[1]
    if num_slots == 0:
        raise ScenarioError("no agent slots: state/id is empty")
    agents, keep, current = _agents(features, num_slots)
    sdc = np.flatnonzero(_flags(features, "state/is_sdc", num_slots)[keep])
    if len(sdc) != 1:
        raise ScenarioError(f"{len(sdc)} valid agents are flagged state/is_sdc, expected 1")
    builder, full = _road_map(features)
    road = builder.build()
    if road.is_empty():
        raise ScenarioError("empty map: no lanes, lines, edges or areas in roadgraph_samples")
    lights, missing = _traffic_lights(features, road.lanes.index_of(), current, agents.num_steps)
    track_ids = [int(i) for i in agents.ids.tolist()]
    predict = np.flatnonzero(_flags(features, "state/tracks_to_predict", num_slots)[keep])
    difficulty = (
        features.array("state/difficulty_level", num_slots, np.int64).reshape(-1)[keep]
        if "state/difficulty_level" in features
        else np.zeros(len(keep), np.int64)
    )
    interest = np.flatnonzero(_flags(features, "state/objects_of_interest", num_slots)[keep])
    metadata = {
        "record_index": record_index,
        "tracks_to_predict": [{"track_id": track_ids[i], "difficulty": int(difficulty[i])} for i in predict.tolist()],
        "objects_of_interest": [track_ids[i] for i in interest.tolist()],
        "signals_without_lane": missing,
        "roadgraph_full": full,
    }
    if +builder.skipped:
        metadata["skipped_map_features"] = dict(+builder.skipped)
    return finish_scenario(
        path,
        scenario_id=features.text("scenario/id") or f"{path.name}#{record_index}",
        source=SOURCE,
        agents=agents,
        ego_index=int(sdc[0]),
        ego_rule=EgoRule.LOGGED,
        current_index=current,
        road_map=road,
        traffic_lights=lights,
        dt=DT,
        metadata=metadata,
    )

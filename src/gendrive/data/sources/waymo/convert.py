"""A decoded Waymo `Scenario` proto -> gendrive `Scenario`.

Mapping (field meanings from waymo-open-dataset scenario.proto / map.proto, see `womd.proto`):

- Tracks: every `Track` is an agent, id = the track id, `Track.ObjectType` VEHICLE/PEDESTRIAN/CYCLIST keep their
  value, UNSET and OTHER become `AgentType.OTHER`. States give position, heading, velocity and validity per step;
  the box size, which Waymo repeats per state, is taken at the current step (or at the first valid step when the
  agent is absent then). States are decoded straight from the record bytes through the `ScenarioTracks` view
  (`wire.decode_scalar_messages`: 2-2.6x faster than reading them from protobuf objects, same values). Steps are
  Waymo's 10 Hz grid (`timestamps_seconds` jitters by < 1 ms), `current_index` = `current_time_index`.
- Ego: `sdc_track_index` (the autonomous vehicle), `metadata["ego_rule"] = EgoRule.LOGGED`.
- Lanes: `LaneCenter` polyline = centerline; `exit_lanes` = successors, `entry_lanes` = predecessors,
  `left_neighbors`/`right_neighbors` = neighbours (Waymo lists only same-direction neighbours); speed limit mph ->
  m/s (0 = unknown -> NaN); TYPE_FREEWAY and TYPE_SURFACE_STREET -> VEHICLE, TYPE_BIKE_LANE -> BIKE; `interpolating`
  lanes (which connect two other lanes, mostly inside junctions) -> `is_connector` and `is_intersection`. Lane
  boundaries are left empty: Waymo gives them as index ranges into separate road lines, not as polylines. Lanes of
  fewer than two points are dropped (counted in `metadata["dropped_lanes"]`) with the references to them.
- Road lines and road edges keep Waymo's type numbers (`RoadLineType`, `RoadEdgeType` follow them); crosswalks are
  crosswalk polygons, speed bumps and driveways `AreaType.SPEED_BUMP` / `AreaType.DRIVEWAY` areas; stop signs are
  points with the lanes they control.
- Traffic lights: `dynamic_map_states[t].lane_states` give, per step, the state of each controlled lane; Waymo's nine
  states fold into `SignalState` as documented there; the stop point is the first one reported for the lane.
  States of lanes missing from the map are dropped (counted in `metadata["signals_without_lane"]`).
- `tracks_to_predict` (track ids with difficulty) and `objects_of_interest` (track ids) go to metadata.
- Drivable area derived from the lanes and route matched from the ego's logged future (`assemble.finish_scenario`).
"""

from __future__ import annotations

from itertools import chain
from pathlib import Path

import numpy as np

from gendrive.data.errors import ScenarioError
from gendrive.data.roadmap import (
    AreaType,
    Lanes,
    LaneType,
    MapAreas,
    MapLines,
    MapPoints,
    RoadMap,
    TrafficLights,
)
from gendrive.data.scenario import AgentTracks, AgentType, Scenario
from gendrive.data.sources.assemble import EgoRule, finish_scenario, graph_from_ids, signal_state
from gendrive.data.sources.waymo.schema import POOL, ScenarioTracks
from gendrive.data.sources.waymo.schema import Scenario as ScenarioProto
from gendrive.data.sources.waymo.wire import decode_scalar_messages

SOURCE = "womd"
DT = 0.1  # [s] WOMD's step
MPH_TO_MS = 0.44704

# Track.ObjectType -> AgentType: UNSET, VEHICLE, PEDESTRIAN, CYCLIST, OTHER
AGENT_TYPES = np.array([AgentType.OTHER, AgentType.VEHICLE, AgentType.PEDESTRIAN, AgentType.CYCLIST, AgentType.OTHER])
# LaneCenter.LaneType -> LaneType: UNDEFINED, FREEWAY, SURFACE_STREET, BIKE_LANE
LANE_TYPES = {0: LaneType.UNKNOWN, 1: LaneType.VEHICLE, 2: LaneType.VEHICLE, 3: LaneType.BIKE}
# TrafficSignalLaneState.State number -> SignalState, by the state names (`assemble.signal_state` folds them)
_STATE_ENUM = POOL.FindEnumTypeByName("gendrive.womd.TrafficSignalLaneState.State")
_SIGNAL_STATES = np.zeros(max(v.number for v in _STATE_ENUM.values) + 1, dtype=np.int8)
for _value in _STATE_ENUM.values:
    _SIGNAL_STATES[_value.number] = signal_state(_value.name)
_AREA_KINDS = {"speed_bump": AreaType.SPEED_BUMP, "driveway": AreaType.DRIVEWAY}
# ObjectState field numbers and wire types (womd.proto)
_STATE_NUMBERS = {
    "center_x": 2,
    "center_y": 3,
    "length": 5,
    "width": 6,
    "height": 7,
    "heading": 8,
    "velocity_x": 9,
    "velocity_y": 10,
    "valid": 11,
}
_STATE_FIELDS = {2: "<f8", 3: "<f8", 5: "<f4", 6: "<f4", 7: "<f4", 8: "<f4", 9: "<f4", 10: "<f4", 11: "bool"}


def _xy(points) -> np.ndarray:
    """(n, 2) float64 from a repeated `MapPoint`."""
    return np.array([(p.x, p.y) for p in points], dtype=np.float64).reshape(-1, 2)


def box_size_step(valid: np.ndarray, current: int) -> np.ndarray:
    """The step whose box size each agent keeps (Waymo repeats the size per step): the current step, or the first
    valid step of an agent absent then.

    Args:
        valid: (A, T) bool.
        current: the current step index.

    Returns:
        (A,) int64 step indices.
    """
    now = valid[:, min(max(current, 0), valid.shape[1] - 1)]
    return np.where(now, current, np.argmax(valid, axis=1))


def agent_tracks(proto, data: bytes) -> AgentTracks:
    """The (A, T) tracks of a `Scenario` proto, the states decoded from the record bytes `data` in vectorised passes
    (`wire.decode_scalar_messages`); raises `ScenarioError` when tracks disagree on T or a state is corrupt."""
    num_steps = len(proto.timestamps_seconds)
    view = ScenarioTracks.FromString(data)
    counts = np.array([len(t.states) for t in view.tracks], dtype=np.int64)
    if np.any(counts != num_steps):
        raise ScenarioError(f"tracks have {sorted(set(counts.tolist()))} states but there are {num_steps} timestamps")
    num_agents = len(counts)
    try:
        values, _ = decode_scalar_messages(list(chain.from_iterable(t.states for t in view.tracks)), _STATE_FIELDS)
    except ValueError as exc:
        raise ScenarioError(f"corrupt track state: {exc}") from exc
    col = {name: values[number].reshape(num_agents, num_steps) for name, number in _STATE_NUMBERS.items()}
    valid = col["valid"]
    size_step = box_size_step(valid, int(proto.current_time_index))
    rows = np.arange(num_agents)
    types = np.array([t.object_type for t in proto.tracks], dtype=np.int64)
    return AgentTracks(
        ids=[str(t.id) for t in proto.tracks],
        types=AGENT_TYPES[np.clip(types, 0, len(AGENT_TYPES) - 1)],
        length=col["length"][rows, size_step],
        width=col["width"][rows, size_step],
        height=col["height"][rows, size_step],
        x=col["center_x"],
        y=col["center_y"],
        heading=col["heading"],
        vx=col["velocity_x"],
        vy=col["velocity_y"],
        valid=valid,
    )


def road_map(proto) -> tuple[RoadMap, dict[str, int], dict[str, int]]:
    """The map of a `Scenario` proto (no drivable area yet), the lane index of every kept lane feature id (as a
    string), and drop counts."""
    lanes, lines, edges, signs, crosswalks, areas = [], [], [], [], [], []
    dropped = 0
    for feature in proto.map_features:
        kind = feature.WhichOneof("feature_data")
        if kind == "lane":
            points = _xy(feature.lane.polyline)
            if len(points) < 2:
                dropped += 1
                continue
            lanes.append((feature.id, feature.lane, points))
        elif kind in ("road_line", "road_edge"):
            data = getattr(feature, kind)
            (lines if kind == "road_line" else edges).append((feature.id, data.type, _xy(data.polyline)))
        elif kind == "stop_sign":
            signs.append((feature.id, feature.stop_sign))
        elif kind == "crosswalk":
            crosswalks.append((feature.id, _xy(feature.crosswalk.polygon)))
        elif kind in _AREA_KINDS:
            areas.append((feature.id, _AREA_KINDS[kind], _xy(getattr(feature, kind).polygon)))
    index_of = {str(fid): i for i, (fid, _, _) in enumerate(lanes)}
    lane_protos = [lane for _, lane, _ in lanes]
    speed = np.array([lane.speed_limit_mph for lane in lane_protos], dtype=np.float64) * MPH_TO_MS
    interpolating = np.array([lane.interpolating for lane in lane_protos], dtype=bool)
    lane_set = Lanes.build(
        ids=list(index_of),
        centerlines=[points for _, _, points in lanes],
        speed_limit=np.where(speed > 0, speed, np.nan),
        lane_type=[LANE_TYPES.get(lane.type, LaneType.UNKNOWN) for lane in lane_protos],
        is_intersection=interpolating,
        is_connector=interpolating,
        successors=graph_from_ids([list(lane.exit_lanes) for lane in lane_protos], index_of),
        predecessors=graph_from_ids([list(lane.entry_lanes) for lane in lane_protos], index_of),
        left_neighbors=graph_from_ids([[n.feature_id for n in lane.left_neighbors] for lane in lane_protos], index_of),
        right_neighbors=graph_from_ids(
            [[n.feature_id for n in lane.right_neighbors] for lane in lane_protos], index_of
        ),
    )
    polygons = [(fid, ring) for fid, ring in crosswalks if len(ring) >= 3]
    area_list = [(fid, kind, ring) for fid, kind, ring in areas if len(ring) >= 3]
    road = RoadMap(
        lanes=lane_set,
        road_lines=MapLines.build([str(f) for f, _, _ in lines], [p for _, _, p in lines], [k for _, k, _ in lines]),
        road_edges=MapLines.build([str(f) for f, _, _ in edges], [p for _, _, p in edges], [k for _, k, _ in edges]),
        crosswalks=MapAreas.build([str(f) for f, _ in polygons], [r for _, r in polygons]),
        areas=MapAreas.build(
            [str(f) for f, _, _ in area_list], [r for _, _, r in area_list], [k for _, k, _ in area_list]
        ),
        stop_signs=MapPoints(
            ids=[str(f) for f, _ in signs],
            xy=np.array([(s.position.x, s.position.y) for _, s in signs], dtype=np.float64).reshape(-1, 2),
            lanes=graph_from_ids([list(s.lane) for _, s in signs], index_of),
        ),
    )
    drops = {"dropped_lanes": dropped, "dropped_crosswalks": len(crosswalks) - len(polygons)}
    return road, index_of, drops


def traffic_lights(proto, index_of: dict[str, int], num_steps: int) -> tuple[TrafficLights, int]:
    """Per-lane signal states over the steps, and how many lane states named a lane missing from the map."""
    entries = [
        (step, ls.lane, ls.state, ls.stop_point.x, ls.stop_point.y, ls.HasField("stop_point"))
        for step, dyn in enumerate(proto.dynamic_map_states[:num_steps])
        for ls in dyn.lane_states
    ]
    if not entries:
        return TrafficLights.empty(num_steps), 0
    return lights_from_states(*(np.array(col) for col in zip(*entries, strict=True)), index_of, num_steps)


def lights_from_states(
    step: np.ndarray,
    lane_id: np.ndarray,
    state: np.ndarray,
    sx: np.ndarray,
    sy: np.ndarray,
    has_stop: np.ndarray,
    index_of: dict[str, int],
    num_steps: int,
) -> tuple[TrafficLights, int]:
    """Per-lane signal states from S observations of a lane's signal at a step (both WOMD flavours give these).

    Args:
        step: (S,) int step index of each observation.
        lane_id: (S,) Waymo feature id of the controlled lane.
        state: (S,) int `TrafficSignalLaneState.State` number.
        sx, sy: (S,) stop point [m]; has_stop: (S,) bool, whether the observation gives one.
        index_of: lane feature id (as a string) -> lane index.
        num_steps: T.

    Returns:
        the lights (the stop point is the first one reported per lane) and how many observations named a lane
        missing from the map (dropped).
    """
    known = np.array([str(i) in index_of for i in lane_id.tolist()], dtype=bool)
    missing = int(np.sum(~known))
    step, lane_id, state, sx, sy, has_stop = (a[known] for a in (step, lane_id, state, sx, sy, has_stop))
    lanes, first, row = np.unique(lane_id, return_index=True, return_inverse=True)
    states = np.zeros((len(lanes), num_steps), dtype=np.int8)
    states[row, step] = _SIGNAL_STATES[np.clip(state, 0, len(_SIGNAL_STATES) - 1)]
    stop = np.where(has_stop[first][:, None], np.stack([sx[first], sy[first]], axis=-1), np.nan)
    lane_index = np.array([index_of[str(i)] for i in lanes.tolist()], dtype=np.int64)
    return TrafficLights(lane_index=lane_index, state=states, stop_point=stop), missing


def scenario_from_record(data: bytes, path: Path, record_index: int) -> Scenario:
    """Convert one serialized Waymo `Scenario`, record `record_index` of the file `path`.

    Raises:
        google.protobuf.message.DecodeError: `data` is not a `Scenario`.
        ScenarioError: inconsistent or empty content (no tracks, bad sdc index, empty map, ...). The empty map is
            checked here, not only by `read_item`, so that it is listed with the file's other bad records.
    """
    proto = ScenarioProto.FromString(data)
    if not proto.tracks:
        raise ScenarioError("no tracks")
    agents = agent_tracks(proto, data)
    ego = int(proto.sdc_track_index)
    if not 0 <= ego < agents.num_agents:
        raise ScenarioError(f"sdc_track_index {ego} outside the {agents.num_agents} tracks")
    road, index_of, drops = road_map(proto)
    if road.is_empty():
        raise ScenarioError("empty map: no lanes, lines, edges or areas")
    lights, missing = traffic_lights(proto, index_of, agents.num_steps)
    track_ids = [int(t.id) for t in proto.tracks]
    return finish_scenario(
        path,
        scenario_id=proto.scenario_id or f"{path.name}#{record_index}",
        source=SOURCE,
        agents=agents,
        ego_index=ego,
        ego_rule=EgoRule.LOGGED,
        current_index=int(proto.current_time_index),
        road_map=road,
        traffic_lights=lights,
        dt=DT,
        metadata={
            "record_index": record_index,
            "tracks_to_predict": [
                {"track_id": track_ids[r.track_index], "difficulty": int(r.difficulty)}
                for r in proto.tracks_to_predict
                if 0 <= r.track_index < len(track_ids)
            ],
            "objects_of_interest": [int(i) for i in proto.objects_of_interest],
            "signals_without_lane": missing,
            **drops,
        },
    )

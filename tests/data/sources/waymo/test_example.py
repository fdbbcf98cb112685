"""WOMD's tf.Example flavour: Waymo's own `motion_data_one_example.tfrecord`, the same reading of a Scenario-proto
scene re-encoded as a tf.Example, and broken records."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from tests.conftest import shared_data
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.data import ReadError, SignalState, read_scenarios
from gendrive.data.convert import convert
from gendrive.data.sources.assemble import EgoRule
from gendrive.data.sources.waymo.schema import Example
from gendrive.data.sources.waymo.schema import Scenario as ScenarioProto
from gendrive.data.sources.waymo.tfrecord import Record, iter_records, write_records

FOLDER = "womd_official_tfrecord"
EXAMPLE_FILE = "motion_data_one_example.tfrecord"
SCENARIO_FILE = "motion_data_one_scenario.tfrecord"
_PERIODS = ("past", "current", "future")


def _payload(name: str) -> bytes:
    (record,) = list(iter_records(shared_data(FOLDER) / name))
    assert isinstance(record, Record)
    return record.data


def _raw(data: bytes) -> dict[str, np.ndarray]:
    """Every numeric feature of a tf.Example as a flat array, decoded directly with protobuf."""
    features = Example.FromString(data).features.feature
    return {
        key: np.array(getattr(f, f.WhichOneof("kind")).value)
        for key, f in features.items()
        if f.WhichOneof("kind") != "bytes_list"
    }


def _steps(raw: dict[str, np.ndarray], key: str, slots: int = 128) -> np.ndarray:
    """(slots, T) `state/{past,current,future}/key` side by side."""
    return np.concatenate([raw[f"state/{p}/{key}"].reshape(slots, -1) for p in _PERIODS], axis=1)


@pytest.fixture(scope="module")
def real():
    """The real tf.Example scene and its raw features."""
    path = shared_data(FOLDER) / EXAMPLE_FILE
    (scenario,) = list(read_scenarios(path))
    return scenario, _raw(_payload(EXAMPLE_FILE))


def test_real_example_reads_into_a_plausible_scenario(real):
    scenario, raw = real
    assert scenario.scenario_id == "a3bb37c25ce56418" and scenario.source == "womd"
    assert scenario.num_steps == 91 and scenario.current_index == 10 and scenario.dt == pytest.approx(0.1)
    assert scenario.num_agents == int(_steps(raw, "valid").any(axis=1).sum()) == 128  # the scene fills every slot
    assert scenario.metadata["ego_rule"] == EgoRule.LOGGED
    assert scenario.ego_id == str(int(raw["state/id"][raw["state/is_sdc"] == 1][0])) == "336"
    ego = scenario.ego_index
    assert scenario.agents.valid[ego].all()
    ego_xy = scenario.agents.xy[ego]
    assert np.linalg.norm(np.diff(ego_xy, axis=0), axis=1).sum() > 50.0  # the ego drives 63 m
    counts = scenario.map.counts()
    assert counts["lanes"] > 100 and counts["road_edges"] > 30 and counts["road_lines"] > 50
    assert len(scenario.map.drivable_areas) > 0 and len(scenario.route) > 0
    assert scenario.metadata["roadgraph_full"] is True  # all 20000 samples used: the map is cut off
    assert len(scenario.traffic_lights) > 0
    assert np.isin(scenario.traffic_lights.state, [s.value for s in SignalState]).all()
    assert (scenario.traffic_lights.state == SignalState.GREEN).any()
    predicted = [t["track_id"] for t in scenario.metadata["tracks_to_predict"]]
    assert predicted == raw["state/id"][raw["state/tracks_to_predict"] == 1].astype(int).tolist()
    assert scenario.metadata["objects_of_interest"] == [7, 333]


def test_real_example_tracks_are_the_raw_states(real):
    scenario, raw = real
    slot_of = {str(int(i)): s for s, i in enumerate(raw["state/id"])}
    slots = np.array([slot_of[i] for i in scenario.agents.ids.tolist()])
    valid = _steps(raw, "valid")[slots] == 1
    np.testing.assert_array_equal(scenario.agents.valid, valid)
    for name, key in (("x", "x"), ("y", "y"), ("vx", "velocity_x"), ("vy", "velocity_y")):
        np.testing.assert_array_equal(getattr(scenario.agents, name)[valid], _steps(raw, key)[slots][valid])
    turn = np.angle(np.exp(1j * (scenario.agents.heading - _steps(raw, "bbox_yaw")[slots])))[valid]
    np.testing.assert_allclose(turn, 0.0, atol=1e-6)
    types = raw["state/type"][slots].astype(int)
    np.testing.assert_array_equal(scenario.agents.types, types)  # vehicle, pedestrian, cyclist keep their numbers
    now = valid[:, 10]  # the box size is the current step's (the first valid one's for agents absent then)
    np.testing.assert_allclose(scenario.agents.length[now], _steps(raw, "length")[slots, 10][now], rtol=1e-6)
    first = np.argmax(valid, axis=1)
    later = _steps(raw, "width")[slots, first]
    np.testing.assert_allclose(scenario.agents.width[~now], later[~now], rtol=1e-6)


def test_road_edges_are_the_sampled_points_in_order(real):
    scenario, raw = real
    xy, ids, kinds = (
        raw["roadgraph_samples/xyz"].reshape(-1, 3)[:, :2],
        raw["roadgraph_samples/id"],
        raw["roadgraph_samples/type"],
    )
    edges = scenario.map.road_edges
    assert sorted(edges.ids.tolist()) == sorted(str(i) for i in np.unique(ids[(kinds >= 14) & (kinds <= 16)]))
    for k, edge_id in enumerate(edges.ids.tolist()):
        mine = ids == int(edge_id)
        np.testing.assert_array_equal(edges.polylines[k], xy[mine])
        assert edges.kinds[k] == kinds[mine][0] - 14  # 15 boundary -> RoadEdgeType.BOUNDARY, 16 median -> MEDIAN
    assert set(edges.kinds.tolist()) == {1, 2}


def test_lanes_get_successors_where_their_ends_meet(real):
    scenario, _ = real
    lanes = scenario.map.lanes
    pairs = [(a, int(b)) for a in range(len(lanes)) for b in lanes.successors[a]]
    assert len(pairs) > len(lanes) // 2
    for a, b in pairs:
        assert np.linalg.norm(lanes.centerlines[a][-1] - lanes.centerlines[b][0]) <= 0.5
        assert a in lanes.predecessors[b]


# ------------------------------------------------------------------------- the same scene in both flavours


def _example_from_scenario(proto, slots: int = 128, lights: int = 16) -> bytes:
    """A Scenario proto re-encoded as WOMD's tf.Example (keys, shapes and type numbers as the `example` module
    documents), agent slots padded with -1 as Waymo pads them."""
    example = Example()

    def put(key: str, values, kind: str = "float_list") -> None:
        getattr(example.features.feature[key], kind).value.extend(np.asarray(values).reshape(-1).tolist())

    num_tracks, current = len(proto.tracks), proto.current_time_index
    names = ("center_x", "center_y", "heading", "velocity_x", "velocity_y", "length", "width", "height", "valid")
    keys = ("x", "y", "bbox_yaw", "velocity_x", "velocity_y", "length", "width", "height", "valid")
    table = np.full((len(names), slots, len(proto.timestamps_seconds)), -1.0)
    table[-1] = 0
    table[:, :num_tracks] = np.array([[[getattr(s, n) for s in t.states] for t in proto.tracks] for n in names])
    for key, values in zip(keys, table, strict=True):
        kind = "int64_list" if key == "valid" else "float_list"
        for period, part in zip(_PERIODS, np.split(values, [current, current + 1], axis=1), strict=True):
            put(f"state/{period}/{key}", part.astype(np.int64) if kind == "int64_list" else part, kind)

    def per_slot(values) -> np.ndarray:
        out = np.full(slots, -1.0)
        out[:num_tracks] = values
        return out

    put("state/id", per_slot([t.id for t in proto.tracks]))
    put("state/type", per_slot([t.object_type for t in proto.tracks]))
    flags = np.zeros((3, slots), np.int64)
    flags[0, proto.sdc_track_index] = 1
    flags[1, [r.track_index for r in proto.tracks_to_predict]] = 1
    flags[2, [[t.id for t in proto.tracks].index(i) for i in proto.objects_of_interest]] = 1
    for key, row in zip(("is_sdc", "tracks_to_predict", "objects_of_interest"), flags, strict=True):
        put(f"state/{key}", row, "int64_list")
    difficulty = np.zeros(slots, np.int64)
    difficulty[[r.track_index for r in proto.tracks_to_predict]] = [r.difficulty for r in proto.tracks_to_predict]
    put("state/difficulty_level", difficulty, "int64_list")
    samples = []  # (id, type, points)
    for f in proto.map_features:
        kind = f.WhichOneof("feature_data")
        base, data = {"lane": 0, "road_line": 5, "road_edge": 14}.get(kind), getattr(f, kind)
        if base is not None:
            samples.append((f.id, base + data.type, data.polyline))
        elif kind == "stop_sign":
            samples.append((f.id, 17, [data.position]))
        else:
            samples.append((f.id, {"crosswalk": 18, "speed_bump": 19, "driveway": 20}[kind], data.polygon))
    put("roadgraph_samples/xyz", [(p.x, p.y, p.z) for _, _, points in samples for p in points])
    for key, column in (("id", 0), ("type", 1)):
        put(f"roadgraph_samples/{key}", [s[column] for s in samples for _ in s[2]], "int64_list")
    put("roadgraph_samples/valid", np.ones(sum(len(s[2]) for s in samples), np.int64), "int64_list")
    signal = np.zeros((5, len(proto.timestamps_seconds), lights))
    for step, dyn in enumerate(proto.dynamic_map_states):
        for k, ls in enumerate(dyn.lane_states):
            signal[:, step, k] = (ls.state, ls.stop_point.x, ls.stop_point.y, ls.lane, 1)
    for key, values in zip(("state", "x", "y", "id", "valid"), signal, strict=True):
        kind = "float_list" if key in ("x", "y") else "int64_list"
        for period, part in zip(_PERIODS, np.split(values, [current, current + 1]), strict=True):
            put(f"traffic_light_state/{period}/{key}", part if kind == "float_list" else part.astype(np.int64), kind)
    example.features.feature["scenario/id"].bytes_list.value.append(proto.scenario_id.encode())
    return example.SerializeToString()


@pytest.fixture(scope="module")
def both_flavours(tmp_path_factory):
    """The same real scene read from its Scenario proto and from its tf.Example re-encoding."""
    proto = ScenarioProto.FromString(_payload(SCENARIO_FILE))
    path = tmp_path_factory.mktemp("flavours") / "motion_data_reencoded.tfrecord"
    write_records(path, [_example_from_scenario(proto)])
    (from_proto,) = list(read_scenarios(shared_data(FOLDER) / SCENARIO_FILE))
    (from_example,) = list(read_scenarios(path))
    return from_proto, from_example


def test_both_flavours_give_the_same_agents_and_ego(both_flavours):
    a, b = both_flavours
    assert b.scenario_id == a.scenario_id and b.num_agents == a.num_agents < 128  # padding slots dropped
    assert b.ego_id == a.ego_id and b.ego_index == a.ego_index and b.current_index == a.current_index
    np.testing.assert_array_equal(b.agents.ids, a.agents.ids)
    np.testing.assert_array_equal(b.agents.types, a.agents.types)
    np.testing.assert_array_equal(b.agents.valid, a.agents.valid)
    np.testing.assert_allclose(b.agents.xy, a.agents.xy, atol=1e-3)  # float32 in the tf.Example
    np.testing.assert_allclose(b.agents.length, a.agents.length)
    ego = a.ego_index
    np.testing.assert_allclose(b.agents.xy[ego][b.agents.valid[ego]], a.agents.xy[ego][a.agents.valid[ego]], atol=1e-3)
    by_track = sorted(a.metadata["tracks_to_predict"], key=lambda t: t["track_id"])  # the tf.Example: slot order
    assert b.metadata["tracks_to_predict"] == by_track and any(t["difficulty"] for t in by_track)
    assert sorted(b.metadata["objects_of_interest"]) == sorted(a.metadata["objects_of_interest"])


def test_both_flavours_give_the_same_map_elements_and_lights(both_flavours):
    a, b = both_flavours
    counts_a, counts_b = a.map.counts(), b.map.counts()
    # the tf.Example has no interpolating flag: Waymo's junction connectors are plain lanes there
    assert counts_b["lanes"] == counts_a["lanes"] + counts_a["lane_connectors"]
    for key in ("road_edges", "crosswalks", "stop_signs", "speed_bumps", "driveways"):
        assert counts_b.get(key, 0) == counts_a.get(key, 0), key
    for name in ("road_lines", "road_edges"):
        lines_a, lines_b = getattr(a.map, name), getattr(b.map, name)
        long = np.flatnonzero(lines_a.polylines.sizes >= 2)  # the Scenario reader keeps 1-point lines, MapBuilder not
        np.testing.assert_array_equal(lines_b.ids, lines_a.ids[long])
        np.testing.assert_array_equal(lines_b.kinds, lines_a.kinds[long])
        np.testing.assert_allclose(lines_b.polylines.points, lines_a.polylines.take(long).points, atol=1e-3)
    np.testing.assert_array_equal(b.map.lanes.ids, a.map.lanes.ids)
    np.testing.assert_array_equal(b.map.lanes.lane_type, a.map.lanes.lane_type)
    stated = {(i, int(j)) for i in range(len(a.map.lanes)) for j in a.map.lanes.successors[i]}
    inferred = {(i, int(j)) for i in range(len(b.map.lanes)) for j in b.map.lanes.successors[i]}
    assert inferred == stated and len(stated) > 100  # on this scene endpoint proximity finds Waymo's exact graph
    lanes_a, lanes_b = a.map.lanes.ids[a.traffic_lights.lane_index], b.map.lanes.ids[b.traffic_lights.lane_index]
    np.testing.assert_array_equal(lanes_b, lanes_a)
    np.testing.assert_array_equal(b.traffic_lights.state, a.traffic_lights.state)
    assert len(b.route) > 0
    np.testing.assert_array_equal(b.route.lane_indices, a.route.lane_indices)


# ------------------------------------------------------------------------------------------------ bad input


def _read_all(path: Path) -> tuple[list, list[ReadError]]:
    failures: list[ReadError] = []
    return list(read_scenarios(path, on_error=failures.append)), failures


def test_a_truncated_copy_is_a_read_error_naming_the_file(tmp_path):
    path = tmp_path / "motion_data_cut.tfrecord"
    path.write_bytes((shared_data(FOLDER) / EXAMPLE_FILE).read_bytes()[:500_000])
    scenarios, failures = _read_all(path)
    assert scenarios == [] and len(failures) == 1
    assert failures[0].path == str(path) and "truncated record" in failures[0].reason


def _edited(tmp_path: Path, edit) -> Path:
    """A file of an edited copy of the real tf.Example, then the intact one."""
    example = Example.FromString(_payload(EXAMPLE_FILE))
    edit(example.features.feature)
    path = tmp_path / "edited.tfrecord"
    write_records(path, [example.SerializeToString(), _payload(EXAMPLE_FILE)])
    return path


def _clear_sdc(features) -> None:
    features["state/is_sdc"].int64_list.value[:] = [0] * 128


@pytest.mark.parametrize(
    ("edit", "reason"),
    [
        (lambda f: f.pop("state/past/x"), "no 'state/past/x' feature"),
        (lambda f: f["state/future/y"].float_list.value.pop(), "'state/future/y' has 10239 values, expected 128 x 80"),
        (lambda f: f["roadgraph_samples/type"].int64_list.value.pop(), "'roadgraph_samples/type' has 19999 values"),
        (_clear_sdc, "0 valid agents are flagged state/is_sdc"),
        (lambda f: f.pop("roadgraph_samples/valid"), "no 'roadgraph_samples/valid' feature"),
    ],
)
def test_bad_content_is_reported_per_record(tmp_path, edit, reason):
    scenarios, failures = _read_all(_edited(tmp_path, edit))
    assert len(scenarios) == 1  # the intact second record
    assert len(failures) == 1 and "record 0" in failures[0].reason and reason in failures[0].reason
    assert "1 of 2 records" in failures[0].reason


def test_a_garbage_record_after_a_tf_example_is_reported_as_not_a_tf_example(tmp_path):
    path = tmp_path / "mixed.tfrecord"
    write_records(path, [_payload(EXAMPLE_FILE), b"\xff\xff\xff not a protobuf"])
    scenarios, failures = _read_all(path)
    assert len(scenarios) == 1
    assert len(failures) == 1 and "record 1" in failures[0].reason and "not a WOMD tf.Example" in failures[0].reason


# ---------------------------------------------------------------------------------------------- commands


def test_data_info_and_convert_read_the_whole_folder(tmp_path):
    folder = shared_data(FOLDER)
    result = CliRunner().invoke(app, ["data", "info", str(folder), "--json"])
    assert result.exit_code == 0, result.output
    lines = [json.loads(line) for line in result.stdout.splitlines()]
    assert [x for x in lines if "error" in x] == []
    assert "a3bb37c25ce56418" in {x["scenario_id"] for x in lines}
    summary = convert([folder], tmp_path / "out", workers=1)
    assert (summary.items_read, summary.items_written, summary.items_failed) == (3, 3, 0)
    assert summary.scenarios_written == 3 and (tmp_path / "out" / "failures.jsonl").read_text().strip() == ""

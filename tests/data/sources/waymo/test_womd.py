"""The `womd` source on Waymo's own test records, and on broken copies of them."""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from tests.conftest import shared_data

from gendrive.data import ReadError, SignalState, read_scenarios
from gendrive.data.sources import get_source
from gendrive.data.sources.assemble import EgoRule
from gendrive.data.sources.waymo.schema import Scenario as ScenarioProto
from gendrive.data.sources.waymo.tfrecord import Record, iter_records, write_records

SCENARIO_FILES = ("motion_data_one_scenario.tfrecord", "womd_scenario_input.tfrecord")
EXAMPLE_FILE = "motion_data_one_example.tfrecord"


def _raw(path: Path):
    """The single Scenario proto of a real file, decoded directly with protobuf."""
    (record,) = list(iter_records(path))
    assert isinstance(record, Record)
    return ScenarioProto.FromString(record.data)


@pytest.fixture(params=SCENARIO_FILES)
def real_file(request) -> Path:
    return shared_data("womd_official_tfrecord") / request.param


def test_real_scenario_matches_the_raw_proto(real_file):
    raw = _raw(real_file)
    (scenario,) = list(read_scenarios(real_file))
    assert scenario.scenario_id == raw.scenario_id
    assert scenario.num_agents == len(raw.tracks)
    assert scenario.num_steps == len(raw.timestamps_seconds) == 91
    assert scenario.current_index == raw.current_time_index == 10
    assert scenario.ego_index == raw.sdc_track_index
    assert scenario.ego_id == str(raw.tracks[raw.sdc_track_index].id)
    assert scenario.metadata["ego_rule"] == EgoRule.LOGGED
    for a, track in enumerate(raw.tracks):
        assert scenario.agents.ids[a] == str(track.id)
        valid = np.array([s.valid for s in track.states])
        np.testing.assert_array_equal(scenario.agents.valid[a], valid)
        x = np.array([s.center_x for s in track.states])
        heading = np.array([s.heading for s in track.states])
        np.testing.assert_array_equal(scenario.agents.x[a][valid], x[valid])
        turn = np.angle(np.exp(1j * (scenario.agents.heading[a][valid] - heading[valid])))
        np.testing.assert_allclose(turn, 0.0, atol=1e-6)


def test_real_map_counts_match_the_raw_features(real_file):
    raw = _raw(real_file)
    kinds = Counter(f.WhichOneof("feature_data") for f in raw.map_features)
    (scenario,) = list(read_scenarios(real_file))
    counts = scenario.map.counts()
    short = sum(f.HasField("lane") and len(f.lane.polyline) < 2 for f in raw.map_features)
    assert scenario.metadata["dropped_lanes"] == short
    assert counts["lanes"] + counts["lane_connectors"] == kinds["lane"] - short
    assert counts["road_lines"] == kinds["road_line"]
    assert counts["road_edges"] == kinds["road_edge"]
    assert counts["crosswalks"] == kinds["crosswalk"]
    assert counts["stop_signs"] == kinds["stop_sign"]
    assert counts.get("speed_bumps", 0) == kinds["speed_bump"]
    assert counts.get("driveways", 0) == kinds["driveway"]
    lane_ids = scenario.map.lanes.index_of()
    for feature in raw.map_features:
        if feature.HasField("lane") and len(feature.lane.polyline) >= 2:
            i = lane_ids[str(feature.id)]
            successors = {scenario.map.lanes.ids[j] for j in scenario.map.lanes.successors[i]}
            assert successors == {str(e) for e in feature.lane.exit_lanes if str(e) in lane_ids}
            if feature.lane.speed_limit_mph > 0:
                assert math.isclose(
                    scenario.map.lanes.speed_limit[i], feature.lane.speed_limit_mph * 0.44704, rel_tol=1e-6
                )


def test_route_is_matched_where_the_ego_drives_along_lanes(real_file):
    (scenario,) = list(read_scenarios(real_file))
    ego_path = np.linalg.norm(
        np.diff(scenario.agents.xy[scenario.ego_index][scenario.agents.valid[scenario.ego_index]], axis=0), axis=1
    ).sum()
    if ego_path > 5.0:
        assert len(scenario.route) > 0


def test_traffic_lights_fold_waymo_states():
    path = shared_data("womd_official_tfrecord") / "motion_data_one_scenario.tfrecord"
    raw = _raw(path)
    (scenario,) = list(read_scenarios(path))
    lights = scenario.traffic_lights
    lane_ids = scenario.map.lanes.ids
    fold = {0: SignalState.UNKNOWN, 1: SignalState.RED, 4: SignalState.RED, 3: SignalState.GREEN, 6: SignalState.GREEN}
    checked = 0
    for step, dyn in enumerate(raw.dynamic_map_states):
        for ls in dyn.lane_states:
            row = np.flatnonzero(lane_ids[lights.lane_index] == str(ls.lane))
            assert len(row) == 1
            if ls.state in fold:
                assert lights.state[row[0], step] == fold[ls.state]
                checked += 1
    assert checked > 100


def test_tracks_to_predict_and_objects_of_interest_are_kept():
    path = shared_data("womd_official_tfrecord") / "womd_scenario_input.tfrecord"
    raw = _raw(path)
    (scenario,) = list(read_scenarios(path))
    assert [t["track_id"] for t in scenario.metadata["tracks_to_predict"]] == [
        raw.tracks[r.track_index].id for r in raw.tracks_to_predict
    ]
    assert scenario.metadata["objects_of_interest"] == list(raw.objects_of_interest) == [625, 2694]


def test_the_folder_reads_all_three_files_both_flavours():
    path = shared_data("womd_official_tfrecord")
    assert get_source("womd").claims(path / EXAMPLE_FILE)
    failures = []
    scenarios = list(read_scenarios(path, on_error=failures.append))
    assert failures == []
    assert sorted(Path(s.metadata["source_file"]).name for s in scenarios) == sorted((*SCENARIO_FILES, EXAMPLE_FILE))


# ------------------------------------------------------------------------------------------------ bad input


def _real_payload() -> bytes:
    (record,) = list(iter_records(shared_data("womd_official_tfrecord") / SCENARIO_FILES[0]))
    return record.data


def _read_all(path: Path) -> tuple[list, list[ReadError]]:
    failures: list[ReadError] = []
    return list(read_scenarios(path, on_error=failures.append)), failures


def test_a_bad_record_is_reported_and_the_good_ones_still_yielded(tmp_path):
    good = _real_payload()
    path = tmp_path / "three.tfrecord"
    write_records(path, [good, good, good])
    raw = bytearray(path.read_bytes())
    raw[12 + len(good) + 4 + 12 + 100] ^= 0xFF  # inside the second payload
    path.write_bytes(bytes(raw))
    scenarios, failures = _read_all(path)
    assert len(scenarios) == 2
    assert len(failures) == 1 and "record 1" in failures[0].reason and "data checksum" in failures[0].reason
    assert "1 of 3 records" in failures[0].reason


def test_a_truncated_copy_is_reported(tmp_path):
    path = tmp_path / "cut.tfrecord"
    data = (shared_data("womd_official_tfrecord") / SCENARIO_FILES[0]).read_bytes()
    path.write_bytes(data[: len(data) // 2])
    scenarios, failures = _read_all(path)
    assert scenarios == [] and "truncated record" in failures[0].reason and failures[0].path == str(path)


def test_garbage_bytes_are_reported(tmp_path):
    path = tmp_path / "garbage.tfrecord"
    path.write_bytes(np.random.default_rng(0).bytes(5000))
    with pytest.raises(ReadError, match="length checksum"):
        list(read_scenarios(path))


def test_an_empty_file_is_reported(tmp_path):
    path = tmp_path / "empty.tfrecord"
    path.write_bytes(b"")
    with pytest.raises(ReadError, match="empty file"):
        list(read_scenarios(path))


def test_a_record_that_is_not_a_scenario_is_reported(tmp_path):
    path = tmp_path / "text.tfrecord"
    write_records(path, [b"\xff\xff\xff not a protobuf"])
    with pytest.raises(ReadError, match="not a Waymo Scenario proto"):
        list(read_scenarios(path))


def _edited(tmp_path: Path, edit) -> Path:
    proto = ScenarioProto.FromString(_real_payload())
    edit(proto)
    path = tmp_path / "edited.tfrecord"
    write_records(path, [proto.SerializeToString(), _real_payload()])
    return path


def _set_nan(proto) -> None:
    track = proto.tracks[proto.sdc_track_index]
    track.states[proto.current_time_index].center_x = float("nan")


@pytest.mark.parametrize(
    ("edit", "reason"),
    [
        (_set_nan, "not finite"),
        (lambda p: p.ClearField("map_features"), "empty map"),
        (lambda p: p.ClearField("tracks"), "no tracks"),
        (lambda p: setattr(p, "sdc_track_index", 10_000), "sdc_track_index"),
        (lambda p: p.tracks[0].states.pop(), "states but there are 91 timestamps"),
    ],
)
def test_bad_content_is_reported_per_record(tmp_path, edit, reason):
    scenarios, failures = _read_all(_edited(tmp_path, edit))
    assert len(scenarios) == 1  # the intact second record
    assert len(failures) == 1 and "record 0" in failures[0].reason and reason in failures[0].reason

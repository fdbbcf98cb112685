"""ScenarioNet reader: every real nuScenes pickle against its raw content, and synthetic descriptions for the
parts the real files lack (Waymo-style lane graph, traffic lights, stop signs, other rates)."""

from __future__ import annotations

import json
import os
import pickle
import sys
import types
from pathlib import Path

import numpy as np
import pytest
from tests.conftest import shared_data

from gendrive.data import (
    AgentType,
    DrivableSource,
    ReadError,
    RoadEdgeType,
    RouteSource,
    SignalState,
    read_scenarios,
)
from gendrive.data.reader import discover
from gendrive.data.safe_pickle import safe_load
from gendrive.data.serialize import scenario_to_arrays
from gendrive.data.sources.assemble import EgoRule
from gendrive.data.sources.scenarionet import is_scenario_file_name, scenario_from_description
from gendrive.geometry import wrap_angle


@pytest.fixture(scope="module")
def nuscenes():
    folder = shared_data("nuscenes_scenarionet_pkl")
    files = sorted(folder.glob("*.pkl"))
    scenarios = {s.metadata["source_file"]: s for s in read_scenarios(folder)}
    return [(f, safe_load(f), scenarios[str(f)]) for f in files]


def test_every_real_pickle_is_read(nuscenes):
    assert len(nuscenes) == 8
    for _, raw, s in nuscenes:
        assert s.source == "nuscenes" and s.scenario_id == raw["metadata"]["scenario_id"]
        assert s.num_agents == len(raw["tracks"]) and s.num_steps == raw["length"]
        assert s.map_name == raw["metadata"]["map"]


def test_ego_is_the_sdc_and_current_step_gives_two_seconds_of_history(nuscenes):
    for _, raw, s in nuscenes:
        assert s.ego_id == raw["metadata"]["sdc_id"] == "ego"
        assert s.metadata["ego_rule"] == EgoRule.LOGGED
        assert s.current_index == 20
        # the converter's swapped ego size is put right: a car is longer than wide
        assert s.agents.length[s.ego_index] > s.agents.width[s.ego_index]


def test_positions_and_headings_equal_the_raw_values(nuscenes):
    for _, raw, s in nuscenes:
        for i, track_id in enumerate(s.agents.ids.tolist()):
            state = raw["tracks"][track_id]["state"]
            valid = np.asarray(state["valid"]) > 0
            np.testing.assert_array_equal(s.agents.valid[i], valid)
            pos = np.asarray(state["position"])[valid]
            np.testing.assert_allclose(s.agents.x[i, valid], pos[:, 0])
            np.testing.assert_allclose(s.agents.y[i, valid], pos[:, 1])
            dh = wrap_angle(s.agents.heading[i, valid] - np.asarray(state["heading"]).reshape(-1)[valid])
            assert np.abs(dh).max(initial=0) < 1e-5


def test_agent_types_follow_the_track_types(nuscenes):
    expected = {"VEHICLE": AgentType.VEHICLE, "PEDESTRIAN": AgentType.PEDESTRIAN, "CYCLIST": AgentType.CYCLIST}
    for _, raw, s in nuscenes:
        for i, track_id in enumerate(s.agents.ids.tolist()):
            assert s.agents.types[i] == expected.get(raw["tracks"][track_id]["type"], AgentType.STATIC)


def test_map_element_counts_match_the_raw_feature_types(nuscenes):
    for _, raw, s in nuscenes:
        feats = raw["map_features"]
        lanes = [f for f in feats.values() if f["type"].startswith("LANE_") and len(f["polyline"]) >= 2]
        outline = [k for k, f in feats.items() if k.startswith("boundary_")]
        lines = [k for k, f in feats.items() if f["type"].startswith("ROAD_LINE_") and not k.startswith("boundary_")]
        counts = s.map.counts()
        assert counts["lanes"] + counts["lane_connectors"] == len(lanes)
        assert counts["lane_connectors"] == sum("polygon" not in f for f in lanes)  # nuScenes lane connectors
        assert counts["road_lines"] == len(lines)
        assert counts["road_edges"] == len(outline) and set(s.map.road_edges.kinds) == {RoadEdgeType.BOUNDARY}
        assert s.map.drivable_source == DrivableSource.SOURCE and counts["drivable_areas"] >= 1
        # lanes start where others end: the inferred graph connects most of them
        assert len(s.map.lanes.successors.indices) > 0.5 * len(lanes)


def test_connector_placeholder_speed_is_unknown(nuscenes):
    lanes = nuscenes[0][2].map.lanes
    assert np.isnan(lanes.speed_limit[lanes.is_connector]).all()
    assert lanes.is_intersection[lanes.is_connector].all()


def test_drivable_area_contains_the_ego_and_route_follows_its_future(nuscenes):
    import shapely

    for _, _, s in nuscenes:
        area = shapely.union_all(s.map.drivable_areas.polygons.to_shapely())
        e, t = s.ego_index, s.current_index
        assert area.buffer(0.5).contains(shapely.Point(s.agents.xy[e, t]))
        assert s.route.source == RouteSource.MATCHED and len(s.route) >= 1
        first = s.map.lanes.centerlines[int(s.route.lane_indices[0])]
        assert np.linalg.norm(first - s.agents.xy[e, t], axis=1).min() < 5.0


def _metadrive_v03(desc: dict) -> dict:
    """A current-layout description rewritten in MetaDrive v0.3.0.1's (metadrive-simulator @bb6e52d7, cited in the
    reader): no `metadata` (its keys at the top level, `sdc_id` as `sdc_track_index`, `ts` a list), no `length`,
    per-track `heading` and `valid` shaped (T, 1), crosswalks typed CROSS_WALK."""
    meta = dict(desc["metadata"])
    meta["sdc_track_index"] = meta.pop("sdc_id")
    meta["ts"] = [float(t) for t in meta["ts"]]
    tracks = {}
    for tid, track in desc["tracks"].items():
        state = dict(track["state"])
        state["heading"] = np.asarray(state["heading"]).reshape(-1, 1)
        state["valid"] = np.asarray(state["valid"]).reshape(-1, 1) > 0
        tracks[tid] = {**track, "state": state}
    features = {
        fid: {**f, "type": "CROSS_WALK"} if f.get("type") == "CROSSWALK" else f
        for fid, f in desc["map_features"].items()
    }
    first = {k: v for k, v in desc.items() if k not in ("metadata", "length")}
    return {**meta, **first, "version": "MetaDrive v0.3.0.1", "tracks": tracks, "map_features": features}


def _assert_same_read(got, want) -> None:
    """Every array and header field of two scenarios equal, but the source file (which names the copy)."""
    arrays, want_arrays = scenario_to_arrays(got), scenario_to_arrays(want)
    header, want_header = (json.loads(str(a.pop("scenario/header"))) for a in (arrays, want_arrays))
    del header["metadata"]["source_file"], want_header["metadata"]["source_file"]
    assert header == want_header and arrays.keys() == want_arrays.keys()
    for key, value in want_arrays.items():
        np.testing.assert_array_equal(arrays[key], value, err_msg=key)


def test_metadrive_v03_pickles_read_like_the_current_layout(nuscenes, tmp_path):
    for i, (_, raw, _) in enumerate(nuscenes):
        old = _metadrive_v03(raw)
        assert "metadata" not in old and np.shape(old["tracks"]["ego"]["state"]["heading"]) == (raw["length"], 1)
        (tmp_path / f"{i}.pkl").write_bytes(pickle.dumps(old))  # the old converter's file names: 0.pkl, 1.pkl, ...
    read = {s.metadata["source_file"]: s for s in read_scenarios(tmp_path)}
    assert len(read) == len(nuscenes)
    for i, (_, _, current) in enumerate(nuscenes):
        _assert_same_read(read[str(tmp_path / f"{i}.pkl")], current)


# ---- synthetic ScenarioDescriptions (built here: the real files have no graph, lights or other rates) ----


def _track(xy, heading, valid, kind="VEHICLE", size=(4.5, 1.9, 1.5)):
    n = len(xy)
    return {
        "type": kind,
        "state": {
            "position": np.concatenate([np.asarray(xy, float), np.zeros((n, 1))], axis=1),
            "heading": np.asarray(heading, float),
            "velocity": np.gradient(np.asarray(xy, float), axis=0) * 10,
            "valid": np.asarray(valid, float),
            "length": np.full((n, 1), size[0]),
            "width": np.full((n, 1), size[1]),
            "height": np.full((n, 1), size[2]),
        },
        "metadata": {"type": kind},
    }


def _waymo_like(num_steps=91, dt=0.1):
    t = np.arange(num_steps) * dt
    ego_xy = np.stack([5 + 8 * t, np.zeros(num_steps)], 1)
    other_xy = np.stack([60 - 5 * t, np.full(num_steps, 3.5)], 1)
    xs = np.linspace(0, 50, 26)
    lane = lambda x0, y: np.stack([xs + x0, np.full_like(xs, y), np.zeros_like(xs)], 1)  # noqa: E731
    features = {
        "1": {
            "type": "LANE_SURFACE_STREET",
            "polyline": lane(0, 0),
            "entry_lanes": [],
            "exit_lanes": ["2"],
            "left_neighbor": [{"feature_id": "3", "self_start_index": "0"}],
            "right_neighbor": [],
            "speed_limit_mph": 25.0,
        },
        "2": {
            "type": "LANE_SURFACE_STREET",
            "polyline": lane(50, 0),
            "entry_lanes": ["1"],
            "exit_lanes": ["99"],
            "left_neighbor": [],
            "right_neighbor": [],
            "speed_limit_mph": 0.0,
        },
        "3": {
            "type": "LANE_BIKE_LANE",
            "polyline": lane(0, 3.5),
            "entry_lanes": [],
            "exit_lanes": [],
            "left_neighbor": [],
            "right_neighbor": [{"feature_id": "1"}],
            "speed_limit_kmh": 20,
        },
        "4": {"type": "ROAD_LINE_SOLID_DOUBLE_YELLOW", "polyline": lane(0, 5.3)},
        "5": {"type": "ROAD_EDGE_BOUNDARY", "polyline": lane(0, -1.8)},
        "6": {"type": "CROSSWALK", "polygon": np.array([[40, -2, 0], [44, -2, 0], [44, 6, 0], [40, 6, 0]], float)},
        "7": {"type": "STOP_SIGN", "position": np.array([49.0, -2.5, 0.0]), "lane": ["1"]},
        "8": {"type": "SPEED_BUMP", "polygon": np.array([[20, -2], [21, -2], [21, 2], [20, 2]], float)},
        "9": {"type": "SOMETHING_NEW", "polyline": lane(0, 9)},
    }
    lights = {
        "2": {
            "type": "TRAFFIC_LIGHT",
            "lane": "2",
            "stop_point": np.array([50.0, 0.0, 0.0]),
            "state": {
                "object_state": ["LANE_STATE_GO"] * 40
                + ["LANE_STATE_CAUTION"] * 10
                + ["LANE_STATE_STOP"] * (num_steps - 51)
                + [None]
            },
        },
        "77": {
            "type": "TRAFFIC_LIGHT",
            "lane": "77",
            "stop_point": None,
            "state": {"object_state": [None] * num_steps},
        },
    }
    return {
        "id": "synthetic",
        "version": "test",
        "length": num_steps,
        "metadata": {
            "dataset": "waymo",
            "scenario_id": "synthetic",
            "sdc_id": "ego",
            "ts": t,
            "current_time_index": 10,
            "tracks_to_predict": {"car": {"track_index": 1}},
        },
        "tracks": {
            "ego": _track(ego_xy, np.zeros(num_steps), np.ones(num_steps)),
            "car": _track(other_xy, np.full(num_steps, np.pi), np.ones(num_steps)),
        },
        "map_features": features,
        "dynamic_map_states": lights,
    }


def test_waymo_style_graph_neighbours_speeds_and_features():
    s = scenario_from_description(_waymo_like(), Path("synthetic.pkl"))
    lanes = s.map.lanes
    assert s.source == "womd" and s.current_index == 10
    assert lanes.ids.tolist() == ["1", "2", "3"]
    assert lanes.successors.as_lists() == [[1], [], []]  # "99" is outside the map
    assert lanes.predecessors.as_lists() == [[], [0], []]
    assert lanes.left_neighbors.as_lists() == [[2], [], []] and lanes.right_neighbors.as_lists() == [[], [], [0]]
    np.testing.assert_allclose(lanes.speed_limit[:2], [25 * 0.44704, np.nan])
    np.testing.assert_allclose(lanes.speed_limit[2], 20 / 3.6, rtol=1e-6)
    counts = s.map.counts()
    assert counts["road_lines"] == 1 and counts["road_edges"] == 1 and counts["crosswalks"] == 1
    assert counts["stop_signs"] == 1 and s.map.stop_signs.lanes.as_lists() == [[0]]
    assert counts["speed_bumps"] == 1
    assert s.metadata["skipped_map_features"] == {"SOMETHING_NEW": 1}
    assert s.metadata["tracks_to_predict"] == ["car"]
    assert s.map.drivable_source == DrivableSource.LANE_CENTERLINES  # no outline, no lane polygons
    assert s.ego_id == "ego" and s.route.lane_indices.tolist()[:2] == [0, 1]


def test_traffic_lights_map_to_lanes_and_fold_waymo_states():
    s = scenario_from_description(_waymo_like(), Path("synthetic.pkl"))
    lights = s.traffic_lights
    assert lights.lane_index.tolist() == [1]
    assert lights.state[0, 0] == SignalState.GREEN and lights.state[0, 45] == SignalState.YELLOW
    assert lights.state[0, 60] == SignalState.RED and lights.state[0, -1] == SignalState.UNKNOWN
    np.testing.assert_allclose(lights.stop_point[0], [50.0, 0.0])
    assert s.metadata["unmatched_traffic_lights"] == 1


def test_a_2hz_scene_is_resampled_to_10hz():
    desc = _waymo_like(num_steps=19, dt=0.5)  # 9 s at 2 Hz
    desc["metadata"]["current_time_index"] = 4  # t = 2 s
    del desc["tracks"]["ego"]["state"]["velocity"]  # derived from positions at the source's 0.5 s step
    s = scenario_from_description(desc, Path("synthetic.pkl"))
    assert s.dt == 0.1 and s.num_steps == 91 and s.current_index == 20
    assert s.metadata["resampled_from_dt"] == pytest.approx(0.5)
    t = np.arange(91) * 0.1
    np.testing.assert_allclose(s.agents.x[s.ego_index], 5 + 8 * t, atol=1e-9)
    np.testing.assert_allclose(s.agents.vx[s.ego_index], 8.0, rtol=1e-5)
    assert s.traffic_lights.state.shape == (1, 91)
    assert s.traffic_lights.state[0, 0] == SignalState.GREEN  # source step 0 is held until the next sample


def test_a_10hz_scene_whose_stamps_jitter_keeps_every_step():
    desc = _waymo_like()
    jitter = np.random.default_rng(0).uniform(-0.004, 0.004, 91)
    jitter[0], jitter[-1] = 0.0, -0.004  # the last stamp early: a grid ending at it would drop that step
    desc["metadata"]["ts"] = desc["metadata"]["ts"] + jitter
    s = scenario_from_description(desc, Path("synthetic.pkl"))
    assert s.num_steps == 91 and s.current_index == 10 and "resampled_from_dt" not in s.metadata
    state = desc["tracks"]["ego"]["state"]
    np.testing.assert_array_equal(s.agents.x[s.ego_index], state["position"][:, 0])
    assert s.traffic_lights.state[0, 45] == SignalState.YELLOW


def test_without_sdc_the_ego_is_the_longest_moving_vehicle():
    desc = _waymo_like()
    del desc["metadata"]["sdc_id"]
    desc["tracks"]["ped"] = _track(np.zeros((91, 2)), np.zeros(91), np.ones(91), kind="PEDESTRIAN")
    valid = np.ones(91)
    valid[60:] = 0
    desc["tracks"]["car"]["state"]["valid"] = valid  # shorter track
    s = scenario_from_description(desc, Path("synthetic.pkl"))
    assert s.ego_id == "ego" and s.metadata["ego_rule"] == EgoRule.LONGEST_MOVING_VEHICLE


def test_a_pickled_description_reads_through_read_scenarios(tmp_path):
    path = tmp_path / "sd_waymo_synthetic.pkl"
    path.write_bytes(pickle.dumps(_waymo_like()))
    (s,) = read_scenarios(path)
    assert s.scenario_id == "synthetic" and s.metadata["source_file"] == str(path)


def test_a_metadrive_v03_crosswalk_and_integer_sdc_id_read_like_the_current_layout(tmp_path):
    desc = _waymo_like()
    desc["tracks"] = {7: desc["tracks"]["ego"], 8: desc["tracks"]["car"]}  # Waymo's integer track ids
    desc["metadata"]["sdc_id"] = 7
    old = _metadrive_v03(desc)
    assert old["map_features"]["6"]["type"] == "CROSS_WALK"
    for name, d in (("sd_current.pkl", desc), ("0.pkl", old)):
        (tmp_path / name).write_bytes(pickle.dumps(d))
    current, legacy = (next(iter(read_scenarios(tmp_path / n))) for n in ("sd_current.pkl", "0.pkl"))
    assert legacy.map.counts()["crosswalks"] == 1 and legacy.ego_id == "7"
    _assert_same_read(legacy, current)


# ---- which pickles are scenarios: by name, else by content ----


def test_a_renamed_scenario_pickle_is_recognised_by_its_content(nuscenes, tmp_path):
    original, _, current = nuscenes[0]
    renamed = tmp_path / "scene.pkl"
    renamed.write_bytes(original.read_bytes())
    assert not is_scenario_file_name(renamed.name)
    found = discover(tmp_path)
    assert [(p.name, s.name) for p, s in found.items] == [("scene.pkl", "scenarionet")]
    (s,) = read_scenarios(renamed)
    _assert_same_read(s, current)


def test_dataset_index_pickles_are_not_scenarios_nor_failures(nuscenes, tmp_path):
    names = [f.name for f, _, _ in nuscenes[:2]]
    for f, _, _ in nuscenes[:2]:
        (tmp_path / f.name).write_bytes(f.read_bytes())
    # ScenarioNet's indexes: {file name: summary} and {file name: folder} (scenarionet/common_utils.py,
    # save_summary_and_mapping)
    summary = {name: raw["metadata"] for name, (_, raw, _) in zip(names, nuscenes, strict=False)}
    for name, obj in (("dataset_summary.pkl", summary), ("dataset_mapping.pkl", dict.fromkeys(names, ""))):
        (tmp_path / name).write_bytes(pickle.dumps(obj))
    (tmp_path / "summary_copy.pkl").write_bytes(pickle.dumps(summary))  # renamed: told apart by its content
    failures = []
    read = list(read_scenarios(tmp_path, on_error=failures.append))
    assert len(read) == 2 and failures == []
    assert sorted(p.name for p in discover(tmp_path).unclaimed) == [
        "dataset_mapping.pkl",
        "dataset_summary.pkl",
        "summary_copy.pkl",
    ]


@pytest.mark.parametrize("protocol", [3, 4, 5])
def test_a_renamed_scenario_description_instance_is_recognised(tmp_path, monkeypatch, protocol):
    # MetaDrive's `ScenarioDescription` dict subclass, pickled under its module and class name (GLOBAL up to
    # protocol 3, STACK_GLOBAL after the module name from 4)
    module = types.ModuleType("metadrive.scenario.scenario_description")
    module.ScenarioDescription = type("ScenarioDescription", (dict,), {"__module__": module.__name__})
    for name in ("metadrive", "metadrive.scenario", module.__name__):
        monkeypatch.setitem(sys.modules, name, module)
    path = tmp_path / "scene.pkl"
    path.write_bytes(pickle.dumps(module.ScenarioDescription(_waymo_like()), protocol=protocol))
    assert b"metadrive.scenario.scenario_description" in path.read_bytes()[:128]
    (s,) = read_scenarios(path)
    assert s.scenario_id == "synthetic"


class _Exploit:
    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_content_sniffing_never_runs_a_pickle(tmp_path):
    marker = tmp_path / "ran"
    path = tmp_path / "scene.pkl"
    path.write_bytes(pickle.dumps({"tracks": _Exploit(marker), "map_features": {}, "metadata": {}}))
    failures = []
    assert list(read_scenarios(tmp_path, on_error=failures.append)) == [] and failures == []
    assert discover(tmp_path).unclaimed == [path] and not marker.exists()
    with pytest.raises(ReadError, match="unrecognised format"):
        list(read_scenarios(path))
    with pytest.raises(ReadError, match="unsafe pickle"):
        list(read_scenarios(path, format="scenarionet"))
    assert not marker.exists()

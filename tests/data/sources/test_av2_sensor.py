"""The `av2_sensor` source on the two real Argoverse 2 sensor logs, and on broken copies of them."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.feather as feather
import pytest
from scipy.spatial.transform import Rotation
from tests.conftest import shared_data

from gendrive.data import ReadError, read_scenarios
from gendrive.data.sources import get_source
from gendrive.data.sources.assemble import EgoRule
from gendrive.data.sources.av2_sensor import (
    EGO_REAR_AXLE_TO_CENTER,
    EGO_SIZE,
    Av2SensorLogs,
    LogSlicing,
    read_log,
)

LOGS = ("3b3570b4-7b0b-3268-a571-b0889dbf40b6", "7fab2350-7eaf-3b7e-a39d-6937a4c1bede")


@pytest.fixture(params=LOGS)
def log_dir(request) -> Path:
    return shared_data("av2_sensor_logs") / request.param


def _table(path: Path) -> dict[str, np.ndarray]:
    t = feather.read_table(path)
    return {c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names}


def _raw_city_boxes(log: Path):
    """Independent city-frame box centres and yaws (scipy rotations), per (track, sweep)."""
    ann_file = next(p for p in sorted(log.glob("annotations*.feather")))
    ann, poses = _table(ann_file), _table(log / "city_SE3_egovehicle.feather")
    ann = {k: v[ann["category"] != "EGO_VEHICLE"] for k, v in ann.items()}
    index = {int(t): i for i, t in enumerate(poses["timestamp_ns"])}
    p = np.array([index[int(t)] for t in ann["timestamp_ns"]])  # every sweep has an exact pose in these logs
    r_ego = Rotation.from_quat(np.stack([poses[k][p] for k in ("qx", "qy", "qz", "qw")], -1))
    r_box = Rotation.from_quat(np.stack([ann[k] for k in ("qx", "qy", "qz", "qw")], -1))
    t_ego = np.stack([poses[k][p] for k in ("tx_m", "ty_m", "tz_m")], -1)
    centre = r_ego.apply(np.stack([ann[k] for k in ("tx_m", "ty_m", "tz_m")], -1)) + t_ego
    yaw = (r_ego * r_box).as_euler("ZYX")[:, 0]
    return ann, centre, yaw


def _sweep_steps(ann: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Every sweep's time [s] from the first one and its step of the 10 Hz grid (the nearest)."""
    sweeps = (np.unique(ann["timestamp_ns"]) - ann["timestamp_ns"].min()) * 1e-9
    return sweeps, np.round(sweeps / 0.1).astype(int)


def test_tracks_are_the_raw_cuboids_in_the_city_frame(log_dir):
    ann, centre, yaw = _raw_city_boxes(log_dir)
    log = read_log(log_dir)
    t0 = ann["timestamp_ns"].min()
    sweeps, steps = _sweep_steps(ann)
    # the sweeps stay within a few ms of the grid, so each is its step: none is dropped, the last one included
    assert log.facts["sweeps_snapped_to_grid"] and np.abs(sweeps - 0.1 * steps).max() < 0.002
    assert log.agents.num_steps == steps[-1] + 1 and len(set(steps)) == len(sweeps)
    ids = log.agents.ids.tolist()
    assert sorted(ids[:-1]) == sorted(set(ann["track_uuid"].tolist())) and ids[-1] == "AV"
    checked = 0
    for track in sorted(set(ann["track_uuid"].tolist()))[:40]:
        rows = np.flatnonzero(ann["track_uuid"] == track)
        rows = rows[np.argsort(ann["timestamp_ns"][rows])]
        at = np.round((ann["timestamp_ns"][rows] - t0) * 1e-9 / 0.1).astype(int)  # the rows' grid steps
        a = ids.index(track)
        ok = log.agents.valid[a]
        # every cuboid of the track is the reader's value at its sweep's step
        assert ok[at].all()
        np.testing.assert_allclose(log.agents.x[a, at], centre[rows, 0], atol=1e-6)
        np.testing.assert_allclose(log.agents.y[a, at], centre[rows, 1], atol=1e-6)
        np.testing.assert_allclose(np.angle(np.exp(1j * (log.agents.heading[a, at] - yaw[rows]))), 0, atol=1e-5)
        # between them, a missed sweep is interpolated; never before the first or after the last
        grid = np.arange(log.agents.num_steps)
        np.testing.assert_allclose(log.agents.x[a, ok], np.interp(grid[ok], at, centre[rows, 0]), atol=1e-6)
        assert not ok[grid > at[-1]].any() and not ok[grid < at[0]].any()
        checked += 1
    assert checked == min(40, len(set(ann["track_uuid"].tolist())))


def test_the_ego_is_the_pose_moved_to_the_box_centre(log_dir):
    poses = _table(log_dir / "city_SE3_egovehicle.feather")
    ann = _table(next(iter(sorted(log_dir.glob("annotations*.feather")))))
    log = read_log(log_dir)
    ego = log.agents.num_agents - 1
    times = (poses["timestamp_ns"] - ann["timestamp_ns"].min()) * 1e-9
    yaw = Rotation.from_quat(np.stack([poses[k] for k in ("qx", "qy", "qz", "qw")], -1)).as_euler("ZYX")[:, 0]
    sweeps, steps = _sweep_steps(ann)
    swept = np.interp(np.arange(log.agents.num_steps), steps, sweeps)  # when each grid step was swept
    assert log.agents.valid[ego].all()
    h = np.interp(swept, times, np.unwrap(yaw))
    x = np.interp(swept, times, poses["tx_m"]) + EGO_REAR_AXLE_TO_CENTER * np.cos(h)
    y = np.interp(swept, times, poses["ty_m"]) + EGO_REAR_AXLE_TO_CENTER * np.sin(h)
    np.testing.assert_allclose(log.agents.x[ego], x, atol=1e-3)
    np.testing.assert_allclose(log.agents.y[ego], y, atol=1e-3)
    # finite-difference velocity points along the heading while driving
    speed = np.hypot(log.agents.vx[ego], log.agents.vy[ego])
    moving = speed > 2.0
    if moving.any():
        direction = np.arctan2(log.agents.vy[ego], log.agents.vx[ego])[moving]
        assert np.abs(np.angle(np.exp(1j * (direction - log.agents.heading[ego][moving])))).max() < 0.2


def test_annotations_with_ego_give_the_ego_size_and_no_duplicate_agent():
    log_dir = shared_data("av2_sensor_logs") / LOGS[0]
    assert (log_dir / "annotations_with_ego.feather").exists()
    ann = _table(log_dir / "annotations_with_ego.feather")
    ego_rows = ann["category"] == "EGO_VEHICLE"
    log = read_log(log_dir)
    assert set(ann["track_uuid"][ego_rows].tolist()).isdisjoint(log.agents.ids.tolist())
    assert log.agents.length[-1] == pytest.approx(float(np.median(ann["length_m"][ego_rows])))
    assert log.facts["ego_size_from"] == "EGO_VEHICLE cuboids"
    plain = read_log(shared_data("av2_sensor_logs") / LOGS[1])
    assert tuple(np.round([plain.agents.length[-1], plain.agents.width[-1], plain.agents.height[-1]], 3)) == EGO_SIZE


def test_a_log_is_cut_into_windows(log_dir):
    scenarios = list(read_scenarios(log_dir))
    full = read_log(log_dir).agents.num_steps
    assert len(scenarios) == len(range(0, full - 101 + 1, 50)) == 2
    for k, s in enumerate(scenarios):
        assert (s.num_steps, s.current_index, s.dt) == (101, 20, 0.1)
        assert s.ego_id == "AV" and s.metadata["ego_rule"] == EgoRule.LOGGED
        assert s.metadata["window_start_s"] == pytest.approx(5.0 * k)
        assert s.agents.valid.any(axis=1).all()
        assert len(s.route) > 0  # the ego drives along lanes in both logs
    short = list(Av2SensorLogs(LogSlicing(history=1.0, future=3.0, stride=2.0)).read(log_dir))
    assert len(short) == len(range(0, full - 41 + 1, 20))
    assert all((s.num_steps, s.current_index) == (41, 10) for s in short)


def test_map_counts_match_the_raw_json(log_dir):
    raw = json.loads(next((log_dir / "map").glob("log_map_archive_*.json")).read_text())
    (scenario, *_) = list(read_scenarios(log_dir))
    counts = scenario.map.counts()
    assert counts["lanes"] == len(raw["lane_segments"])
    assert counts["crosswalks"] == len(raw["pedestrian_crossings"])
    assert counts["drivable_areas"] == len(raw["drivable_areas"])
    lanes = scenario.map.lanes
    some = next(iter(raw["lane_segments"].values()))
    i = lanes.index_of()[str(some["id"])]
    left = np.array([(p["x"], p["y"]) for p in some["left_lane_boundary"]])
    right = np.array([(p["x"], p["y"]) for p in some["right_lane_boundary"]])
    np.testing.assert_allclose(lanes.left_boundaries[i], left)
    # the centerline lies between the boundaries: its ends are the boundary ends' midpoints
    np.testing.assert_allclose(lanes.centerlines[i][[0, -1]], 0.5 * (left[[0, -1]] + right[[0, -1]]), atol=1e-9)


# ------------------------------------------------------------------------------------------------ bad input


def _copy(tmp_path: Path, log: str = LOGS[1]) -> Path:
    dst = tmp_path / log
    shutil.copytree(shared_data("av2_sensor_logs") / log, dst)
    for p in dst.rglob("*"):
        p.chmod(0o644 if p.is_file() else 0o755)
    dst.chmod(0o755)
    return dst


def _rewrite(path: Path, edit) -> None:
    columns = {k: np.array(v) for k, v in _table(path).items()}  # writable copies
    edit(columns)
    feather.write_feather(pa.table(columns), path)


def test_nan_positions_are_reported(tmp_path):
    log = _copy(tmp_path)
    _rewrite(log / "annotations.feather", lambda c: c["tx_m"].__setitem__(slice(0, 50), np.nan))
    with pytest.raises(ReadError, match="not finite") as info:
        list(read_scenarios(log))
    assert info.value.path == str(log)


def test_zero_objects_are_reported(tmp_path):
    log = _copy(tmp_path)
    _rewrite(log / "annotations.feather", lambda c: [c.__setitem__(k, v[:0]) for k, v in list(c.items())])
    with pytest.raises(ReadError, match="no annotated objects"):
        list(read_scenarios(log))


def test_an_empty_map_is_reported(tmp_path):
    log = _copy(tmp_path)
    map_file = next((log / "map").glob("log_map_archive_*.json"))
    map_file.write_text(json.dumps({"lane_segments": {}, "pedestrian_crossings": {}, "drivable_areas": {}}))
    with pytest.raises(ReadError, match="empty map"):
        list(read_scenarios(log))


def test_garbage_and_missing_files_are_reported(tmp_path):
    log = _copy(tmp_path)
    (log / "city_SE3_egovehicle.feather").write_bytes(b"not arrow at all")
    with pytest.raises(ReadError, match="not a feather table"):
        list(read_scenarios(log))
    (log / "map" / next((log / "map").glob("log_map_archive_*.json")).name).unlink()
    with pytest.raises(ReadError, match="no map"):
        list(get_source("av2_sensor").read(log))


def test_a_log_shorter_than_a_scenario_is_reported(tmp_path):
    log = _copy(tmp_path)
    with pytest.raises(ReadError, match="shorter than one scenario"):
        list(Av2SensorLogs(LogSlicing(future=20.0)).read(log))

"""`gendrive data convert` on the real files of ../shared/data, and on broken copies of them."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from tests.conftest import shared_data

from gendrive.data.convert import convert
from gendrive.data.shards import dataset_shards, read_shard_index
from gendrive.data.sources.waymo.schema import Scenario as ScenarioProto
from gendrive.data.sources.waymo.tfrecord import iter_records, write_records


def _womd_payload() -> bytes:
    (record,) = list(iter_records(shared_data("womd_official_tfrecord") / "motion_data_one_scenario.tfrecord"))
    return record.data


def _failures(out: Path) -> dict[str, dict]:
    lines = [json.loads(x) for x in (out / "failures.jsonl").read_text().splitlines()]
    return {Path(f["path"]).name: f for f in lines}


def test_broken_waymo_records_are_counted_per_record(tmp_path):
    good = _womd_payload()
    raw = tmp_path / "raw"
    raw.mkdir()
    write_records(raw / "crc.tfrecord", [good, good, good])
    data = bytearray((raw / "crc.tfrecord").read_bytes())
    data[12 + len(good) + 4 + 12 + 100] ^= 0xFF  # flips a byte of the second payload: wrong CRC
    (raw / "crc.tfrecord").write_bytes(bytes(data))
    proto = ScenarioProto.FromString(good)
    proto.tracks[proto.sdc_track_index].states[proto.current_time_index].center_x = float("nan")
    nan_laden = proto.SerializeToString()
    proto = ScenarioProto.FromString(good)
    proto.ClearField("map_features")
    no_map = proto.SerializeToString()
    proto = ScenarioProto.FromString(good)
    proto.ClearField("tracks")
    write_records(raw / "mixed.tfrecord", [nan_laden, good, no_map, proto.SerializeToString()])
    whole = (shared_data("womd_official_tfrecord") / "motion_data_one_scenario.tfrecord").read_bytes()
    (raw / "truncated.tfrecord").write_bytes(whole[: len(whole) // 2])
    (raw / "garbage.tfrecord").write_bytes(bytes(range(256)) * 20)

    out = tmp_path / "out"
    summary = convert([raw], out, workers=2)
    # in: 3 + 4 records, a truncated file, a garbage file
    assert summary.scenarios_read == 3 + 4 + 1 + 1
    assert (
        summary.scenarios_written == 2 + 1 == len([r for shard in dataset_shards(out) for r in read_shard_index(shard)])
    )
    assert summary.scenarios_failed == 1 + 3 + 1 + 1
    assert (summary.items_read, summary.items_written, summary.items_failed) == (4, 2, 2)
    failures = _failures(out)
    assert "data checksum" in failures["crc.tfrecord"]["reason"] and failures["crc.tfrecord"]["records"] == 1
    mixed = failures["mixed.tfrecord"]
    assert mixed["records"] == 3
    assert all(word in mixed["reason"] for word in ("not finite", "empty map", "no tracks"))
    assert "truncated" in failures["truncated.tfrecord"]["reason"]
    assert "checksum" in failures["garbage.tfrecord"]["reason"]


@pytest.mark.slow
def test_converting_all_shared_data_reads_every_file(tmp_path):
    root = shared_data()
    summary = convert([root], tmp_path / "out", workers=2)
    assert summary.items_written > 0
    assert summary.items_read == summary.items_written + summary.items_failed
    assert summary.scenarios_read == summary.scenarios_written + summary.scenarios_failed
    # every real file reads, WOMD's tf.Example flavour included
    assert _failures(tmp_path / "out") == {}
    assert summary.items_failed == summary.scenarios_failed == 0
    # and everything is data: only the folder's own README and manifest are left unclaimed
    assert sorted(Path(p).name for p in summary.ignored) == ["MANIFEST.csv", "README.md"]

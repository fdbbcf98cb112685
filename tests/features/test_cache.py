import json
from dataclasses import replace

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader, DistributedSampler
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.data.shards import write_shard
from gendrive.features import SMALL, MapFeature, SampleBuilder
from gendrive.features.cache import CacheOptions, build_cache, split_of
from gendrive.features.codec import polyline_unit, stored_arrays
from gendrive.features.dataset import BlockBatchSampler, CachedSamples, make_dataloader

OPTIONS = CacheOptions(config=SMALL, config_name="small", stride=1.0, val_fraction=0.3, unit_size=2, chunk_samples=20)


@pytest.fixture
def dataset(tmp_path, junction, transform):
    """A converted dataset of 7 junction scenes (each moved elsewhere) and one too short to sample, 2 shards."""
    scenes = [replace(transform(junction, 0.4 * i, [100.0 * i, -50.0 * i]), scenario_id=f"scene-{i}") for i in range(7)]
    short = replace(  # 1.7 s: no step has 1.5 s of history and 0.5 s of future
        junction,
        agents=junction.agents.slice_steps(0, 18),
        traffic_lights=replace(junction.traffic_lights, state=junction.traffic_lights.state[:, :18]),
        current_index=10,
        scenario_id="too-short",
    )
    root = tmp_path / "dataset"
    root.mkdir()
    write_shard(root / "shard-00000.arrow", scenes[:4])
    write_shard(root / "shard-00001.arrow", [*scenes[4:6], short, scenes[6]])
    return root, {s.scenario_id: s for s in scenes}


def _stored(cache, split):
    return {stem: np.load(cache / split / f"{stem}.npy") for stem in stored_arrays(SMALL)}


def test_cache_round_trip_matches_build_sample_within_precision(tmp_path, dataset):
    root, scenes = dataset
    summary = build_cache(root, tmp_path / "cache", OPTIONS)
    assert summary.scenarios_read == 8 == summary.scenarios_sampled + summary.scenarios_failed
    assert summary.scenarios_failed == 1
    failures = [json.loads(x) for x in (tmp_path / "cache" / "failures.jsonl").read_text().splitlines()]
    assert [f["scenario_id"] for f in failures] == ["too-short"] and "no valid sample step" in failures[0]["reason"]
    u = polyline_unit(SMALL)
    total = 0
    for split in ("train", "val"):
        ds = CachedSamples(tmp_path / "cache", split)
        total += len(ds)
        batch = ds.read(np.arange(len(ds)))
        for i in range(len(ds)):
            info = ds.sample_info(i)
            assert split_of(info["scenario_id"], 0.3) == split
            expected = SampleBuilder(scenes[info["scenario_id"]], SMALL).build(info["step"])
            np.testing.assert_allclose(info["frame"], expected["frame"])
            for key, value in expected.items():
                got = batch[key][i]
                assert got.dtype == value.dtype, key
                if key in ("map_points", "route_points"):
                    err = np.abs(got - value)
                    assert err[..., :2].max() <= u / 2 + 1e-4 and err[..., MapFeature.HEADING].max() < 1e-4, key
                elif key in ("agents", "map_speed_limit"):
                    np.testing.assert_allclose(got, value, rtol=2**-11, atol=1e-6, err_msg=key)
                else:
                    np.testing.assert_array_equal(got, value, err_msg=key)
    assert total == summary.samples["train"] + summary.samples["val"] == 7 * 15
    manifest = json.loads((tmp_path / "cache" / "manifest.json").read_text())
    assert (
        manifest["config"]["num_agents"] == SMALL.num_agents
        and manifest["bytes_per_sample"] == summary.bytes_per_sample
    )
    assert manifest["keys"]["agents"] == {"shape": [32, 4, 7], "dtype": "float32"}
    assert manifest["arrays"]["agents"]["dtype"] == "float16"
    assert not (tmp_path / "cache" / ".parts").exists()


def test_single_samples_are_tensors_with_the_spec_dtypes(tmp_path, dataset):
    build_cache(dataset[0], tmp_path / "cache", OPTIONS)
    ds = CachedSamples(tmp_path / "cache", "train")
    one = ds[3]
    assert one["agents"].shape == (32, 4, 7) and one["agents"].dtype == torch.float32
    assert one["map_type"].dtype == torch.int64 and one["agents_valid"].dtype == torch.bool
    assert one["frame"].dtype == torch.float64
    many = ds[[5, 1, 3]]
    torch.testing.assert_close(many["agents"][2], one["agents"])
    torch.testing.assert_close(ds[2:4]["map_points"][1], one["map_points"])
    with pytest.raises(IndexError):
        ds[len(ds)]


def test_an_interrupted_cache_resumes_to_the_same_arrays(tmp_path, dataset):
    root = dataset[0]
    reference = tmp_path / "reference"
    build_cache(root, reference, OPTIONS)

    def interrupt_after_two(done, total):
        if done == 2:
            raise KeyboardInterrupt

    cache = tmp_path / "cache"
    with pytest.raises(KeyboardInterrupt):
        build_cache(root, cache, OPTIONS, progress=interrupt_after_two)
    assert len(list((cache / ".parts").glob("*.done.json"))) == 2 and not (cache / "manifest.json").exists()
    (cache / ".parts" / "0123456789abcdef-0000.tmp").mkdir()  # a chunk a killed worker was writing
    (cache / ".parts" / "0123456789abcdef-0000").mkdir()  # a chunk of a unit that never finished
    summary = build_cache(root, cache, OPTIONS)
    assert summary.units_skipped == 2
    for split in ("train", "val"):
        a, b = _stored(reference, split), _stored(cache, split)
        for stem in a:
            np.testing.assert_array_equal(a[stem], b[stem], err_msg=stem)
    ref_manifest = json.loads((reference / "manifest.json").read_text())
    manifest = json.loads((cache / "manifest.json").read_text())
    assert manifest["samples"] == ref_manifest["samples"]
    # a finished cache is not rebuilt; other options are refused
    assert build_cache(root, cache, OPTIONS).samples == summary.samples
    with pytest.raises(ValueError, match="other options"):
        build_cache(root, cache, replace(OPTIONS, stride=2.0))


def test_worker_processes_give_the_same_cache(tmp_path, dataset):
    build_cache(dataset[0], tmp_path / "one", OPTIONS, workers=1)
    build_cache(dataset[0], tmp_path / "two", OPTIONS, workers=2)
    for split in ("train", "val"):
        a, b = _stored(tmp_path / "one", split), _stored(tmp_path / "two", split)
        for stem in a:
            np.testing.assert_array_equal(a[stem], b[stem], err_msg=stem)


def test_split_is_stable_and_follows_the_fraction():
    ids = [f"scenario-{i}" for i in range(4000)]
    val = [split_of(i, 0.1) == "val" for i in ids]
    assert 0.08 < np.mean(val) < 0.12
    assert val == [split_of(i, 0.1) == "val" for i in ids]
    assert all(split_of(i, 0.0) == "train" for i in ids[:100])
    assert split_of("scenario-1", 1.0) == "val"


def _keys(batch):
    """Identify samples by their frame (unique per scene and step here)."""
    return {tuple(np.round(f, 6)) for f in batch["frame"].numpy()}


def test_distributed_sampler_splits_the_samples_between_ranks(tmp_path, dataset):
    build_cache(dataset[0], tmp_path / "cache", OPTIONS)
    ds = CachedSamples(tmp_path / "cache", "train")
    seen = []
    for rank in range(2):
        sampler = DistributedSampler(ds, num_replicas=2, rank=rank, shuffle=True, seed=0, drop_last=True)
        loader = DataLoader(ds, sampler=sampler, batch_size=4, num_workers=1)
        keys = set()
        for batch in loader:
            assert batch["map_points"].shape[1:] == (96, 10, 3)
            keys |= _keys(batch)
        seen.append(keys)
    assert not seen[0] & seen[1]
    assert len(seen[0] | seen[1]) == 2 * (len(ds) // 2)


def test_block_batch_sampler_partitions_blocks_over_ranks():
    batches = [list(BlockBatchSampler(50, 8, block_size=4, seed=3, rank=r, world_size=3)) for r in range(3)]
    assert len({len(b) for b in batches}) == 1  # every rank the same number of batches
    flat = [i for rank in batches for batch in rank for i in batch]
    assert set(flat) == set(range(50))
    for rank in batches:
        for batch in rank:
            blocks = np.asarray(batch[: len(batch) // 4 * 4]).reshape(-1, 4)
            assert np.all(np.diff(blocks, axis=1) == 1) and np.all(blocks[:, 0] % 4 == 0)
    sampler = BlockBatchSampler(50, 8, seed=3)
    first = list(sampler)
    sampler.set_epoch(1)
    assert list(sampler) != first and len(sampler) == len(first) == 7
    assert len(BlockBatchSampler(50, 8, drop_last=True)) == len(list(BlockBatchSampler(50, 8, drop_last=True))) == 6
    with pytest.raises(ValueError, match="multiple"):
        BlockBatchSampler(50, 6, block_size=4)


def test_make_dataloader_reads_every_sample_once_per_epoch(tmp_path, dataset):
    build_cache(dataset[0], tmp_path / "cache", OPTIONS)
    ds = CachedSamples(tmp_path / "cache", "train")
    loader = make_dataloader(tmp_path / "cache", batch_size=8, block_size=4, num_workers=2)
    keys, count = set(), 0
    for batch in loader:
        assert batch["agents"].dtype == torch.float32 and batch["agents"].shape[1:] == (32, 4, 7)
        keys |= _keys(batch)
        count += len(batch["frame"])
    assert count == len(ds) == len(keys)


def test_cache_command(tmp_path, dataset):
    out = tmp_path / "cache"
    args = ["data", "cache", str(dataset[0]), "--out", str(out), "--config", "small", "--workers", "1"]
    result = CliRunner().invoke(app, [*args, "--route-order", "lanes"])
    assert result.exit_code == 0, result.output
    assert "read 8 = sampled 7 + failed 1" in " ".join(result.output.split())
    assert CachedSamples(out).config == replace(SMALL, route_order="lanes")
    assert CliRunner().invoke(app, [*args[:-4], "--config", "huge"]).exit_code != 0
    assert CliRunner().invoke(app, [*args, "--route-order", "nearest"]).exit_code != 0


def test_a_cache_saved_without_route_order_reads_with_the_lanes_order(tmp_path, dataset):
    build_cache(dataset[0], tmp_path / "cache", OPTIONS)
    assert CachedSamples(tmp_path / "cache").config == SMALL
    path = tmp_path / "cache" / "manifest.json"
    manifest = json.loads(path.read_text())
    del manifest["config"]["route_order"], manifest["options"]["config"]["route_order"]  # written before the field
    path.write_text(json.dumps(manifest))
    assert CachedSamples(tmp_path / "cache").config == replace(SMALL, route_order="lanes")
    assert CacheOptions.from_json(manifest["options"]).config.route_order == "lanes"

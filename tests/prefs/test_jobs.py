"""The stages as jobs: generate -> pairs -> judge -> info on a tiny model, resumed and refused as documented; the
same scenes from a process pool; evaluation scenarios refused; a killed job loses nothing committed."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest

from gendrive.features import SMALL
from gendrive.prefs.anchors import compute_anchors
from gendrive.prefs.generate import GenerateConfig, GuidanceConfig, run_generate
from gendrive.prefs.info import store_summary
from gendrive.prefs.judging import run_judge
from gendrive.prefs.pairs import PairConfig, run_pairs
from gendrive.train.preference_store import DATABASE, PreferenceStore, StoreError

from .conftest import K


@pytest.fixture(autouse=True)
def no_built_benchmarks(tmp_path, monkeypatch):
    """Benchmarks are looked up in an empty folder, not in the user's cache."""
    monkeypatch.setenv("GENDRIVE_BENCH_DIR", str(tmp_path / "no-benchmarks"))


@pytest.fixture(scope="module")
def anchors(prefs_cache):
    return compute_anchors(prefs_cache, "train", k=K, seed=0)


def config(cache, checkpoint, scenes: int | None = 3, **kwargs) -> GenerateConfig:
    return GenerateConfig(str(cache), "val", str(checkpoint), GuidanceConfig(1.0, 2), seed=0, scenes=scenes, **kwargs)


def test_the_stages_fill_the_store_and_resume(prefs_cache, calm_checkpoint, anchors, tmp_path):
    tiny_checkpoint, root = calm_checkpoint, tmp_path / "store"
    summary = run_generate(config(prefs_cache, tiny_checkpoint), root, anchors)
    assert (summary["chosen"], summary["done"], summary["failed"]) == (3, 3, 0)
    assert summary["stats_mean"]["endpoint_error_mean"] > 0 and summary["anchor_spread"] > 0
    again = run_generate(config(prefs_cache, tiny_checkpoint), root, anchors)
    assert (again["skipped"], again["done"]) == (3, 0)
    more = run_generate(config(prefs_cache, tiny_checkpoint, scenes=4), root, anchors)  # extends the subset
    assert (more["skipped"], more["done"]) == (3, 1)
    with pytest.raises(StoreError, match="other settings"):
        run_generate(dataclasses.replace(config(prefs_cache, tiny_checkpoint), seed=1), root, anchors)
    with PreferenceStore.open(root) as store:
        pairs = run_pairs(store, PairConfig(pairs=5, min_discrepancy=0.0))
        assert pairs["done"] == 4 and sum(pairs["pairs_by_step"].values()) == 4 * 5
        assert run_pairs(store, PairConfig(pairs=5, min_discrepancy=0.0))["skipped"] == 4
        to_judge = len(store.pairs(decided_by="judge"))
        assert to_judge > 0
        rules = run_judge(store, "rules", {"tie_margin": 0.05})
        pdm = run_judge(store, "pdm", {"tie_margin": 0.05})
        assert rules["pairs"] == pdm["pairs"] == to_judge and rules["failed"] == 0
        assert sum(rules["labels"].values()) == to_judge
        assert run_judge(store, "rules", {"tie_margin": 0.05})["pairs"] == 0
        with pytest.raises(StoreError, match=r"judge\.rules\.auto"):
            run_judge(store, "rules", {"tie_margin": 0.2})
        info = store_summary(store)
        training = store.training_pairs("rules", include_ties=True)
        scene = store.scenes()[0]
        assert store.scenario_payload(scene.scenario_id)  # the source scenario travels with the store
    assert info["scenes"] == 4 and info["samples"] == 4 * K and info["pairs"] == 20
    assert set(info["agreement"]) == {"rules/auto", "pdm/auto"}
    both = info["agreement"]["rules/auto"]["pdm/auto"]
    assert both["pairs"] == to_judge - sum(c["failed"] for c in info["labels"].values())
    assert info["agreement"]["rules/auto"]["rules/auto"]["agreement"] in (None, 1.0)
    decided = info["pairs_by_step"]["collision"] + info["pairs_by_step"]["off_road"]
    assert len(training) == to_judge + decided - info["labels"]["rules/auto"]["failed"]
    assert training.scenes.shape[1:] == (K, SMALL.num_predicted, SMALL.future_steps, 4)


def test_a_process_pool_generates_the_same_scenes(prefs_cache, tiny_checkpoint, anchors, tmp_path):
    run_generate(config(prefs_cache, tiny_checkpoint), tmp_path / "inline", anchors, workers=1)
    run_generate(config(prefs_cache, tiny_checkpoint), tmp_path / "pool", anchors, workers=2)
    with PreferenceStore.open(tmp_path / "inline") as a, PreferenceStore.open(tmp_path / "pool") as b:
        hashes = [{s.key: s.sha256 for s in store.scenes()} for store in (a, b)]
    assert hashes[0] == hashes[1] and len(hashes[0]) == 3


def test_evaluation_scenarios_are_refused_unless_forced(prefs_cache, tiny_checkpoint, anchors, tmp_path):
    ids = sorted(set(json.loads((prefs_cache / "manifest.json").read_text())["samples"]["val"]["scenario_id"]))
    bench = tmp_path / "bench"
    bench.mkdir()
    manifest = {
        "kind": "gendrive benchmark",
        "name": "sumo-300",
        "version": 1,
        "definition": {},
        "group_by": "scenario_type",
        "groups": {"any": ids},
        "data_root": None,
        "items": [{"path": "x", "format": "gendrive", "sha256": "0", "scenario_ids": ids}],
        "content_hash": "0",
    }
    (bench / "bench.json").write_text(json.dumps(manifest))
    cfg = config(prefs_cache, tiny_checkpoint, scenes=2)
    with pytest.raises(ValueError, match=r"evaluation scenarios of benchmark sumo-300.*--force"):
        run_generate(cfg, tmp_path / "store", anchors, bench_folders=[bench])
    forced = run_generate(cfg, tmp_path / "store", anchors, bench_folders=[bench], force=True)
    assert forced["evaluation_scenarios"] >= 1 and forced["done"] == forced["chosen"] == 2


def test_a_cache_of_another_config_is_refused(prefs_cache, tiny_checkpoint, anchors, tmp_path):
    other = dataclasses.replace(anchors, feature_config=dataclasses.replace(SMALL, num_map_polylines=64))
    with pytest.raises(ValueError, match=f"than the cache {prefs_cache}.*num_map_polylines: 64 vs 96"):
        run_generate(config(prefs_cache, tiny_checkpoint), tmp_path / "store", other)
    assert not (tmp_path / "store").exists()


@pytest.mark.slow
def test_a_killed_generate_loses_nothing_committed(prefs_cache, tiny_checkpoint, tmp_path):
    root = tmp_path / "store"
    anchors = compute_anchors(prefs_cache, "train", k=8, seed=0)
    anchors.save(tmp_path / "anchors.json")
    command = [
        sys.executable, "-m", "gendrive", "prefs", "generate", "--cache", str(prefs_cache), "--split", "train",
        "--checkpoint", str(tiny_checkpoint), "--out", str(root), "--anchors", str(tmp_path / "anchors.json"),
        "--iterations", "2", "--scenes", "16", "-j", "1",
    ]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    job = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)

    def committed() -> int:
        if not (root / DATABASE).exists():
            return 0
        try:
            with sqlite3.connect(root / DATABASE, timeout=5) as db:
                return db.execute("SELECT count(*) FROM scenes").fetchone()[0]
        except sqlite3.OperationalError:  # the job is creating the tables
            return 0

    deadline = time.monotonic() + 120
    while committed() < 2 and job.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    job.send_signal(signal.SIGKILL)
    job.wait()
    before = committed()
    total = 16
    assert 2 <= before < total, job.stderr.read().decode()
    with PreferenceStore.open(root) as store:
        assert store.connection.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        kept = {s.key: s.sha256 for s in store.scenes()}
        for scene in store.scenes():
            store.scene_arrays(scene)  # every committed scene's file is whole
    cfg = GenerateConfig(str(prefs_cache), "train", str(tiny_checkpoint), GuidanceConfig(1.0, 2), seed=0, scenes=16)
    resumed = run_generate(cfg, root, anchors)
    assert resumed["skipped"] == before and resumed["done"] == total - before
    with PreferenceStore.open(root) as store:
        scenes = store.scenes()
        assert len(scenes) == total == len({s.key for s in scenes})
        assert {k: v for k, v in ((s.key, s.sha256) for s in scenes) if k in kept} == kept
        assert np.all([s.num_samples == 8 for s in scenes])


def test_a_scene_that_fails_is_reported_and_retried(prefs_cache, calm_checkpoint, anchors, tmp_path):
    root = tmp_path / "store"
    run_generate(config(prefs_cache, calm_checkpoint, scenes=2), root, anchors)
    with PreferenceStore.open(root) as store:
        scene = store.scenes()[0]
        file = root / scene.file
        kept = file.read_bytes()
        file.write_bytes(kept[:100])  # a damaged scene file
        first = run_pairs(store, PairConfig(pairs=3))
        assert (first["done"], first["failed"]) == (1, 1)
        [failure] = store.failures("pairs")
        assert (
            failure["item"] == scene.key and "SHA-256 differs" in failure["reason"] and str(file) in failure["reason"]
        )
        file.write_bytes(kept)
        second = run_pairs(store, PairConfig(pairs=3))
        assert (second["skipped"], second["done"], second["failed"]) == (1, 1, 0)
        assert store.failures() == []  # the success removed the scene's failure

"""`gendrive prefs generate --ray` on a real local Ray cluster: the scenes of the local run, written by the
cluster's workers, with the paths given relative to the driver's folder (the workers run in another one)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.train.preference_store import PreferenceStore

pytestmark = pytest.mark.slow


@pytest.fixture(autouse=True)
def no_built_benchmarks(tmp_path, monkeypatch):
    monkeypatch.setenv("GENDRIVE_BENCH_DIR", str(tmp_path / "no-benchmarks"))


def generate(*extra: str) -> dict:
    args = ["prefs", "generate", "--cache", "cache", "--split", "val", "--checkpoint", "model"]
    result = CliRunner().invoke(app, [*args, "--clusters", "4", "--scenes", "2", "--iterations", "1", *extra])
    assert result.exit_code == 0, result.output
    return json.loads((Path(extra[extra.index("--out") + 1]) / "generate.json").read_text())


def test_generate_on_the_cluster_stores_the_scenes_of_a_local_run(
    ray_cluster, prefs_cache, calm_checkpoint, tmp_path, monkeypatch
):
    shutil.copytree(prefs_cache, tmp_path / "cache")
    shutil.copytree(calm_checkpoint, tmp_path / "model")
    monkeypatch.chdir(tmp_path)
    on_ray = generate("--ray", ray_cluster.address, "--out", "ray-store")
    local = generate("-j", "1", "--out", "local-store")
    assert on_ray["summary"]["done"] == local["summary"]["done"] == 2 and on_ray["summary"]["failed"] == 0
    with PreferenceStore.open("ray-store") as a, PreferenceStore.open("local-store") as b:
        assert sorted((s.key, s.sha256) for s in a.scenes()) == sorted((s.key, s.sha256) for s in b.scenes())

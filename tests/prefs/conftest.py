"""Fixtures of the preference-data tests: a small dataset and sample cache of two-lane road scenes, a tiny random
generator checkpoint, and stores built from them. Torch runs on one thread (the machines run several jobs on 2
cores; OpenMP threads spinning against each other make tiny models many times slower)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gendrive.data.shards import write_shard
from gendrive.features import SMALL
from gendrive.features.cache import CacheOptions, build_cache
from gendrive.models import GenDrive, ModelConfig, apply_overrides
from gendrive.testing import AgentSpec, make_scenario, straight_road

torch.set_num_threads(1)

#: a model small enough for quick CPU generation (`--set` strings)
TINY = ("d_model=32", "num_heads=2", "encoder_layers=1", "decoder_layers=1", "knn=12")
#: anchors (= samples per scene) in the tests
K = 4


def road_scenes(count: int = 6, seed: int = 0) -> list:
    """Two-lane road scenes: the ego in lane 0 and 2-4 others around it, at random speeds."""
    rng = np.random.default_rng(seed)
    road = straight_road(num_lanes=2, length=500.0)
    scenes = []
    for i in range(count):
        agents = [AgentSpec(x=60.0, y=0.0, speed=float(rng.uniform(4, 12)))]
        for j in range(int(rng.integers(2, 5))):
            agents.append(AgentSpec(x=75.0 + 14 * j, y=3.5 * ((j + 1) % 2), speed=float(rng.uniform(3, 12))))
        scenes.append(make_scenario(road, agents, scenario_id=f"road-{i}"))
    return scenes


@pytest.fixture(scope="session")
def prefs_dataset(tmp_path_factory):
    """A converted dataset (one shard) of `road_scenes()`."""
    root = tmp_path_factory.mktemp("prefs-dataset")
    write_shard(root / "shard-00000.arrow", road_scenes())
    return root


@pytest.fixture(scope="session")
def prefs_cache(prefs_dataset, tmp_path_factory):
    """A sample cache (SMALL sizes, 1 s stride) of `prefs_dataset`, both splits populated."""
    cache = tmp_path_factory.mktemp("prefs-cache")
    options = CacheOptions(config=SMALL, config_name="small", stride=1.0, val_fraction=0.4, unit_size=3)
    summary = build_cache(prefs_dataset, cache, options)
    assert summary.samples["train"] >= K and summary.samples["val"] >= 4
    return cache


def tiny_model(calm: bool = False) -> GenDrive:
    """A randomly initialised tiny generator on SMALL samples; `calm` scales its output layer by 0.05, so that its
    scenes stay near constant speed and heading (a random one drives anywhere: every sample fails a check)."""
    torch.manual_seed(0)
    model = GenDrive(apply_overrides(ModelConfig.small(), TINY))
    if calm:
        last = [m for m in model.denoiser.head.modules() if isinstance(m, torch.nn.Linear)][-1]
        with torch.no_grad():
            last.weight.mul_(0.05)
            last.bias.mul_(0.05)
    return model


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory):
    """`tiny_model()` saved as a checkpoint folder."""
    folder = tmp_path_factory.mktemp("tiny-checkpoint")
    tiny_model().save_pretrained(folder)
    return folder


@pytest.fixture(scope="session")
def calm_checkpoint(tmp_path_factory):
    """`tiny_model(calm=True)` saved as a checkpoint folder."""
    folder = tmp_path_factory.mktemp("calm-checkpoint")
    tiny_model(calm=True).save_pretrained(folder)
    return folder

"""`--reward rules`: the rule judge's score of each generated scene, preferring the sample that brakes behind a
stopped car to the ones that drive into it or off the road; and a two-step `gendrive train ddpo --reward rules`."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.data.shards import write_shard
from gendrive.features import SMALL
from gendrive.features.cache import CacheOptions, build_cache
from gendrive.features.dataset import CachedSamples
from gendrive.models.generator import Generation
from gendrive.prefs import rules_reward
from gendrive.prefs.judges import RulesJudge
from gendrive.sim import rewards
from gendrive.sim.rewards import RewardContext, reward_from_name
from gendrive.train.checkpoint import latest_checkpoint
from gendrive.train.ddpo import SAMPLE_INDEX

from .scenes import BRAKES, HITS, LEAVES_ROAD, stopped_car_scene


@pytest.fixture
def registered(monkeypatch):
    """The rules reward registered (the registry restored after the test)."""
    monkeypatch.setattr(rewards, "REWARDS", dict(rewards.REWARDS))
    rules_reward.register()


@pytest.fixture(scope="module")
def stopped_car_cache(tmp_path_factory):
    """A sample cache of the stopped-car scene at its current step only (the sample of `stopped_car_scene`)."""
    root = tmp_path_factory.mktemp("stopped-car")
    write_shard(root / "shard-00000.arrow", [stopped_car_scene().scenario])
    cache = tmp_path_factory.mktemp("stopped-car-cache")
    build_cache(root, cache, CacheOptions(config=SMALL, config_name="small", stride=0, val_fraction=0.0))
    return cache


def generation_of(scene, contexts: int) -> Generation:
    """The scene's S generated futures, repeated for `contexts` contexts, as the generator returns them."""

    def repeat(name):
        return torch.from_numpy(np.stack([scene.arrays[name]] * contexts))

    return Generation(repeat("actions"), repeat("states"), repeat("agent_valid"), repeat("ego_dense"))


def test_the_rules_reward_prefers_braking_to_a_collision_and_to_leaving_the_road(stopped_car_cache, registered):
    scene = stopped_car_scene()
    samples = CachedSamples(stopped_car_cache)
    assert len(samples) == 1 and samples.sample_info(0)["step"] == scene.step
    batch = samples[[0, 0]]
    batch[SAMPLE_INDEX] = torch.tensor([0, 0])
    reward = reward_from_name("rules", RewardContext(samples))
    scores = reward(batch, generation_of(scene, 2)).numpy()
    assert scores.shape == (2, 3) and np.all((scores >= 0) & (scores <= 1))
    assert np.all(scores[:, BRAKES] > 0.5)
    assert np.all(scores[:, HITS] == 0.0) and np.all(scores[:, LEAVES_ROAD] == 0.0)  # multiplicative metrics
    judged, _ = RulesJudge().score_samples(scene, np.arange(3))  # the judge's score of the same samples
    np.testing.assert_allclose(scores[0], judged, rtol=1e-6)


def test_rules_is_unknown_until_registered(stopped_car_cache, monkeypatch):
    monkeypatch.setattr(rewards, "REWARDS", {"pdm": rewards.PDMReward.from_context})
    with pytest.raises(ValueError, match="unknown reward 'rules'"):
        reward_from_name("rules", RewardContext(CachedSamples(stopped_car_cache)))


def test_train_ddpo_with_the_rules_reward_runs_two_steps(prefs_cache, calm_checkpoint, tmp_path, monkeypatch):
    monkeypatch.setattr(rewards, "REWARDS", dict(rewards.REWARDS))
    out = tmp_path / "ddpo-rules"
    args = ["train", "ddpo", "--data", str(prefs_cache), "--base", str(calm_checkpoint), "--out", str(out)]
    args += ["--reward", "rules", "--steps", "2", "--scenes", "4", "--samples-per-context", "2", "--inner", "1"]
    result = CliRunner().invoke(app, [*args, "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "reward/mean=" in result.output
    assert latest_checkpoint(out).name == "step-00000002"
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [1, 2]
    assert all(0.0 <= r["reward/min"] <= r["reward/max"] <= 1.0 for r in rows)
    assert rows[0]["reward/max"] > 0.5  # the calm generator stays on the road
    assert json.loads((out / "config.json").read_text())["ddpo"]["reward"] == "rules"

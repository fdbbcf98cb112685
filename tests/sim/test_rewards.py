import numpy as np
import pytest
import torch

from gendrive.data import ReadError
from gendrive.data.shards import write_shard
from gendrive.features import SMALL
from gendrive.features.cache import CacheOptions, build_cache
from gendrive.features.dataset import CachedSamples
from gendrive.features.spec import AgentFeature
from gendrive.models.generator import Generation
from gendrive.sim.rewards import RewardContext, reward_from_name
from gendrive.testing import AgentSpec, make_scenario, straight_road
from gendrive.train.ddpo import SAMPLE_INDEX


@pytest.fixture(scope="module")
def road_cache(tmp_path_factory):
    """A cache of two scenes on a straight two-lane road along +x, the ego in the right lane at 10 m/s."""
    road = straight_road(num_lanes=2, length=400.0)
    scenes = [
        make_scenario(
            road, [AgentSpec(x=60.0, y=0.0, speed=10.0), AgentSpec(x=120.0, y=3.5, speed=8.0)], scenario_id=f"road-{i}"
        )
        for i in range(2)
    ]
    root = tmp_path_factory.mktemp("road")
    write_shard(root / "shard-00000.arrow", scenes)
    cache = tmp_path_factory.mktemp("road-cache")
    build_cache(root, cache, CacheOptions(config=SMALL, config_name="small", stride=2.0, val_fraction=0.0))
    return cache


def plans(speed: float, yaw_rate: float, config=SMALL, dt: float = 0.1) -> np.ndarray:
    """(T, 4) an ego plan at constant speed and yaw rate in the ego frame, every `dt`."""
    t = dt * np.arange(1, round(config.future_steps * config.future_interval / dt) + 1)
    heading = yaw_rate * t
    if yaw_rate:
        x, y = speed / yaw_rate * np.sin(heading), speed / yaw_rate * (1 - np.cos(heading))
    else:
        x, y = speed * t, np.zeros_like(t)
    return np.stack([x, y, heading, np.full_like(t, speed)], axis=-1)


def scenes_of(dense: np.ndarray) -> Generation:
    """Generated scenes holding only ego plans (C, S, T, 4), as the PDM reward reads them."""
    C, S = dense.shape[:2]
    zeros = torch.zeros(C, S, SMALL.num_predicted, SMALL.future_steps, 4)
    return Generation(zeros[..., :2], zeros, torch.ones(C, SMALL.num_predicted, dtype=torch.bool), torch.tensor(dense))


def test_pdm_reward_prefers_the_lane_to_a_turn_off_the_road(road_cache):
    samples = CachedSamples(road_cache)
    reward = reward_from_name("pdm", RewardContext(samples))
    rows = [0, len(samples) - 1]
    batch = samples[rows]
    batch[SAMPLE_INDEX] = torch.tensor(rows)
    ego_now = batch["agents"][0, 0, -1]
    speed = float(torch.hypot(ego_now[AgentFeature.VX], ego_now[AgentFeature.VY]))
    dense = np.stack([np.stack([plans(speed, 0.0), plans(speed, 0.6), plans(0.0, 0.0)])] * 2)
    scores = reward(batch, scenes_of(dense)).numpy()
    assert scores.shape == (2, 3) and np.all((scores >= 0) & (scores <= 1))
    keep_lane, turn_off, stand_still = scores[:, 0], scores[:, 1], scores[:, 2]
    assert np.all(keep_lane > 0.8) and np.all(turn_off == 0.0)  # drivable area is multiplicative
    assert np.all(keep_lane > stand_still)  # progress


def test_the_reward_needs_the_source_scenarios_and_a_known_name(road_cache, tmp_path):
    samples = CachedSamples(road_cache)
    with pytest.raises(ReadError, match="--scenarios"):
        reward_from_name("pdm", RewardContext(samples, scenarios=str(tmp_path / "gone")))
    with pytest.raises(ValueError, match=r"unknown reward 'nope'.*pdm"):
        reward_from_name("nope", RewardContext(samples))
    with pytest.raises(ReadError, match="not a gendrive checkpoint or run"):  # a folder holding no evaluator
        reward_from_name(str(tmp_path), RewardContext(samples))


def test_a_plan_that_does_not_start_at_the_ego_is_refused(road_cache):
    samples = CachedSamples(road_cache)
    reward = reward_from_name("pdm", RewardContext(samples))
    batch = samples[[0]]
    batch[SAMPLE_INDEX] = torch.tensor([0])
    other = CachedSamples(road_cache)
    other.manifest["samples"]["train"]["frame"][0] = [1e4, 1e4, 0.0]  # not where the ego is
    shifted = reward_from_name("pdm", RewardContext(other))
    dense = np.stack([np.stack([plans(10.0, 0.0)])])
    assert reward(batch, scenes_of(dense)).shape == (1, 1)
    with pytest.raises(ValueError, match="does not match the ego state"):
        shifted(batch, scenes_of(dense))


def test_a_learned_reward_is_the_evaluators_score_of_every_scene_and_checks_the_generator(road_cache, tmp_path):
    import dataclasses

    from gendrive.models.config import EvaluatorConfig, ModelConfig
    from gendrive.models.evaluator import GENERATOR_KEY, SceneEvaluator
    from gendrive.models.generator import GenDrive

    generator = dataclasses.replace(ModelConfig.small(), d_model=32, num_heads=2, encoder_layers=1, decoder_layers=1)
    config = dataclasses.replace(EvaluatorConfig.small(), d_model=32, num_heads=2, encoder_layers=1, decoder_layers=1)
    torch.manual_seed(0)
    evaluator = SceneEvaluator(config).eval()
    evaluator.save_pretrained(tmp_path / "reward", extra_config={GENERATOR_KEY: {"model": generator.to_dict()}})
    GenDrive(generator).save_pretrained(tmp_path / "base")
    samples = CachedSamples(road_cache, "train")
    batch = samples[list(range(len(samples)))]
    scenes = scenes_of(np.stack([np.stack([plans(10.0, 0.0), plans(6.0, 0.05)])] * len(samples)))
    context = RewardContext(samples, generator=str(tmp_path / "base"))
    rewards = reward_from_name(str(tmp_path / "reward"), context)(batch, scenes)
    with torch.no_grad():
        expected = evaluator(batch, scenes.states).score
    assert rewards.shape == (len(samples), 2)
    torch.testing.assert_close(rewards, expected.float())
    fewer = dataclasses.replace(generator.features, num_predicted=8)
    GenDrive(dataclasses.replace(generator, features=fewer)).save_pretrained(tmp_path / "other")
    with pytest.raises(ValueError, match=r"features\.num_predicted: 8 != 16"):
        reward_from_name(str(tmp_path / "reward"), RewardContext(samples, generator=str(tmp_path / "other")))
    GenDrive(dataclasses.replace(generator, d_model=64)).save_pretrained(tmp_path / "wider")  # the same scenes
    reward_from_name(str(tmp_path / "reward"), RewardContext(samples, generator=str(tmp_path / "wider")))

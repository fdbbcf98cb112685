"""The scene evaluator R (§III-B) with tiny random weights: shapes, one batched forward for S scenes, invariance,
padding, the checkpoint format and the check against a generator's config."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from gendrive.data import ReadError
from gendrive.features import SMALL
from gendrive.features.spec import FutureFeature
from gendrive.models.config import EvaluatorConfig, ModelConfig, apply_overrides, config_differences
from gendrive.models.evaluator import (
    GENERATOR_KEY,
    SceneEvaluator,
    check_generator,
    future_tracks,
    read_config,
    time_aligned_poses,
)
from gendrive.models.generator import GenDrive
from gendrive.testing import move_sample, random_batch

TINY = apply_overrides(EvaluatorConfig.small(), ["d_model=32", "num_heads=2", "knn=12"])
#: the paper's decoder; one that also sees each element at every future step in the ego's frame then; one that
#: also attends to the route; both deviations
VARIANTS = {
    "paper": TINY,
    "future_relations": dataclasses.replace(TINY, future_relations=True),
    "route": dataclasses.replace(TINY, route=True),
    "both": dataclasses.replace(TINY, future_relations=True, route=True),
}
CONFIGS = list(VARIANTS.values())
IDS = list(VARIANTS)


@pytest.fixture(scope="module", params=CONFIGS, ids=IDS)
def evaluator(request):
    torch.manual_seed(0)
    return SceneEvaluator(request.param).eval()


def scenes_of(batch: dict, num_samples: int, seed: int = 0) -> torch.Tensor:
    """(B, S, N_a, T_f, 4) perturbed copies of the logged futures, zero at padded agents."""
    gen = torch.Generator().manual_seed(seed)
    future = batch["future"].float()
    B, N, T, D = future.shape
    noise = torch.randn(B, num_samples, N, T, D, generator=gen) * torch.tensor([2.0, 1.0, 0.1, 1.0])
    valid = batch["agents_valid"][:, None, :N, -1, None, None]
    return (future[:, None] + noise.cumsum(3) * 0.3) * valid


def test_presets_have_the_papers_depths():
    paper, small = EvaluatorConfig.paper(), EvaluatorConfig.small()
    assert (paper.encoder_layers, paper.decoder_layers, paper.d_model) == (3, 3, 256)
    assert paper.features == ModelConfig.paper().features and small.features == SMALL
    assert EvaluatorConfig.from_dict(small.to_dict()) == small
    assert small.layer_config().features.history_steps == SMALL.future_steps  # the trajectory encoder runs on T_f
    with pytest.raises(ValueError, match="unknown EvaluatorConfig preset"):
        EvaluatorConfig.preset("huge")
    with pytest.raises(ValueError, match="not divisible"):
        apply_overrides(small, ["d_model=66"])


def test_s_scenes_of_b_contexts_score_in_one_forward_as_each_scene_alone(evaluator):
    batch = random_batch(SMALL, batch_size=2, seed=3)
    scenes = scenes_of(batch, 5)
    with torch.no_grad():
        together = evaluator(batch, scenes)
        alone = torch.stack(
            [
                torch.cat(
                    [
                        evaluator({k: v[b : b + 1] for k, v in batch.items()}, scenes[b : b + 1, s : s + 1]).score
                        for s in range(5)
                    ],
                    dim=1,
                )[0]
                for b in range(2)
            ]
        )
    assert together.score.shape == (2, 5) and together.ego_plan.shape == (2, 5, SMALL.future_steps, 4)
    torch.testing.assert_close(together.score, alone, rtol=1e-4, atol=1e-5)
    assert together.score.std() > 0  # different scenes, different scores


def test_scores_do_not_change_under_a_global_rotation_and_translation(evaluator):
    batch = random_batch(SMALL, batch_size=2, seed=5)
    scenes = scenes_of(batch, 3)
    angle, shift = 0.9, (120.0, -40.0)
    moved = move_sample({**batch, "future": scenes[:, 0]}, angle, shift)
    c, s = np.cos(angle), np.sin(angle)
    turned = scenes.clone()
    x, y = scenes[..., FutureFeature.X], scenes[..., FutureFeature.Y]
    turned[..., FutureFeature.X] = c * x - s * y + shift[0]
    turned[..., FutureFeature.Y] = s * x + c * y + shift[1]
    turned[..., FutureFeature.HEADING] = scenes[..., FutureFeature.HEADING] + angle
    with torch.no_grad():
        a, b = evaluator(batch, scenes).score, evaluator(moved, turned).score
    torch.testing.assert_close(a, b, rtol=1e-3, atol=1e-4)


def test_padded_agents_futures_do_not_change_the_scores(evaluator):
    batch = random_batch(SMALL, batch_size=1, seed=7, num_agents=5)
    scenes = scenes_of(batch, 2)
    noisy = scenes.clone()
    noisy[:, :, 5:] = torch.randn_like(noisy[:, :, 5:]) * 50  # agents 5 ... N_a - 1 are padding
    with torch.no_grad():
        torch.testing.assert_close(evaluator(batch, scenes).score, evaluator(batch, noisy).score)
        moved_ego = scenes.clone()
        moved_ego[:, :, 0, :, FutureFeature.Y] += 3.0
        assert not torch.allclose(evaluator(batch, scenes).score, evaluator(batch, moved_ego).score)


@pytest.mark.parametrize("config", CONFIGS, ids=IDS)
def test_every_parameter_gets_a_gradient_from_both_heads(config):
    torch.manual_seed(1)
    model = SceneEvaluator(config)
    batch = random_batch(SMALL, batch_size=2, seed=1)
    out = model(batch, scenes_of(batch, 2))
    (out.score.sum() + out.ego_plan.square().mean()).backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert missing == []  # DDP needs no unused parameters


def test_future_tracks_carry_velocity_along_the_heading_and_the_agents_size():
    scenes = torch.zeros(1, 1, 2, 3, 4)
    scenes[..., FutureFeature.HEADING] = torch.pi / 2
    scenes[..., FutureFeature.SPEED] = 4.0
    tracks = future_tracks(scenes, torch.tensor([[[4.5, 2.0], [0.6, 0.6]]]))
    torch.testing.assert_close(tracks[0, 0, :, :, 3:5], torch.tensor([0.0, 4.0]).expand(2, 3, 2), atol=1e-6, rtol=0)
    assert tracks[0, 0, 1, 0, 5:].tolist() == pytest.approx([0.6, 0.6])


def test_time_aligned_poses_put_each_agent_and_the_nearest_lane_point_in_the_egos_frame_at_each_step():
    scenes = torch.zeros(1, 1, 2, 2, 4)
    scenes[0, 0, 0, :, FutureFeature.X] = torch.tensor([5.0, 10.0])  # the ego drives along x
    scenes[0, 0, 0, 1, FutureFeature.HEADING] = torch.pi / 2  # and faces +y at the second step
    scenes[0, 0, 1, :, FutureFeature.X] = torch.tensor([8.0, 10.0])  # the other agent: 3 m ahead, then on the ego
    scenes[0, 0, 1, :, FutureFeature.Y] = torch.tensor([0.0, 2.0])
    points = torch.zeros(1, 2, 3, 3)
    points[0, 0, :, 0] = torch.tensor([0.0, 5.0, 10.0])  # a lane along x, 1 m to the ego's left
    points[0, 0, :, 1] = 1.0
    points[0, 1] = 50.0  # a polyline whose points are all padding
    valid = torch.tensor([[[True, True, True], [False, False, False]]])
    poses = time_aligned_poses(scenes, points, valid)
    assert poses.shape == (1, 1, 2 + 2, 2, 3)
    torch.testing.assert_close(poses[0, 0, 0], torch.zeros(2, 3))  # the ego to itself
    expected_agent = torch.tensor([[3.0, 0.0, 0.0], [2.0, 0.0, -torch.pi / 2]])  # 2 m ahead once it faces +y
    torch.testing.assert_close(poses[0, 0, 1], expected_agent, atol=1e-5, rtol=0)
    expected_lane = torch.tensor([[0.0, 1.0, 0.0], [1.0, 0.0, -torch.pi / 2]])  # nearest points (5, 1), (10, 1)
    torch.testing.assert_close(poses[0, 0, 2], expected_lane, atol=1e-5, rtol=0)


def test_the_paper_config_has_neither_deviation_and_old_configs_read_without_them():
    for preset in (EvaluatorConfig.paper(), EvaluatorConfig.small()):
        assert not preset.future_relations and not preset.route
    data = TINY.to_dict()
    del data["future_relations"], data["route"]  # a checkpoint written before the fields existed
    assert EvaluatorConfig.from_dict(data) == TINY
    assert "future_relation.mlp.0.weight" not in SceneEvaluator(TINY).state_dict()
    assert "future_relation.mlp.0.weight" in SceneEvaluator(VARIANTS["future_relations"]).state_dict()
    assert not any(k.startswith("route.") for k in SceneEvaluator(TINY).state_dict())


def test_with_the_route_the_scores_depend_on_it_and_without_it_they_do_not():
    batch = random_batch(SMALL, batch_size=1, seed=11)
    scenes = scenes_of(batch, 3)
    other = {**batch, "route_points": batch["route_points"].flip(1), "route_valid": batch["route_valid"].flip(1)}
    other["route_points"] = other["route_points"] + torch.tensor([0.0, 4.0, 0.0])  # the route 4 m to the left
    torch.manual_seed(0)
    paper, route = SceneEvaluator(TINY).eval(), SceneEvaluator(VARIANTS["route"]).eval()
    with torch.no_grad():
        torch.testing.assert_close(paper(batch, scenes).score, paper(other, scenes).score)
        assert not torch.allclose(route(batch, scenes).score, route(other, scenes).score)


def test_a_scene_of_the_wrong_size_is_refused(evaluator):
    batch = random_batch(SMALL, batch_size=1)
    with pytest.raises(ValueError, match="scenes must be"):
        evaluator(batch, torch.zeros(1, 2, SMALL.num_predicted - 1, SMALL.future_steps, 4))


def test_a_checkpoint_round_trips_and_is_checked_against_the_generator(evaluator, tmp_path):
    generator = dataclasses.replace(ModelConfig.small(), d_model=32, num_heads=2)
    evaluator.save_pretrained(tmp_path / "ev", extra_config={GENERATOR_KEY: {"model": generator.to_dict()}})
    loaded = SceneEvaluator.from_pretrained(tmp_path / "ev")
    batch = random_batch(SMALL, batch_size=1)
    with torch.no_grad():
        torch.testing.assert_close(
            loaded(batch, scenes_of(batch, 2)).score, evaluator(batch, scenes_of(batch, 2)).score
        )
    assert read_config(tmp_path / "ev")[0] == evaluator.config
    assert check_generator(tmp_path / "ev", generator) == evaluator.config
    wider = dataclasses.replace(generator, d_model=64, decoder_layers=4)  # other layers, the same scenes
    assert check_generator(tmp_path / "ev", wider) == evaluator.config
    fewer = dataclasses.replace(generator, features=dataclasses.replace(SMALL, num_predicted=8))
    with pytest.raises(ValueError, match=r"features.num_predicted: 8 != 16"):
        check_generator(tmp_path / "ev", fewer)
    assert config_differences(generator, wider) == ["d_model: 32 != 64", "decoder_layers: 2 != 4"]
    # a generator checkpoint is no evaluator, and an evaluator without its generator cannot be checked
    GenDrive(generator).save_pretrained(tmp_path / "gen")
    with pytest.raises(ReadError, match="not a scene evaluator"):
        SceneEvaluator.from_pretrained(tmp_path / "gen")
    evaluator.save_pretrained(tmp_path / "bare")
    with pytest.raises(ReadError, match="records no generator"):
        check_generator(tmp_path / "bare", generator)
    config = json.loads((tmp_path / "ev" / "config.json").read_text())
    assert set(config) == {"evaluator", GENERATOR_KEY}

"""The ego-state perturbation: a rigid change of frame for the scene, a target that returns to the log."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from gendrive.features.dataset import CachedSamples
from gendrive.features.frames import heading_to_global, to_global
from gendrive.features.spec import AgentFeature, FutureFeature, MapFeature
from gendrive.train.perturbation import EgoPerturbation, perturb_ego

ALWAYS = EgoPerturbation(probability=1.0, lateral=1.5, heading=0.15, return_s=3.0)


@pytest.fixture
def batch(small_cache):
    samples = CachedSamples(small_cache, "train")
    return {k: torch.as_tensor(v) for k, v in samples.read(np.arange(len(samples))).items()}


def _perturbed(batch, config=ALWAYS, seed=0):
    out, chosen = perturb_ego(batch, config, 0.5, torch.Generator().manual_seed(seed))
    assert bool(chosen.any()), "the fixture's egos move: some must be perturbed"
    return out, chosen.numpy()


def _global(points: torch.Tensor, frame: torch.Tensor) -> np.ndarray:
    return to_global(points.double().numpy(), frame.numpy())


def test_off_leaves_the_batch_unchanged(batch):
    out, chosen = perturb_ego(batch, EgoPerturbation(probability=0.0), 0.5, torch.Generator().manual_seed(0))
    assert not chosen.any()
    for key, value in batch.items():
        assert torch.equal(out[key], value), key


def test_the_scene_stays_where_it_was_in_the_world(batch):
    out, _ = _perturbed(batch)
    for key, valid in (("map_points", "map_valid"), ("route_points", "route_valid")):
        m = batch[valid].numpy()
        before = _global(batch[key][..., :2], batch["frame"])[m]
        after = _global(out[key][..., :2], out["frame"])[m]
        np.testing.assert_allclose(after, before, atol=1e-4)
        heading_before = heading_to_global(batch[key][..., MapFeature.HEADING].double().numpy(), batch["frame"])[m]
        heading_after = heading_to_global(out[key][..., MapFeature.HEADING].double().numpy(), out["frame"])[m]
        np.testing.assert_allclose(np.cos(heading_after - heading_before), 1.0, atol=1e-6)
    others = batch["agents_valid"][:, 1:].numpy()
    before = _global(batch["agents"][:, 1:, :, :2], batch["frame"])[others]
    after = _global(out["agents"][:, 1:, :, :2], out["frame"])[others]
    np.testing.assert_allclose(after, before, atol=1e-4)
    speed = lambda a: torch.hypot(a[..., AgentFeature.VX], a[..., AgentFeature.VY]).numpy()  # noqa: E731
    np.testing.assert_allclose(speed(out["agents"][:, 1:])[others], speed(batch["agents"][:, 1:])[others], atol=1e-4)
    future = batch["future_valid"][:, 1:].numpy()
    before = _global(batch["future"][:, 1:, :, :2], batch["frame"])[future]
    after = _global(out["future"][:, 1:, :, :2], out["frame"])[future]
    np.testing.assert_allclose(after, before, atol=1e-4)


def test_the_ego_moves_and_its_target_returns_to_the_log(batch):
    out, chosen = _perturbed(batch)
    frame_shift = np.hypot(*(out["frame"][:, :2] - batch["frame"][:, :2]).numpy().T)
    assert (frame_shift[chosen] > 0).all() and (frame_shift[~chosen] == 0).all()
    assert frame_shift.max() <= ALWAYS.lateral + 1e-9
    # the ego's history moved with it: unchanged in its own frame
    assert torch.equal(out["agents"][:, 0], batch["agents"][:, 0])
    # from T_r on the target is the logged future, in the world
    t = 0.5 * np.arange(1, batch["future"].shape[2] + 1)
    back = t >= ALWAYS.return_s
    logged = _global(batch["future"][:, 0, :, :2], batch["frame"])
    target = _global(out["future"][:, 0, :, :2], out["frame"])
    np.testing.assert_allclose(target[:, back], logged[:, back], atol=1e-4)
    # before it, the target lies between the log carried along at the new pose and the log
    early = np.hypot(*(target[:, 0] - logged[:, 0]).T)
    assert (early[chosen] > 0).any() and (early <= frame_shift + 0.1 * 0.5 * 40).all()
    # speeds are the logged ones; headings follow the path's direction back to the log
    assert torch.equal(out["future"][..., FutureFeature.SPEED], batch["future"][..., FutureFeature.SPEED])


def test_deterministic_and_a_different_seed_differs(batch):
    a, _ = _perturbed(batch, seed=3)
    b, _ = _perturbed(batch, seed=3)
    c, _ = _perturbed(batch, seed=4)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not torch.equal(a["frame"], c["frame"])


def test_slow_egos_and_unobserved_futures_are_left_alone(batch):
    slow = dataclasses.replace(ALWAYS, min_speed=1e3)
    out, chosen = perturb_ego(batch, slow, 0.5, torch.Generator().manual_seed(0))
    assert not chosen.any() and all(torch.equal(out[k], batch[k]) for k in batch)
    hidden = dict(batch, future_valid=batch["future_valid"].clone())
    hidden["future_valid"][:, 0, -1] = False
    _, chosen = perturb_ego(hidden, ALWAYS, 0.5, torch.Generator().manual_seed(0))
    assert not chosen.any()


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="probability"):
        EgoPerturbation(probability=1.5)
    with pytest.raises(ValueError, match="return_s"):
        EgoPerturbation(probability=0.5, return_s=0.0)


def test_training_with_perturbation_runs_and_records_it(tiny_args):
    from gendrive.train.base import train

    args = tiny_args(max_steps=3, perturb=1.0, val_every=0)
    metrics = train(args)
    assert np.isfinite(metrics["loss"])
    saved = json.loads((Path(args.out) / "config.json").read_text())["train"]
    assert saved["perturb"] == 1.0 and saved["perturb_lateral"] == 1.0

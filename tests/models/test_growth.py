"""Growing a trained generator deeper: the grown model computes the source's function, then trains its new blocks."""

import dataclasses

import pytest
import torch

from gendrive.models.config import ModelConfig
from gendrive.models.generator import GenDrive
from gendrive.models.growth import grow_state, grows
from gendrive.testing import random_batch

SOURCE = dataclasses.replace(ModelConfig.small(), d_model=32, num_heads=2, encoder_layers=1, decoder_layers=1, knn=12)
DEEPER = dataclasses.replace(SOURCE, encoder_layers=3, decoder_layers=2)


def grown_pair() -> tuple[GenDrive, GenDrive]:
    torch.manual_seed(0)
    source = GenDrive(SOURCE).eval()
    torch.manual_seed(1)
    target = GenDrive(DEEPER).eval()
    target.load_state_dict(grow_state(source.state_dict(), SOURCE, target.state_dict(), DEEPER))
    return source, target


def test_a_grown_model_generates_and_trains_exactly_as_its_source():
    source, target = grown_pair()
    batch = random_batch(SOURCE.features, batch_size=3, seed=4)
    a = source.generate(batch, num_samples=2, generator=torch.Generator().manual_seed(7))
    b = target.generate(batch, num_samples=2, generator=torch.Generator().manual_seed(7))
    torch.testing.assert_close(b.states, a.states, rtol=1e-5, atol=1e-5)
    k, noise = torch.tensor([1, 5, 9]), torch.randn(3, SOURCE.features.num_predicted, SOURCE.features.future_steps, 2)
    torch.testing.assert_close(target(batch, k, noise).loss, source(batch, k, noise).loss, rtol=1e-5, atol=1e-6)


def test_the_added_blocks_learn_from_the_first_step():
    _, target = grown_pair()
    batch = random_batch(SOURCE.features, batch_size=2, seed=3)
    k, noise = torch.tensor([2, 8]), torch.randn(2, SOURCE.features.num_predicted, SOURCE.features.future_steps, 2)
    target.train()
    target(batch, k, noise).loss.backward()
    zeroed = [target.encoder.layers[2].mlp.proj, target.denoiser.blocks[1].scene_attn.out]
    assert all(torch.count_nonzero(m.weight) == 0 for m in zeroed)  # identity blocks at the start
    assert all(m.weight.grad is not None and m.weight.grad.abs().sum() > 0 for m in zeroed)  # that get gradients


def test_only_depth_may_grow_and_the_refusal_names_the_reason():
    assert grows(SOURCE, DEEPER) and not grows(DEEPER, SOURCE) and not grows(SOURCE, SOURCE)
    with pytest.raises(ValueError, match=r"not removed \(encoder_layers: 3 > 1; decoder_layers: 2 > 1\)"):
        grow_state(GenDrive(DEEPER).state_dict(), DEEPER, GenDrive(SOURCE).state_dict(), SOURCE)
    wider = dataclasses.replace(DEEPER, d_model=64)
    with pytest.raises(ValueError, match=r"no weight .* of shape .*other config differences: d_model: 32 != 64"):
        grow_state(GenDrive(SOURCE).state_dict(), SOURCE, GenDrive(wider).state_dict(), wider)

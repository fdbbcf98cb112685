import dataclasses
import math

import pytest
import torch

from gendrive.data import ReadError
from gendrive.features import SMALL, FutureFeature
from gendrive.models.config import ModelConfig
from gendrive.models.dynamics import state_from_history
from gendrive.models.frames import rotate
from gendrive.models.generator import GenDrive, denoising_loss
from gendrive.testing import move_sample, random_batch

TINY = dataclasses.replace(ModelConfig.small(), d_model=32, num_heads=2, encoder_layers=1, decoder_layers=2, knn=12)


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return GenDrive(TINY).eval()


def test_generate_returns_s_scenes_per_sample_from_one_encoding(model):
    batch = random_batch(SMALL, batch_size=2, seed=0, num_agents=6)
    calls = []
    hook = model.encoder.register_forward_hook(lambda *_: calls.append(1))
    try:
        gen = model.generate(batch, num_samples=5, generator=torch.Generator().manual_seed(0))
    finally:
        hook.remove()
    assert len(calls) == 1
    na, tf = SMALL.num_predicted, SMALL.future_steps
    assert gen.actions.shape == (2, 5, na, tf, 2) and gen.states.shape == (2, 5, na, tf, 4)
    assert gen.ego_plan.shape == (2, 5, tf, 4) and gen.ego_dense.shape == (2, 5, tf * TINY.substeps, 4)
    assert gen.agent_valid[:, :6].all() and not gen.agent_valid[:, 6:].any()
    torch.testing.assert_close(gen.ego_dense[:, :, TINY.substeps - 1 :: TINY.substeps], gen.ego_plan)
    assert not torch.allclose(gen.ego_plan[:, 0], gen.ego_plan[:, 1])  # the S samples differ
    # every scene starts from the agents' current states
    first = model.dynamics.rollout(state_from_history(batch["agents"][:, :na])[:, None], gen.actions[..., :1, :])
    torch.testing.assert_close(first[..., 0, :], gen.states[..., 0, :])


def test_sampling_is_deterministic_under_a_seed(model):
    batch = random_batch(SMALL, batch_size=1, seed=1)
    a = model.generate(batch, 3, torch.Generator().manual_seed(42)).states
    b = model.generate(batch, 3, torch.Generator().manual_seed(42)).states
    c = model.generate(batch, 3, torch.Generator().manual_seed(43)).states
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert not torch.allclose(a, c)


def test_padded_agents_do_not_change_the_denoised_actions_of_real_ones(model):
    batch = random_batch(SMALL, batch_size=2, seed=2, num_agents=5)
    with torch.no_grad():
        enc = model.encoder(batch)
        current = state_from_history(batch["agents"][:, : SMALL.num_predicted])
        ctx = model.denoiser.prepare(enc, current)
        noisy = torch.randn(2, 3, SMALL.num_predicted, SMALL.future_steps, 2)
        other = noisy.clone()
        other[:, :, 5:] = 10 * torch.randn_like(other[:, :, 5:])
        ref, out = model.denoiser(ctx, noisy, 4), model.denoiser(ctx, other, 4)
    torch.testing.assert_close(out[:, :, :5], ref[:, :, :5], atol=1e-5, rtol=1e-5)
    assert not torch.allclose(out[:, :, 5:], ref[:, :, 5:])


def test_generated_scenes_are_equivariant_to_a_global_rotation_and_translation(model):
    batch = random_batch(SMALL, batch_size=2, seed=3)
    angle, shift = 1.1, torch.tensor([25.0, -60.0])
    ref = model.generate(batch, 2, torch.Generator().manual_seed(0))
    moved = model.generate(move_sample(batch, angle, tuple(shift.tolist())), 2, torch.Generator().manual_seed(0))
    real = ref.agent_valid[:, None].expand(-1, 2, -1)
    torch.testing.assert_close(moved.actions[real], ref.actions[real], atol=1e-3, rtol=1e-3)
    xy = rotate(ref.states[..., :2], torch.tensor(angle)) + shift
    torch.testing.assert_close(moved.states[..., :2][real], xy[real], atol=1e-2, rtol=1e-3)


def test_loss_is_zero_for_perfect_predictions_and_ignores_masked_steps():
    future = torch.randn(2, 4, 10, 4)
    mask = torch.rand(2, 4, 10) > 0.5
    pred = future.clone()
    pred[..., FutureFeature.HEADING] += 2 * math.pi  # headings compare modulo 2π
    pred[~mask] += 100.0  # unobserved steps do not count
    assert denoising_loss(pred, future, mask) < 1e-5
    pred[mask] += 0.5
    # Smooth-L1 (β = 1) of 0.5 on each of the 4 channels: 4 × 0.5 × 0.5² = 0.5
    torch.testing.assert_close(denoising_loss(pred, future, mask), torch.tensor(0.5), atol=1e-4, rtol=0)


def test_ego_loss_weight_weights_the_ego_steps_in_the_mean():
    future = torch.zeros(1, 3, 10, 4)
    mask = torch.ones(1, 3, 10, dtype=torch.bool)
    pred = future.clone()
    pred[:, 0, :, FutureFeature.X] = 0.5  # the ego is off by 0.5 m (Smooth-L1 0.125 a step), the others exact
    torch.testing.assert_close(denoising_loss(pred, future, mask), torch.tensor(0.125 / 3))
    # ego steps weighted 4: (4 x 0.125) / (4 + 2) per step
    torch.testing.assert_close(denoising_loss(pred, future, mask, ego_weight=4.0), torch.tensor(0.5 / 6))
    mask[:, 1:] = False  # only the ego observed: the weight cancels out
    torch.testing.assert_close(denoising_loss(pred, future, mask, ego_weight=4.0), torch.tensor(0.125))
    assert denoising_loss(pred, future, torch.zeros_like(mask), ego_weight=4.0) == 0
    with pytest.raises(ValueError, match="ego_loss_weight"):
        dataclasses.replace(TINY, ego_loss_weight=0.0)


def test_training_targets_roll_out_to_the_logged_future():
    model = GenDrive(TINY)
    batch = random_batch(SMALL, batch_size=3, seed=4)
    t = model.targets(batch)
    states = model.dynamics.rollout(t.current_state, model.scaler.unnormalize(t.actions))
    assert denoising_loss(states, t.future, t.mask) < 0.01  # the inverse is (nearly) exact on this data
    assert (t.mask <= batch["future_valid"]).all()


def test_overfitting_one_batch_drives_the_loss_down():
    torch.manual_seed(0)
    model = GenDrive(TINY)
    batch = random_batch(SMALL, batch_size=2, seed=5, num_agents=6)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(0)
    na, tf = SMALL.num_predicted, SMALL.future_steps
    k = torch.tensor([3, 7])
    noise = torch.randn(2, na, tf, 2, generator=gen)
    losses = []
    for _ in range(40):
        loss = model(batch, k, noise).loss
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.1 * losses[0], (losses[0], losses[-1])


def test_save_and_load_round_trip(tmp_path, model):
    batch = random_batch(SMALL, batch_size=1, seed=6)
    model.save_pretrained(tmp_path, extra_config={"train": {"lr": 1.0}})
    loaded = GenDrive.from_pretrained(tmp_path).eval()
    assert loaded.config == model.config
    a = model.generate(batch, 2, torch.Generator().manual_seed(1)).states
    b = loaded.generate(batch, 2, torch.Generator().manual_seed(1)).states
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(ReadError, match=r"config\.json"):
        GenDrive.from_pretrained(tmp_path)


def test_guided_generation_lowers_the_guidance_cost(model):
    batch = random_batch(SMALL, batch_size=2, seed=7)

    def ego_stops(states):  # distance travelled by the ego: guidance towards stopping
        return states[:, :, 0, -1, FutureFeature.X] ** 2

    # an untrained denoiser ignores its input, so only the last step's shift would show: give it a variance floor
    plain = model.generate(batch, 4, torch.Generator().manual_seed(0), min_std=0.3)
    guided = model.generate(
        batch, 4, torch.Generator().manual_seed(0), guidance=ego_stops, guidance_scale=1e-3, min_std=0.3
    )
    assert (ego_stops(guided.states) < ego_stops(plain.states)).all()


def test_stored_chain_rescores_to_the_same_ego_log_probabilities(model):
    """What DDPO does (Eq. 6): replay a stored chain through the denoiser and re-score each ego transition."""
    batch = random_batch(SMALL, batch_size=1, seed=8)
    na, K = SMALL.num_predicted, TINY.diffusion_steps
    ego = torch.zeros(1, 1, na, 1, 1, dtype=torch.bool)
    ego[:, :, 0] = True
    gen = model.generate(batch, 2, torch.Generator().manual_seed(0), return_chain=True, log_prob_mask=ego)
    assert gen.chain.shape == (K + 1, 1, 2, na, SMALL.future_steps, 2) and gen.log_probs.shape == (K, 1, 2)
    torch.testing.assert_close(model.scaler.unnormalize(gen.chain[-1]), gen.actions)
    with torch.no_grad():
        ctx = model.denoiser.prepare(model.encoder(batch), state_from_history(batch["agents"][:, :na]))
        for i, k in enumerate(model.schedule.timesteps):
            pred = model.denoiser(ctx, gen.chain[i], k)
            step = model.schedule.step(pred, k, gen.chain[i], prev_sample=gen.chain[i + 1], log_prob_mask=ego)
            torch.testing.assert_close(step.log_prob, gen.log_probs[i], atol=1e-3, rtol=1e-4)
    assert (gen.log_probs[-1] == 0).all() and (gen.log_probs[:-1] != 0).all()  # k = 1 is deterministic

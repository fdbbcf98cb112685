import math

import pytest
import torch

from gendrive.models.diffusion import DiffusionSchedule, cosine_betas, gaussian_log_prob


def test_cosine_schedule_decays_from_clean_to_nearly_pure_noise():
    sched = DiffusionSchedule(num_steps=10)
    abar = sched.alphas_cumprod
    assert abar.shape == (11,) and abar[0] == 1.0
    assert (abar[1:] < abar[:-1]).all()
    assert abar[-1] < 1e-3  # a_K is (almost) independent of a_0
    betas = cosine_betas(10)
    assert betas[0] == 0 and (betas[1:] > 0).all() and (betas <= 0.999).all()
    # ᾱ_k = Π (1 - β): the schedule is the Nichol & Dhariwal closed form until the β clip binds (last step)
    f = torch.cos((torch.arange(11, dtype=torch.float64) / 10 + 0.008) / 1.008 * math.pi / 2) ** 2
    torch.testing.assert_close(abar[:10].double(), (f / f[0])[:10], rtol=1e-5, atol=1e-7)
    assert sched.timesteps == list(range(10, 0, -1))


@pytest.mark.parametrize("k", [1, 2, 5, 10])
def test_posterior_equals_bayes_rule_on_the_forward_process(k):
    """Eqs. (1)-(2) = the product of q(a_k | a_{k-1}) = N(√α_k a_{k-1}, β_k) and q(a_{k-1} | a_0)."""
    sched = DiffusionSchedule(num_steps=10)
    a0, ak = torch.randn(3, 4, 2, dtype=torch.float64), torch.randn(3, 4, 2, dtype=torch.float64)
    mean, var = sched.posterior(a0.float(), ak.float(), k)
    alpha, beta = sched.alphas[k].double(), sched.betas[k].double()
    prev_abar = sched.alphas_cumprod[k - 1].double()
    if k == 1:  # q(a_0 | a_0) is a point mass
        torch.testing.assert_close(mean.double(), a0, atol=1e-5, rtol=0)
        assert var == 0
        return
    precision = alpha / beta + 1 / (1 - prev_abar)
    expected = (alpha.sqrt() * ak / beta + prev_abar.sqrt() * a0 / (1 - prev_abar)) / precision
    torch.testing.assert_close(mean.double(), expected, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(var.double(), 1 / precision, atol=1e-7, rtol=1e-5)


def test_reverse_step_with_the_true_clean_sample_lands_on_the_forward_marginal():
    """Schedule/posterior consistency: a_k ~ q(a_k | a_0), then a_{k-1} ~ p(. | a_k, â_0 = a_0) ~ q(a_{k-1} | a_0)."""
    sched = DiffusionSchedule(num_steps=10, clip_sample=0)
    gen = torch.Generator().manual_seed(0)
    a0 = torch.tensor([0.7, -1.2]).expand(200_000, 1, 1, 2)
    for k in (2, 6, 10):
        ak = sched.add_noise(a0, torch.randn(a0.shape, generator=gen), k)
        prev = sched.step(a0, k, ak, generator=gen).prev_sample
        abar_prev = sched.alphas_cumprod[k - 1]
        torch.testing.assert_close(prev.mean(0).flatten(), abar_prev.sqrt() * a0[0].flatten(), atol=0.01, rtol=0)
        torch.testing.assert_close(prev.var(0).flatten(), (1 - abar_prev).expand(2), atol=0.01, rtol=0.02)


def test_step_log_prob_equals_torch_normal_and_rescoring_reproduces_it():
    sched = DiffusionSchedule(num_steps=10)
    gen = torch.Generator().manual_seed(1)
    pred, ak = torch.randn(2, 3, 5, 4, 2, generator=gen), torch.randn(2, 3, 5, 4, 2, generator=gen)
    out = sched.step(pred, 4, ak, generator=gen)
    mean, var = sched.posterior(pred, ak, 4)
    expected = torch.distributions.Normal(mean, var.sqrt()).log_prob(out.prev_sample).sum(dim=(-3, -2, -1))
    assert out.log_prob.shape == (2, 3)
    torch.testing.assert_close(out.log_prob, expected)
    again = sched.step(pred, 4, ak, prev_sample=out.prev_sample)
    torch.testing.assert_close(again.log_prob, out.log_prob)
    ego = torch.zeros(1, 1, 5, 1, 1, dtype=torch.bool)
    ego[..., 0, :, :] = True
    masked = sched.step(pred, 4, ak, prev_sample=out.prev_sample, log_prob_mask=ego)
    normal = torch.distributions.Normal(mean[:, :, 0], var.sqrt())
    torch.testing.assert_close(masked.log_prob, normal.log_prob(out.prev_sample[:, :, 0]).sum(dim=(-2, -1)))


def test_gradients_reach_the_denoiser_output_through_the_rescored_log_prob():
    sched = DiffusionSchedule(num_steps=10)
    pred = torch.randn(1, 1, 2, 3, 2, requires_grad=True)
    ak, prev = torch.randn(1, 1, 2, 3, 2), torch.randn(1, 1, 2, 3, 2)
    sched.step(pred, 3, ak, prev_sample=prev).log_prob.sum().backward()
    assert pred.grad is not None and pred.grad.abs().sum() > 0


def test_last_step_is_deterministic_unless_a_minimum_std_is_set():
    sched = DiffusionSchedule(num_steps=10, clip_sample=1.0)
    pred, a1 = 3 * torch.randn(1, 1, 2, 3, 2), torch.randn(1, 1, 2, 3, 2)
    out = sched.step(pred, 1, a1, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(out.prev_sample, pred.clamp(-1, 1))  # a_0 = μ_1 = clipped â_0
    assert (out.log_prob == 0).all()
    noisy = sched.step(pred, 1, a1, generator=torch.Generator().manual_seed(0), min_std=0.1)
    assert not torch.allclose(noisy.prev_sample, out.prev_sample)
    expected = gaussian_log_prob(noisy.prev_sample, noisy.mean, torch.tensor(0.1)).sum(dim=(-3, -2, -1))
    torch.testing.assert_close(noisy.log_prob, expected)


def test_temperature_scales_the_step_noise_and_zero_takes_the_mean():
    sched = DiffusionSchedule(num_steps=10)
    pred, ak = torch.randn(1, 2, 3, 4, 2), torch.randn(1, 2, 3, 4, 2)
    exact = sched.step(pred, 5, ak, generator=torch.Generator().manual_seed(3))
    half = sched.step(pred, 5, ak, generator=torch.Generator().manual_seed(3), temperature=0.5)
    torch.testing.assert_close(half.std, 0.5 * exact.std)
    torch.testing.assert_close(half.prev_sample - half.mean, 0.5 * (exact.prev_sample - exact.mean))  # same noise
    expected = gaussian_log_prob(half.prev_sample, half.mean, half.std).sum(dim=(-3, -2, -1))
    torch.testing.assert_close(half.log_prob, expected)  # the log-probability of what was drawn
    cold = sched.step(pred, 5, ak, generator=torch.Generator().manual_seed(4), temperature=0.0)
    torch.testing.assert_close(cold.prev_sample, cold.mean)
    a, b = (
        sched.sample(lambda a, k: torch.tanh(a), (1, 2, 3, 4, 2), torch.Generator().manual_seed(s), temperature=0.0)
        for s in (0, 1)
    )
    assert not torch.allclose(a.sample, b.sample)  # a_K still differs between seeds


def test_per_scene_noise_levels_match_scalar_levels_row_by_row():
    sched = DiffusionSchedule(num_steps=10)
    a0, noise = torch.randn(3, 2, 4, 2), torch.randn(3, 2, 4, 2)
    k = torch.tensor([1, 5, 10])
    batched = sched.add_noise(a0, noise, k)
    mean, var = sched.posterior(a0, batched, k)
    for i, ki in enumerate(k.tolist()):
        torch.testing.assert_close(batched[i], sched.add_noise(a0[i], noise[i], ki))
        m, v = sched.posterior(a0[i], batched[i], ki)
        torch.testing.assert_close(mean[i], m)
        torch.testing.assert_close(var[i].expand_as(m), v.expand_as(m))


def test_guidance_moves_the_mean_down_the_cost():
    sched = DiffusionSchedule(num_steps=10)
    pred, ak = torch.zeros(1, 1, 1, 4, 2), torch.zeros(1, 1, 1, 4, 2)
    target = torch.ones(1, 1, 1, 4, 2)

    def cost(mean):
        return ((mean - target) ** 2).sum(dim=(-3, -2, -1))

    plain = sched.step(pred, 6, ak, generator=torch.Generator().manual_seed(0))
    guided = sched.step(pred, 6, ak, generator=torch.Generator().manual_seed(0), guidance=cost, guidance_scale=2.0)
    assert cost(guided.mean) < cost(plain.mean)
    # μ̃ = μ - s σ² ∇cost(μ), ∇cost = 2 (μ - target)
    var = sched.posterior_variance[6]
    torch.testing.assert_close(guided.mean, plain.mean - 2.0 * var * 2 * (plain.mean - target))


def test_sampling_is_deterministic_under_a_seed_and_returns_the_chain():
    sched = DiffusionSchedule(num_steps=10)

    def denoise(a, k):
        return 0.5 * a

    runs = [sched.sample(denoise, (2, 3, 4, 5, 2), torch.Generator().manual_seed(7), return_chain=True) for _ in "ab"]
    torch.testing.assert_close(runs[0].sample, runs[1].sample, rtol=0, atol=0)
    other = sched.sample(denoise, (2, 3, 4, 5, 2), torch.Generator().manual_seed(8))
    assert not torch.allclose(other.sample, runs[0].sample)
    chain, log_probs = runs[0].chain, runs[0].log_probs
    assert chain.shape == (11, 2, 3, 4, 5, 2) and log_probs.shape == (10, 2, 3)
    torch.testing.assert_close(chain[-1], runs[0].sample)
    # re-scoring each stored transition reproduces the stored log-probabilities (what DDPO does)
    for i, k in enumerate(sched.timesteps):
        rescored = sched.step(denoise(chain[i], k), k, chain[i], prev_sample=chain[i + 1]).log_prob
        torch.testing.assert_close(rescored, log_probs[i])

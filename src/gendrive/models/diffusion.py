"""The diffusion process over joint actions (§III-A "Generation"), shaped like diffusers' `DDPMScheduler`.

The denoiser predicts the clean sample directly (diffusers' `prediction_type="sample"`). Noise levels are indexed
as in the paper, k = 1 ... K, with ᾱ_0 = 1 (k = 0 is the clean sample), so every array below is indexed by k.

| name here | paper | diffusers |
|---|---|---|
| `num_steps` | K | `num_train_timesteps` |
| `sample` / `a_k` | a_k | `sample` (x_t) |
| `pred_original_sample` | â_0 | `pred_original_sample` |
| `prev_sample` | a_{k-1} | `prev_sample` |
| `betas[k]`, `alphas[k]`, `alphas_cumprod[k]` | β_k, α_k, ᾱ_k | `betas[t]`, ... (t = k - 1) |

`step` is the reverse transition of Eqs. (1)-(2); it also returns the Gaussian log-probability of the transition it
took (or of a given `prev_sample`, to re-score a stored chain for DDPO, Eq. (6)) and takes an optional guidance
cost whose gradient with respect to the mean shifts the mean (classifier guidance, Dhariwal & Nichol 2021 Alg. 1,
as used for trajectories by Janner et al. 2022 and by VBD).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor, nn

#: A differentiable cost of a candidate mean: (..., N_a, T_f, 2) normalised actions -> (...) costs (lower is better).
GuidanceFn = Callable[[Tensor], Tensor]


@dataclass
class StepOutput:
    """One reverse step a_k -> a_{k-1}.

    Attributes:
        prev_sample: a_{k-1}, (..., N_a, T_f, 2).
        pred_original_sample: â_0 after clipping, (..., N_a, T_f, 2).
        mean: μ_k of Eq. (1), after guidance, (..., N_a, T_f, 2).
        std: the standard deviation used, broadcastable to `mean`.
        log_prob: (...) log p(a_{k-1} | a_k) summed over the masked elements (0 where the step is deterministic).
    """

    prev_sample: Tensor
    pred_original_sample: Tensor
    mean: Tensor
    std: Tensor
    log_prob: Tensor


@dataclass
class SampleOutput:
    """A full reverse chain a_K -> a_0.

    Attributes:
        sample: a_0, (..., N_a, T_f, 2) normalised actions.
        chain: (K + 1, ..., N_a, T_f, 2): a_K, a_{K-1}, ..., a_0 (only when requested, else None).
        log_probs: (K, ...) log p(a_{k-1} | a_k) for k = K ... 1 (only when requested, else None).
    """

    sample: Tensor
    chain: Tensor | None = None
    log_probs: Tensor | None = None


def cosine_betas(num_steps: int, offset: float = 0.008, max_beta: float = 0.999) -> Tensor:
    """The cosine schedule (Nichol & Dhariwal 2021, Eq. 17): ᾱ(k) = f(k) / f(0), f(k) = cos²((k/K + s)/(1 + s) π/2).

    Args:
        num_steps: K.
        offset: s.
        max_beta: clip of each β_k (avoids β_K = 1).

    Returns:
        (K + 1,) float64 betas with β_0 = 0, β_k = min(1 - ᾱ(k) / ᾱ(k - 1), max_beta).
    """
    k = torch.arange(num_steps + 1, dtype=torch.float64)
    f = torch.cos((k / num_steps + offset) / (1 + offset) * math.pi / 2) ** 2
    betas = (1 - f[1:] / f[:-1]).clamp(max=max_beta)
    return torch.cat([torch.zeros(1, dtype=torch.float64), betas])


class DiffusionSchedule(nn.Module):
    """Holds the noise schedule (as buffers, so it follows the model's device) and the forward/reverse steps.

    Args:
        num_steps: K.
        cosine_offset: s of the cosine schedule.
        max_beta: clip of each β_k.
        clip_sample: clip â_0 to [-clip_sample, clip_sample] in `step`; 0 disables it.
    """

    betas: Tensor
    alphas: Tensor
    alphas_cumprod: Tensor
    posterior_variance: Tensor

    def __init__(self, num_steps: int = 10, cosine_offset: float = 0.008, max_beta: float = 0.999, clip_sample=5.0):
        super().__init__()
        self.num_steps = num_steps
        self.clip_sample = clip_sample
        betas = cosine_betas(num_steps, cosine_offset, max_beta)
        alphas = 1 - betas
        alphas_cumprod = torch.cumprod(alphas, 0)  # ᾱ_0 = 1
        prev = torch.cat([torch.ones(1, dtype=torch.float64), alphas_cumprod[:-1]])
        # Eq. (2): the variance of p(a_{k-1} | a_k); 0 at k = 0 (unused) and at k = 1 (ᾱ_0 = 1).
        posterior_variance = torch.where(betas > 0, (1 - prev) / (1 - alphas_cumprod).clamp(min=1e-20) * betas, 0)
        self.register_buffer("betas", betas.float(), persistent=False)
        self.register_buffer("alphas", alphas.float(), persistent=False)
        self.register_buffer("alphas_cumprod", alphas_cumprod.float(), persistent=False)
        self.register_buffer("posterior_variance", posterior_variance.float(), persistent=False)

    @property
    def timesteps(self) -> list[int]:
        """The reverse order of noise levels: K, K-1, ..., 1."""
        return list(range(self.num_steps, 0, -1))

    def _at(self, values: Tensor, k: int | Tensor, like: Tensor) -> Tensor:
        """values[k], shaped to broadcast against `like` ((..., N_a, T_f, 2)); `k` int or (...) integer tensor."""
        if isinstance(k, int):
            if not 0 <= k <= self.num_steps:
                raise ValueError(f"noise level {k} outside [0, {self.num_steps}]")
            return values[k].to(like.dtype)
        out = values.to(like.device)[k.long()].to(like.dtype)
        return out.reshape(out.shape + (1,) * (like.dim() - out.dim()))

    def add_noise(self, original_samples: Tensor, noise: Tensor, k: int | Tensor) -> Tensor:
        """q-sample: a_k = sqrt(ᾱ_k) a_0 + sqrt(1 - ᾱ_k) ε.

        Args:
            original_samples: a_0, (..., N_a, T_f, 2).
            noise: ε ~ N(0, I), same shape.
            k: noise level, an int or a (...) integer tensor (one level per scene).

        Returns:
            a_k, same shape.
        """
        abar = self._at(self.alphas_cumprod, k, original_samples)
        return abar.sqrt() * original_samples + (1 - abar).sqrt() * noise

    def posterior(self, pred_original_sample: Tensor, sample: Tensor, k: int | Tensor) -> tuple[Tensor, Tensor]:
        """Eq. (1) mean and Eq. (2) variance of p(a_{k-1} | a_k) given â_0.

        μ_k = sqrt(ᾱ_{k-1}) β_k / (1 - ᾱ_k) â_0 + sqrt(α_k) (1 - ᾱ_{k-1}) / (1 - ᾱ_k) a_k,
        σ²_k = (1 - ᾱ_{k-1}) / (1 - ᾱ_k) β_k.

        Args:
            pred_original_sample: â_0, (..., N_a, T_f, 2).
            sample: a_k, same shape.
            k: noise level in 1 ... K (int or (...) tensor).

        Returns:
            (mean, variance): mean like `sample`, variance broadcastable to it.
        """
        if isinstance(k, int) and k < 1:
            raise ValueError(f"the reverse step needs k >= 1, got {k}")
        kk = k - 1
        abar = self._at(self.alphas_cumprod, k, sample)
        abar_prev = self._at(self.alphas_cumprod, kk, sample)
        beta = self._at(self.betas, k, sample)
        alpha = self._at(self.alphas, k, sample)
        coef_a0 = abar_prev.sqrt() * beta / (1 - abar)
        coef_ak = alpha.sqrt() * (1 - abar_prev) / (1 - abar)
        return coef_a0 * pred_original_sample + coef_ak * sample, self._at(self.posterior_variance, k, sample)

    def step(
        self,
        pred_original_sample: Tensor,
        k: int | Tensor,
        sample: Tensor,
        generator: torch.Generator | None = None,
        prev_sample: Tensor | None = None,
        guidance: GuidanceFn | None = None,
        guidance_scale: float = 1.0,
        min_std: float = 0.0,
        log_prob_mask: Tensor | None = None,
        temperature: float = 1.0,
    ) -> StepOutput:
        """One reverse step of Eqs. (1)-(2), with the log-probability of the transition.

        Args:
            pred_original_sample: â_0 from the denoiser, (..., N_a, T_f, 2) normalised actions.
            k: current noise level in 1 ... K (int, or a (...) tensor when re-scoring steps of mixed levels).
            sample: a_k, same shape.
            generator: source of the step's noise (ignored when `prev_sample` is given).
            prev_sample: re-score this a_{k-1} instead of drawing one (DDPO's ratio, Eq. (6)).
            guidance: a differentiable cost of the mean; the mean moves by -guidance_scale σ²_k ∇_μ cost.
            guidance_scale: the guidance step size.
            min_std: lower bound of the step's standard deviation (0 keeps the exact Eq. (2); at k = 1 the step is
                then deterministic, a_0 = μ_1 = â_0, and its log-probability is 0 by convention).
            log_prob_mask: bool, broadcastable to `sample`: which elements count in `log_prob` (e.g. the ego's
                actions only, as in Eq. (6)); None counts all.
            temperature: τ, multiplies the step's standard deviation (1: Eq. (2) exactly; τ < 1 is low-temperature
                sampling, a deviation from the paper for planning: a_{k-1} ~ N(μ_k, τ² σ²_k), `log_prob` under it).

        Returns:
            `StepOutput`; `log_prob` is summed over the last three axes (N_a, T_f, 2).
        """
        if self.clip_sample > 0:
            pred_original_sample = pred_original_sample.clamp(-self.clip_sample, self.clip_sample)
        mean, variance = self.posterior(pred_original_sample, sample, k)
        variance = variance.clamp(min=min_std**2)
        if guidance is not None:
            with torch.enable_grad():
                probe = mean.detach().requires_grad_(True)
                grad = torch.autograd.grad(guidance(probe).sum(), probe)[0]
            mean = mean - guidance_scale * variance * grad
        std = variance.sqrt() * temperature
        if prev_sample is None:
            noise = torch.randn(sample.shape, generator=generator, device=_device(generator, sample.device))
            prev_sample = mean + std * noise.to(device=sample.device, dtype=sample.dtype)
        log_prob = gaussian_log_prob(prev_sample, mean, std)
        if log_prob_mask is not None:
            log_prob = log_prob * log_prob_mask
        return StepOutput(prev_sample, pred_original_sample, mean, std, log_prob.sum(dim=(-3, -2, -1)))

    def sample(
        self,
        denoise: Callable[[Tensor, int], Tensor],
        shape: tuple[int, ...],
        generator: torch.Generator | None = None,
        device: torch.device | str | None = None,
        guidance: GuidanceFn | None = None,
        guidance_scale: float = 1.0,
        min_std: float = 0.0,
        return_chain: bool = False,
        log_prob_mask: Tensor | None = None,
        temperature: float = 1.0,
    ) -> SampleOutput:
        """Run the reverse chain from a_K ~ N(0, I) to a_0.

        Args:
            denoise: (a_k, k) -> â_0, e.g. the denoiser bound to one scene encoding.
            shape: (..., N_a, T_f, 2), e.g. (B, S, N_a, T_f, 2) for S scenes per encoding.
            generator: the single source of randomness (a_K and every step's noise), for reproducible samples.
            device: where the samples live (the noise is drawn on the generator's device, then moved).
            guidance, guidance_scale, min_std, log_prob_mask, temperature: passed to every `step` (a_K ~ N(0, I)
                whatever the temperature).
            return_chain: also return every a_k and every step's log-probability (DDPO's rollouts).

        Returns:
            `SampleOutput`.
        """
        sample = torch.randn(shape, generator=generator, device=_device(generator, device)).to(device)
        chain, log_probs = [sample], []
        for k in self.timesteps:
            out = self.step(
                denoise(sample, k),
                k,
                sample,
                generator,
                None,
                guidance,
                guidance_scale,
                min_std,
                log_prob_mask,
                temperature,
            )
            sample = out.prev_sample
            if return_chain:
                chain.append(sample)
                log_probs.append(out.log_prob)
        if not return_chain:
            return SampleOutput(sample)
        return SampleOutput(sample, torch.stack(chain), torch.stack(log_probs))


def gaussian_log_prob(x: Tensor, mean: Tensor, std: Tensor) -> Tensor:
    """Elementwise log N(x; mean, std²); 0 where std == 0 (a deterministic step)."""
    safe = torch.where(std > 0, std, torch.ones_like(std))
    lp = -((x - mean) ** 2) / (2 * safe**2) - torch.log(safe) - 0.5 * math.log(2 * math.pi)
    return torch.where(std > 0, lp, torch.zeros_like(lp))


def _device(generator: torch.Generator | None, fallback: torch.device | str | None) -> torch.device | str | None:
    """Noise is drawn where the generator lives (so a CPU seed gives the same samples on any device)."""
    return generator.device if generator is not None else fallback

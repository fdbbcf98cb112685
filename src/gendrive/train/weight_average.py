"""An exponential moving average of the weights (Polyak averaging), the weights a diffusion model plans with.

Not in the paper, whose training section (§III-F) names no weight average; DDPM (Ho et al. 2020, §4) and the
diffusers training scripts (`diffusers.training_utils.EMAModel`) sample from an EMA of the weights. Here it is off
by default (`gendrive train base --ema 0`); with it, checkpoints hold the average as their model (`model.safetensors`,
what `GenDrive.from_pretrained`, `gendrive eval` and `gendrive train export` load) and the optimizer's own weights
in `online.safetensors` for resuming (`gendrive.train.checkpoint`).
"""

from __future__ import annotations

import copy

import torch


def average_decay(decay: float, step: int) -> float:
    """The average's decay after `step` optimizer steps: β_t = min(β, (1 + t) / (10 + t)).

    The warm-up term is diffusers' `EMAModel` (`use_ema_warmup=False`): early weights, far from the trained ones,
    fade fast instead of being kept with weight β for thousands of steps.
    """
    return min(decay, (1.0 + step) / (10.0 + step))


def new_average(model: torch.nn.Module) -> torch.nn.Module:
    """A frozen copy of `model` that `update_average` moves towards the trained weights."""
    average = copy.deepcopy(model).eval()
    average.requires_grad_(False)
    return average


@torch.no_grad()
def update_average(average: torch.nn.Module, model: torch.nn.Module, decay: float) -> None:
    """θ̄ ← β θ̄ + (1 − β) θ for every parameter (the buffers, the noise schedule and Fourier frequencies, are
    constants)."""
    for mean, current in zip(average.parameters(), model.parameters(), strict=True):
        mean.lerp_(current.detach(), 1.0 - decay)

"""Goal guidance: iterated steps land where explicit gradient descent on the mean lands, guidance is off outside
its noise levels, and guided samples end nearer their goals than unguided ones."""

from __future__ import annotations

import numpy as np
import torch

from gendrive.models import GenDrive
from gendrive.models.dynamics import state_from_history
from gendrive.prefs.guidance import GoalGuidance, guided_generate
from gendrive.testing import random_batch


def tiny(tiny_checkpoint) -> GenDrive:
    return GenDrive.from_pretrained(tiny_checkpoint).eval()


def setup(model: GenDrive, num_samples: int = 3):
    f = model.config.features
    batch = random_batch(f, batch_size=1, seed=2)
    current = state_from_history(batch["agents"][:, : f.num_predicted].float())
    goals = torch.tensor([[20.0, 8.0], [30.0, -6.0], [5.0, 0.0]])[:num_samples]
    mean = torch.randn(1, num_samples, f.num_predicted, f.future_steps, 2, generator=torch.Generator().manual_seed(0))
    return batch, current, goals, mean


def test_iterations_land_on_explicit_gradient_descent_of_the_mean(tiny_checkpoint):
    model = tiny(tiny_checkpoint)
    _, current, goals, mean = setup(model)
    k, scale, iterations = model.config.diffusion_steps, 0.3, 4
    step = scale * float(model.schedule.posterior_variance[k])
    guide = GoalGuidance(model, current, goals, scale, iterations)
    probe = mean.clone().requires_grad_(True)
    grad = torch.autograd.grad(guide(probe), probe)[0]
    hooked = mean - step * grad  # what DiffusionSchedule.step does with the cost's gradient
    explicit = mean.clone()
    for _ in range(iterations):
        point = explicit.clone().requires_grad_(True)
        explicit = explicit - step * torch.autograd.grad(guide.cost(point).sum(), point)[0]
    torch.testing.assert_close(hooked, explicit, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(hooked[:, :, 1:], mean[:, :, 1:])  # only the ego (agent 0) is steered


def test_guidance_is_off_outside_its_noise_levels(tiny_checkpoint):
    model = tiny(tiny_checkpoint)
    _, current, goals, mean = setup(model)
    guide = GoalGuidance(model, current, goals, 1.0, 2, steps=[model.config.diffusion_steps - 1])
    grads = []
    for _ in range(3):  # levels K, K - 1, K - 2
        probe = mean.clone().requires_grad_(True)
        grads.append(torch.autograd.grad(guide(probe), probe)[0].abs().sum().item())
    assert grads[0] == 0 and grads[1] > 0 and grads[2] == 0


def test_guided_samples_end_nearer_their_goals(tiny_checkpoint):
    model = tiny(tiny_checkpoint)
    # an untrained denoiser ignores its input, so nothing could steer its last prediction; one that returns the
    # noisy actions it is given (a perfect denoiser of them) lets the guided chain show in the sample
    model.denoiser.forward = lambda ctx, noisy, k: noisy
    batch, _, goals, _ = setup(model)

    def error(scale: float) -> float:
        out = guided_generate(model, batch, goals, torch.Generator().manual_seed(5), scale, iterations=5)
        end = out.states[0, :, 0, -1, :2]
        return float((end - goals).norm(dim=-1).mean())

    unguided, guided = error(0.0), error(1.0)
    assert guided < 0.7 * unguided
    out = guided_generate(model, batch, goals, torch.Generator().manual_seed(5), 1.0, iterations=5)
    assert out.states.shape[:2] == (1, 3) and out.ego_dense.shape[1] == 3
    again = guided_generate(model, batch, goals, torch.Generator().manual_seed(5), 1.0, iterations=5)
    assert np.array_equal(out.states.numpy(), again.states.numpy())

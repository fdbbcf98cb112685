"""Goal-guided generation (§III-D): S joint futures from one encoding, sample j steered towards anchor goal j.

The cost of sample j is the Smooth-L1 distance (β = 1 m, summed over x and y) between the ego's rolled-out
position at the horizon and goal j, c_j(a) = SL1(f(a)_{ego, T_f} - g_j): the ego's actions go through the
dynamics model f, so the gradient reaches every action step. Only the ego is steered; the other agents of each
joint sample react to it through the denoiser at the next reverse step.

Guidance goes through the reverse-step hook of `gendrive.models.diffusion.DiffusionSchedule.step`, which moves the
mean μ_k of Eq. (1) by -s σ²_k ∇c(μ_k) (classifier guidance). As VBD does (repository SafeRoboticsLab/VBD,
`vbd/sim_agent/sim_actor.py`, `ctg_guidance`: `guidance_iter` gradient steps on the mean through the action
rollout, between `guidance_start` and `guidance_end`), `iterations` gradient steps are taken per reverse step:
m_0 = μ_k, m_{i+1} = m_i - s σ²_k ∇c(m_i). The hook differentiates its cost once, so `GoalGuidance` hands it
Σ_i c(μ_k + δ_i) with the shifts δ_i = m_i - μ_k held constant: its gradient is Σ_i ∇c(m_i), and the hook's
single update lands exactly on m_I. `steps` names the noise levels k at which guidance is on. At k = 1 the step is
deterministic (σ²_1 = 0, a_0 = â_0), so guidance there moves nothing: the last guided level that counts is 2.

`GenDrive.generate` takes a cost of states, which the hook differentiates once per step; iterated steps need
the cost at shifted action means, so `guided_generate` runs the same pipeline (encoder once, denoiser bound to the
encoding, `DiffusionSchedule.sample`, rollout through f) with an action-level cost.
"""

from __future__ import annotations

from collections.abc import Collection

import torch
import torch.nn.functional as F
from torch import Tensor

from gendrive.features.spec import FutureFeature
from gendrive.models.dynamics import state_from_history
from gendrive.models.generator import GenDrive, Generation, autocast_for


class GoalGuidance:
    """The guidance cost of one reverse chain (a `gendrive.models.diffusion.GuidanceFn`; see the module docstring).

    The schedule calls it once per reverse step, in the order k = K, ..., 1; it counts the calls to know k, so
    build a new one for every chain.

    Args:
        model: the generator (its dynamics, action scaler and schedule).
        current: (B, N_a, 4) the agents' states at t.
        goals: (S, 2) goal of each sample, ego frame [m].
        scale: s, the guidance step size (as `DiffusionSchedule.step`'s `guidance_scale`).
        iterations: gradient steps per reverse step (>= 1).
        steps: the noise levels k at which guidance is on (None: every level).
    """

    def __init__(
        self,
        model: GenDrive,
        current: Tensor,
        goals: Tensor,
        scale: float,
        iterations: int = 1,
        steps: Collection[int] | None = None,
    ) -> None:
        if iterations < 1:
            raise ValueError(f"guidance iterations must be >= 1, got {iterations}")
        self.model, self.goals, self.scale, self.iterations = model, goals, float(scale), int(iterations)
        self.ego_start = current[:, None, 0]  # (B, 1, 4)
        self.steps = set(range(1, model.config.diffusion_steps + 1)) if steps is None else set(steps)
        self.calls = 0

    def cost(self, mean: Tensor) -> Tensor:
        """(B, S) c_j of the normalised action means (B, S, N_a, T_f, 2)."""
        actions = self.model.scaler.unnormalize(mean[:, :, 0])  # the ego's (B, S, T_f, 2)
        end = self.model.dynamics.rollout(self.ego_start, actions)[..., -1, [FutureFeature.X, FutureFeature.Y]]
        return F.smooth_l1_loss(end, self.goals.to(end).expand_as(end), reduction="none", beta=1.0).sum(-1)

    def __call__(self, mean: Tensor) -> Tensor:
        k = self.model.config.diffusion_steps - self.calls
        self.calls += 1
        if k not in self.steps:
            return (mean * 0).sum()
        step = self.scale * float(self.model.schedule.posterior_variance[k])
        shift = torch.zeros_like(mean)
        total = mean.new_zeros(())
        for i in range(self.iterations):
            cost = self.cost(mean + shift).sum()
            total = total + cost
            if i + 1 < self.iterations:
                grad = torch.autograd.grad(cost, mean, retain_graph=True)[0]
                shift = shift - step * grad.detach()
        return total


def guided_generate(
    model: GenDrive,
    batch: dict[str, Tensor],
    goals: Tensor,
    generator: torch.Generator,
    scale: float,
    iterations: int = 1,
    steps: Collection[int] | None = None,
) -> Generation:
    """One encoding, S = len(goals) joint futures in one batch, sample j guided towards goals[j].

    Args:
        model: the generator, in eval mode.
        batch: B samples (keys of `gendrive.features.spec`) on the model's device.
        goals: (S, 2) goals, ego frame [m].
        generator: the source of a_K and every step's noise.
        scale, iterations, steps: see `GoalGuidance`.

    Returns:
        `gendrive.models.Generation` (actions, states, agent validity, the ego's dense plans).
    """
    device = batch["agents"].device
    num_predicted = model.config.features.num_predicted
    with torch.no_grad(), autocast_for(device):
        encoding = model.encoder(batch)
        current = state_from_history(batch["agents"][:, :num_predicted].float())
        ctx = model.denoiser.prepare(encoding, current)
        shape = (current.shape[0], len(goals), num_predicted, model.config.features.future_steps, 2)
        guidance = GoalGuidance(model, current, goals.to(device), scale, iterations, steps)
        out = model.schedule.sample(
            lambda a, k: model.denoiser(ctx, a, k).float(),
            shape,
            generator=generator,
            device=device,
            guidance=guidance,
            guidance_scale=scale,
        )
        actions = model.scaler.unnormalize(out.sample)
        return Generation.from_actions(model.dynamics, current, actions, encoding.valid[:, :num_predicted])

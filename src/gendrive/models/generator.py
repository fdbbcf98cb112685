"""`GenDrive`: the scene generator 𝒢 (encoder + denoiser + dynamics f + schedule), its loss and `generate`.

Training (§III-C, Eq. (3)): the logged future x of the N_a agents is turned into actions a_0 = f^{-1}(x), noised
to a_k with one level k per scene, denoised to â_0, rolled out through f and compared with x (Smooth-L1, padded
agents and unobserved steps masked). Generation (§III-A): the encoder runs once per plan, then S scenes are drawn
in parallel from a_K ~ N(0, I) through K reverse steps, and rolled out to states.

All inputs and outputs are in the ego frame at t of each sample (`gendrive.features.spec`).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from safetensors.torch import load_file, save_file
from torch import Tensor, nn

from gendrive.data.errors import ReadError
from gendrive.features.spec import FutureFeature
from gendrive.models.config import ModelConfig
from gendrive.models.denoiser import Denoiser
from gendrive.models.diffusion import DiffusionSchedule
from gendrive.models.dynamics import Unicycle, state_from_history
from gendrive.models.encoder import SceneEncoder
from gendrive.models.frames import wrap_angle

WEIGHTS_FILE = "model.safetensors"
CONFIG_FILE = "config.json"


def save_weights(module: torch.nn.Module, path: str | Path) -> None:
    """Write a module's state dict to a safetensors file (on the CPU, contiguous)."""
    save_file({k: v.detach().cpu().contiguous() for k, v in module.state_dict().items()}, path)


def read_weights(path: str | Path, device: torch.device | str = "cpu") -> dict[str, Tensor]:
    """The tensors of a safetensors file written by `save_weights`.

    Raises:
        ReadError: no such file, or not a safetensors file.
    """
    try:
        return load_file(path, device=str(device))
    except (OSError, RuntimeError) as exc:
        raise ReadError(path, f"cannot load the weights: {exc}") from exc


def load_weights(module: torch.nn.Module, path: str | Path, device: torch.device | str = "cpu") -> None:
    """Load a safetensors file written by `save_weights` into `module`.

    Raises:
        ReadError: no such file, or the weights of another model.
    """
    state = read_weights(path, device)
    try:
        module.load_state_dict(state)
    except RuntimeError as exc:
        raise ReadError(path, f"cannot load the weights: {exc}") from exc


#: A differentiable cost of generated scenes: states (B, S, N_a, T_f, 4) -> (B, S) (lower is better).
StateCost = Callable[[Tensor], Tensor]


@dataclass
class Targets:
    """Training targets of a batch.

    Attributes:
        current_state: (B, N_a, 4) states at t.
        future: (B, N_a, T_f, 4) logged states x (channels `FutureFeature`).
        mask: (B, N_a, T_f) bool: agent valid at t and the step observed.
        actions: (B, N_a, T_f, 2) a_0 = f^{-1}(x), normalised.
    """

    current_state: Tensor
    future: Tensor
    mask: Tensor
    actions: Tensor


@dataclass
class TrainOutput:
    """The result of one training forward pass.

    Attributes:
        loss: Eq. (3), a scalar.
        pred_actions: â_0, (B, N_a, T_f, 2) normalised.
        pred_states: f(â_0), (B, N_a, T_f, 4).
        targets: the batch's `Targets`.
    """

    loss: Tensor
    pred_actions: Tensor
    pred_states: Tensor
    targets: Targets


@dataclass
class Generation:
    """S generated scenes per sample.

    Attributes:
        actions: (B, S, N_a, T_f, 2) joint actions a_0 [m/s^2, rad/s].
        states: (B, S, N_a, T_f, 4) x_0 = f(a_0) at t + Δ ... t + T_f Δ, ego frame.
        agent_valid: (B, N_a) bool, which generated agents are real (the rest is padding).
        ego_dense: (B, S, T_f Δ / dt, 4) the ego plan at every integration step (0.1 s), ego frame.
        chain: (K + 1, B, S, N_a, T_f, 2) a_K ... a_0, normalised (only with `return_chain`).
        log_probs: (K, B, S) log p(a_{k-1} | a_k), k = K ... 1 (only with `return_chain`).
    """

    actions: Tensor
    states: Tensor
    agent_valid: Tensor
    ego_dense: Tensor
    chain: Tensor | None = None
    log_probs: Tensor | None = None

    @property
    def ego_plan(self) -> Tensor:
        """(B, S, T_f, 4) the ego's generated states (x, y, heading, speed) in the ego frame."""
        return self.states[:, :, 0]

    @classmethod
    def from_actions(
        cls,
        dynamics: Unicycle,
        current: Tensor,
        actions: Tensor,
        agent_valid: Tensor,
        chain: Tensor | None = None,
        log_probs: Tensor | None = None,
    ) -> Generation:
        """The scenes that joint actions lead to: x_0 = f(a_0) from the agents' states at t, and the ego's dense plans.

        Args:
            dynamics: the dynamics model f.
            current: (B, N_a, 4) the agents' states at t, ego frame.
            actions: (B, S, N_a, T_f, 2) joint actions a_0 [m/s^2, rad/s].
            agent_valid: (B, N_a) bool, the real agents.
            chain, log_probs: as the attributes (None unless the sampler returned them).
        """
        states = dynamics.rollout(current.unsqueeze(1), actions)
        ego_dense = dynamics.rollout(current[:, None, 0], actions[:, :, 0], dense=True)
        return cls(actions, states, agent_valid, ego_dense, chain, log_probs)


def denoising_loss(pred_states: Tensor, future: Tensor, mask: Tensor, ego_weight: float = 1.0) -> Tensor:
    """Eq. (3): Smooth-L1 between f(â_0) and the ground-truth future states, averaged over observed steps.

    Args:
        pred_states: (..., N_a, T_f, 4) rolled-out predictions, channels `FutureFeature`.
        future: (..., N_a, T_f, 4) ground truth.
        mask: (..., N_a, T_f) bool.
        ego_weight: weight of the ego's (agent 0's) steps in the mean; 1 is Eq. (3) exactly (every observed step
            of every agent counts the same). A deviation from the paper when not 1 (`ModelConfig.ego_loss_weight`).

    Returns:
        Scalar: Σ over channels (x, y [m], wrapped heading [rad], speed [m/s]) of Smooth-L1 (β = 1), weighted mean
        over the masked steps (0 when nothing is observed).
    """
    diff = pred_states - future
    heading = wrap_angle(diff[..., FutureFeature.HEADING]).unsqueeze(-1)
    diff = torch.cat([diff[..., : FutureFeature.HEADING], heading, diff[..., FutureFeature.HEADING + 1 :]], dim=-1)
    per_step = F.smooth_l1_loss(diff, torch.zeros_like(diff), reduction="none").sum(-1)  # (..., N_a, T_f)
    m = mask.to(per_step.dtype)
    if ego_weight != 1.0:
        agent_weight = torch.ones(m.shape[-2], dtype=m.dtype, device=m.device)
        agent_weight[0] = ego_weight
        m = m * agent_weight[:, None]
    return (per_step * m).sum() / m.sum().clamp(min=1e-12)


def autocast_for(device: torch.device):
    """bf16 autocast on CUDA, nothing elsewhere (device-agnostic call sites)."""
    if device.type == "cuda":
        return torch.autocast("cuda", dtype=torch.bfloat16)
    return nullcontext()


class GenDrive(nn.Module):
    """The Gen-Drive scene generator.

    Args:
        config: sizes and constants (`ModelConfig.paper()` or `ModelConfig.small()`).
    """

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        self.encoder = SceneEncoder(config)
        self.denoiser = Denoiser(config)
        self.schedule = DiffusionSchedule(
            config.diffusion_steps, config.cosine_offset, config.max_beta, config.clip_sample
        )
        self.dynamics = self.denoiser.dynamics  # f (no parameters)
        self.scaler = self.denoiser.scaler

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def targets(self, batch: dict[str, Tensor]) -> Targets:
        """The current states, futures, masks and normalised target actions a_0 = f^{-1}(x) of a batch."""
        na = self.config.features.num_predicted
        current = state_from_history(batch["agents"][:, :na].float())  # (B, N_a, 4)
        future = batch["future"].float()
        mask = batch["future_valid"].bool() & batch["agents_valid"][:, :na, -1, None].bool()
        actions, _ = self.dynamics.inverse(current, future, mask)
        return Targets(current, future, mask, self.scaler.normalize(actions))

    def forward(self, batch: dict[str, Tensor], k: Tensor, noise: Tensor) -> TrainOutput:
        """One training pass of Eq. (3).

        Args:
            batch: B samples (keys of `gendrive.features.spec`).
            k: (B,) noise levels in 1 ... K, one per scene.
            noise: (B, N_a, T_f, 2) ε ~ N(0, I).

        Returns:
            `TrainOutput` with the loss.
        """
        targets = self.targets(batch)
        noisy = self.schedule.add_noise(targets.actions, noise, k)  # a_k
        encoding = self.encoder(batch)
        ctx = self.denoiser.prepare(encoding, targets.current_state)
        pred = self.denoiser(ctx, noisy.unsqueeze(1), k).squeeze(1).float()  # â_0, (B, N_a, T_f, 2)
        states = self.dynamics.rollout(targets.current_state, self.scaler.unnormalize(pred))
        loss = denoising_loss(states, targets.future, targets.mask, self.config.ego_loss_weight)
        return TrainOutput(loss, pred, states, targets)

    def generate(
        self,
        batch: dict[str, Tensor],
        num_samples: int = 1,
        generator: torch.Generator | None = None,
        guidance: StateCost | None = None,
        guidance_scale: float = 1.0,
        min_std: float = 0.0,
        return_chain: bool = False,
        log_prob_mask: Tensor | None = None,
        temperature: float = 1.0,
    ) -> Generation:
        """Generate `num_samples` future scenes per sample: the encoder runs once, the S samples in one batch.

        Call `model.eval()` first (dropout). With `guidance`, the reverse steps follow the gradient of a cost of
        the rolled-out states (goal-guided sampling); without it everything runs under `torch.inference_mode`.

        Args:
            batch: B samples (keys of `gendrive.features.spec`), on the model's device.
            num_samples: S.
            generator: the source of all noise (seeded: reproducible samples).
            guidance: a differentiable cost of the states (B, S, N_a, T_f, 4) -> (B, S).
            guidance_scale: guidance step size (see `DiffusionSchedule.step`).
            min_std: lower bound of each step's standard deviation.
            return_chain: also return a_K ... a_0 and the step log-probabilities.
            log_prob_mask: which actions count in the log-probabilities, bool broadcastable to (B, S, N_a, T_f, 2)
                (e.g. the ego's only, as in Eq. (6)); None counts every agent's.
            temperature: τ, scales every reverse step's noise (`DiffusionSchedule.step`; 1: exact samples).

        Returns:
            `Generation`.
        """
        device = batch["agents"].device
        grad_mode = torch.inference_mode() if guidance is None else torch.no_grad()
        with grad_mode, autocast_for(device):
            encoding = self.encoder(batch)
            current = state_from_history(batch["agents"][:, : self.config.features.num_predicted].float())
            ctx = self.denoiser.prepare(encoding, current)
            B, N, T = current.shape[0], current.shape[1], self.config.features.future_steps

            def action_cost(mean: Tensor) -> Tensor:
                return guidance(self.dynamics.rollout(current.unsqueeze(1), self.scaler.unnormalize(mean)))

            out = self.schedule.sample(
                lambda a, k: self.denoiser(ctx, a, k).float(),
                (B, num_samples, N, T, 2),
                generator=generator,
                device=device,
                guidance=action_cost if guidance is not None else None,
                guidance_scale=guidance_scale,
                min_std=min_std,
                return_chain=return_chain,
                log_prob_mask=log_prob_mask,
                temperature=temperature,
            )
            actions = self.scaler.unnormalize(out.sample)
            return Generation.from_actions(
                self.dynamics, current, actions, encoding.valid[:, :N], out.chain, out.log_probs
            )

    def save_pretrained(self, directory: str | Path, extra_config: dict[str, Any] | None = None) -> None:
        """Write `model.safetensors` and `config.json` ({"model": ..., **extra_config}) into `directory`."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        save_weights(self, directory / WEIGHTS_FILE)
        config = {"model": self.config.to_dict(), **(extra_config or {})}
        (directory / CONFIG_FILE).write_text(json.dumps(config, indent=2) + "\n")

    @classmethod
    def from_pretrained(cls, directory: str | Path, device: torch.device | str = "cpu") -> GenDrive:
        """Load a model written by `save_pretrained` (or a training checkpoint directory)."""
        directory = Path(directory)
        try:
            config = ModelConfig.from_dict(json.loads((directory / CONFIG_FILE).read_text())["model"])
        except (OSError, KeyError, ValueError, TypeError) as exc:
            raise ReadError(directory / CONFIG_FILE, f"not a gendrive model config: {exc}") from exc
        model = cls(config)
        load_weights(model, directory / WEIGHTS_FILE, device)
        return model.to(device)

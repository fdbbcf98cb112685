"""The denoiser of §III-A: (a_k, k, C) -> â_0, the clean joint actions of the N_a agents.

One token per agent carries its whole noisy action sequence: the normalised actions a_k (T_f × 2) and the states
they lead to from the agent's current state, in the agent's own frame (as VBD embeds the rolled-out noisy
trajectory, qiaozhijian/VBD vbd/model/modules.py `Denoiser`), plus the agent's scene token C_i and the embedded
noise level k. Then `decoder_layers` blocks of

    agent-future self-attention (N_a agents, relative poses),
    agent-scene cross-attention (each agent to its k nearest scene elements of C, relative poses),
    ego-route cross-attention (the ego token to the R route polylines),
    MLP,

each pre-LN and residual, and a head that reads T_f × 2 actions out of each token.

Deviation from VBD, for speed: VBD has one token per agent and action step (N_a × T_f tokens); here one token per
agent (N_a tokens) holds the whole sequence, which divides the denoiser's cost by T_f (it runs K times for every
plan; a plan of 16 samples at paper size takes 1.3-2.5 s on the shared 2-core CPU, benchmarks/model_latency.py).

Everything that depends on the scene only (keys and values of both cross-attentions, agent relations in the
layout the attention multiplies with) is computed once per plan by `prepare`; `forward` then runs every diffusion
step for any number S of samples per scene without recomputing or copying any of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from gendrive.features.spec import FutureFeature
from gendrive.models.config import ModelConfig
from gendrive.models.dynamics import Unicycle
from gendrive.models.encoder import SceneEncoding
from gendrive.models.layers import MLP, AgentAttention, CrossAttention


class ActionScaler:
    """Normalisation of actions: a_norm = (a - mean) / std, per channel (`gendrive.models.dynamics.Action`)."""

    def __init__(self, mean: tuple[float, float], std: tuple[float, float]):
        self.mean, self.std = mean, std

    def normalize(self, actions: Tensor) -> Tensor:
        return (actions - actions.new_tensor(self.mean)) / actions.new_tensor(self.std)

    def unnormalize(self, actions: Tensor) -> Tensor:
        return actions * actions.new_tensor(self.std) + actions.new_tensor(self.mean)


@dataclass
class DenoiserContext:
    """Everything the denoiser needs from one batch of scenes, computed once per plan by `Denoiser.prepare`.

    Attributes:
        agent_tokens: (B, N_a, D) the scene tokens C_i of the predicted agents.
        agent_valid: (B, N_a) bool.
        agent_relations: (B, H, N_a, N_a, d), `AgentAttention.relation_layout` of the encoding's.
        current_state: (B, N_a, 4) states at t (x, y, heading, speed) in the ego frame.
        scene_memory: per block, keys and values of the agent-scene cross-attention, each (B, N_a, H, k, d).
        scene_mask: (B, N_a, k) bool.
        route_memory: per block, keys and values of the ego-route cross-attention, each (B, 1, H, R, d).
        route_mask: (B, 1, R) bool.
        has_route: (B, 1, 1, 1) float, 0 where the ego has no valid route polyline (the route attention is skipped).
    """

    agent_tokens: Tensor
    agent_valid: Tensor
    agent_relations: Tensor
    current_state: Tensor
    scene_memory: list[tuple[Tensor, Tensor]]
    scene_mask: Tensor
    route_memory: list[tuple[Tensor, Tensor]]
    route_mask: Tensor
    has_route: Tensor


class DenoiserBlock(nn.Module):
    """[agent-future self-attention, agent-scene cross-attention, ego-route cross-attention, MLP], pre-LN."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        D, H, p = config.d_model, config.num_heads, config.dropout
        self.ln_self = nn.LayerNorm(D)
        self.self_attn = AgentAttention(D, H, p)
        self.ln_scene = nn.LayerNorm(D)
        self.scene_attn = CrossAttention(D, H, p)
        self.ln_route = nn.LayerNorm(D)
        self.route_attn = CrossAttention(D, H, p)
        self.ln_mlp = nn.LayerNorm(D)
        self.mlp = MLP(D, config.mlp_ratio * D, D, p)

    def forward(self, x: Tensor, ctx: DenoiserContext, index: int) -> Tensor:
        """x (B, S, N_a, D) -> (B, S, N_a, D); `index` selects this block's cached memories in `ctx`."""
        x = x + self.self_attn(self.ln_self(x), ctx.agent_relations, ctx.agent_valid)
        x = x + self.scene_attn(self.ln_scene(x), ctx.scene_memory[index], ctx.scene_mask)
        ego = x[:, :, :1]  # (B, S, 1, D)
        ego = ego + ctx.has_route * self.route_attn(self.ln_route(ego), ctx.route_memory[index], ctx.route_mask)
        x = torch.cat([ego, x[:, :, 1:]], dim=2)
        return x + self.mlp(self.ln_mlp(x))


class Denoiser(nn.Module):
    """𝒢's denoising Transformer: `prepare(encoding)` once, then `forward(ctx, a_k, k)` -> â_0 per step."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        D, T_f = config.d_model, config.features.future_steps
        self.config = config
        self.dynamics = Unicycle(config.features.future_interval, config.integration_dt)
        self.scaler = ActionScaler(config.action_mean, config.action_std)
        self.embed = MLP(T_f * 7, D, D)
        self.noise_level = nn.Embedding(config.diffusion_steps + 1, D)
        self.blocks = nn.ModuleList(DenoiserBlock(config) for _ in range(config.decoder_layers))
        self.ln_f = nn.LayerNorm(D)
        self.head = MLP(D, D, T_f * 2)

    def prepare(self, encoding: SceneEncoding, current_state: Tensor) -> DenoiserContext:
        """Cache the scene-dependent keys and values of every block.

        Args:
            encoding: the scene encoding of B scenes.
            current_state: (B, N_a, 4) the predicted agents' states at t, channels `FutureFeature`.
        """
        na = self.config.features.num_predicted
        agent_neighbors = encoding.neighbors[:, :na]  # (B, N_a, k)
        agent_relations = encoding.relations.materialize(na)  # (B, N_a, k, D)
        route_tokens = encoding.route_tokens.unsqueeze(1)  # (B, 1, R, D)
        route_relations = encoding.route_relations.unsqueeze(1)
        scene_memory, route_memory = [], []
        for block in self.blocks:
            scene_memory.append(block.scene_attn.memory(encoding.tokens, agent_relations, agent_neighbors))
            route_memory.append(block.route_attn.memory(route_tokens, route_relations))
        has_route = encoding.route_valid.any(-1).to(encoding.tokens.dtype)[:, None, None, None]  # (B, 1, 1, 1)
        return DenoiserContext(
            agent_tokens=encoding.tokens[:, :na],
            agent_valid=encoding.valid[:, :na],
            agent_relations=AgentAttention.relation_layout(encoding.agent_relations, self.config.num_heads),
            current_state=current_state,
            scene_memory=scene_memory,
            scene_mask=encoding.neighbor_valid[:, :na],
            route_memory=route_memory,
            route_mask=encoding.route_valid.unsqueeze(1),
            has_route=has_route,
        )

    def forward(self, ctx: DenoiserContext, noisy_actions: Tensor, k: int | Tensor) -> Tensor:
        """Predict the clean actions.

        Args:
            ctx: from `prepare`, for B scenes.
            noisy_actions: a_k, (B, S, N_a, T_f, 2) normalised actions (S samples per scene).
            k: noise level in 1 ... K, an int or a (B,) tensor (one level per scene).

        Returns:
            â_0, (B, S, N_a, T_f, 2) normalised actions.
        """
        B, S, N, T, _ = noisy_actions.shape
        cfg = self.config
        # where the noisy actions lead, from each agent's current speed, in the agent's own frame
        start = torch.zeros_like(ctx.current_state)
        start[..., FutureFeature.SPEED] = ctx.current_state[..., FutureFeature.SPEED]
        local = self.dynamics.rollout(start.unsqueeze(1), self.scaler.unnormalize(noisy_actions.float()))
        heading = local[..., FutureFeature.HEADING]
        feats = torch.cat(
            [
                noisy_actions,
                local[..., [FutureFeature.X, FutureFeature.Y]] / cfg.position_scale,
                heading.cos().unsqueeze(-1),
                heading.sin().unsqueeze(-1),
                local[..., [FutureFeature.SPEED]] / cfg.speed_scale,
            ],
            dim=-1,
        ).to(noisy_actions.dtype)  # (B, S, N_a, T_f, 7)
        if isinstance(k, int):
            k = torch.full((B,), k, dtype=torch.long, device=noisy_actions.device)
        x = self.embed(feats.flatten(-2)) + ctx.agent_tokens.unsqueeze(1) + self.noise_level(k)[:, None, None]
        for index, block in enumerate(self.blocks):
            x = block(x, ctx, index)
        return self.head(self.ln_f(x)).view(B, S, N, T, 2)

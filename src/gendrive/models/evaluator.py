"""The scene evaluator R of §III-B: S generated scenes of one context -> S scores, and each ego plan rebuilt.

Inputs: the context sample the scenes were generated from (keys of `gendrive.features.spec`) and S generated scenes
𝒮 ∈ R^{S × N_a × T_f × D_f} (the states the dynamics model rolled out, ego frame at t). For every scene:

1. Tokens. Each of the N_a agents' T_f future states, in the agent's own frame at t, goes through the generator's
   trajectory encoder (`AgentHistoryEncoder`: one time-axis self-attention layer, here over the future instead of
   the history, "similar to the encoding of historical scenes"); each of the M map polylines through the polyline
   encoder plus its type, signal and speed-limit embeddings, as in `SceneEncoder`. Map tokens are the same in the
   S scenes of a context and are computed once.
2. Encoder: `encoder_layers` (3) query-centric layers fuse the N_a + M tokens of each scene, each token attending to
   its k nearest elements with their relative poses (`QueryCentricLayer`). Elements are placed at their poses at t
   (agents' current poses, polylines' first points), so neighbourhoods and relation embeddings are computed once
   per context and shared by its S scenes; what differs between scenes, the futures, is in the tokens.
   -> 𝒮^e ∈ R^{S × (N_a + M) × D}.
3. Decoder: `decoder_layers` (3) cross-attention layers in which the ego's token of that encoding, 𝒜^e ∈ R^{S × 1 ×
   D}, attends to the N_a + M tokens of its own scene (all of them, each with its pose at t in the ego's frame).
   -> 𝒜 ∈ R^{S × D}.
   With `EvaluatorConfig.route` the ego's decoder also attends to the R route polylines (the generator's
   denoiser does; the paper lists the route with the vector map, §III-F, and its evaluator input as "the vector
   map"): the `rules` judge measures progress along the route, which the evaluator otherwise cannot see.
   With `EvaluatorConfig.future_relations` (a deviation, off in the paper's config) each element's relation to
   the ego also gets the ego's view of it at every future step, `time_aligned_poses`: the poses at t alone leave
   the ego to infer from two future tokens where each agent is at τ relative to it, which the measured evaluator
   errors (collision, TTC, drivable area) suggest it does not learn from 5k scenes.
4. Two MLP heads on 𝒜: the score R(𝒮) and the reconstruction of the ego plan (T_f × D_f, the auxiliary task).

The (B contexts × S scenes) go through every layer as one batch of B·S scenes: no loop over scenes.

A checkpoint is `model.safetensors` + `config.json` ({"evaluator": EvaluatorConfig, "generator": {"model":
ModelConfig, ...}, ...}); `check_generator` refuses to score the scenes of a generator with other features.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file
from torch import Tensor, nn

from gendrive.data.errors import ReadError
from gendrive.data.roadmap import SignalState
from gendrive.features.spec import AgentFeature, FutureFeature, MapElement, MapFeature
from gendrive.models.config import EvaluatorConfig, ModelConfig, config_differences
from gendrive.models.encoder import AgentHistoryEncoder, PolylineEncoder, QueryCentricLayer, polyline_anchor
from gendrive.models.frames import relative_pose
from gendrive.models.generator import CONFIG_FILE, WEIGHTS_FILE, save_weights
from gendrive.models.hub import is_pretrained, pretrained_path
from gendrive.models.layers import MLP, CrossAttention, NeighborAttention, RelationEmbedding

#: the section of config.json holding the evaluator's config (a generator's is under "model")
CONFIG_KEY = "evaluator"
#: the section recording the generator whose scenes the evaluator was trained on ({"model": ModelConfig dict, ...})
GENERATOR_KEY = "generator"


@dataclass
class SceneScores:
    """The evaluator's output for B contexts × S scenes.

    Attributes:
        score: (B, S) R(𝒮), higher is better (float32).
        ego_plan: (B, S, T_f, D_f) the reconstructed ego plan, channels `FutureFeature` [m, m, rad, m/s], ego frame.
    """

    score: Tensor
    ego_plan: Tensor


def future_tracks(scenes: Tensor, size: Tensor) -> Tensor:
    """Generated states in the trajectory encoder's channels (`AgentFeature`), velocity along the heading.

    Args:
        scenes: (B, S, N_a, T_f, D_f) states, channels `FutureFeature`.
        size: (B, N_a, 2) length and width of each agent [m].

    Returns:
        (B, S, N_a, T_f, D_o).
    """
    tracks = scenes.new_zeros(*scenes.shape[:-1], len(AgentFeature))
    heading, speed = scenes[..., FutureFeature.HEADING], scenes[..., FutureFeature.SPEED]
    tracks[..., AgentFeature.X] = scenes[..., FutureFeature.X]
    tracks[..., AgentFeature.Y] = scenes[..., FutureFeature.Y]
    tracks[..., AgentFeature.HEADING] = heading
    tracks[..., AgentFeature.VX] = speed * heading.cos()
    tracks[..., AgentFeature.VY] = speed * heading.sin()
    tracks[..., AgentFeature.LENGTH] = size[:, None, :, None, 0]
    tracks[..., AgentFeature.WIDTH] = size[:, None, :, None, 1]
    return tracks


def time_aligned_poses(scenes: Tensor, map_points: Tensor, map_valid: Tensor) -> Tensor:
    """Each of a scene's N_a agents and M polylines at every future step τ, in the frame of the ego's state at τ.

    An agent's pose at τ is its generated state; a polyline's is its valid point nearest the ego at τ (with that
    point's direction), so a lane's lateral offset from the ego's path is read directly.

    Args:
        scenes: (B, S, N_a, T_f, D_f) generated states, channels `FutureFeature`, agent 0 the ego.
        map_points: (B, M, N_p, D_p) polylines (map, or map and route), channels `MapFeature`.
        map_valid: (B, M, N_p) bool.

    Returns:
        (B, S, N_a + M, T_f, 3) relative poses (Δx, Δy, Δheading) [m, m, rad].
    """
    poses = scenes[..., [FutureFeature.X, FutureFeature.Y, FutureFeature.HEADING]].float()  # (B, S, N_a, T, 3)
    ego = poses[:, :, :1]  # (B, S, 1, T, 3)
    points = map_points[..., [MapFeature.X, MapFeature.Y, MapFeature.HEADING]].float()  # (B, M, N_p, 3)
    gap = ego[:, :, :, :, None, :2] - points[:, None, :, None, :, :2]  # (B, S, M, T, N_p, 2)
    dist = torch.linalg.vector_norm(gap, dim=-1).masked_fill(~map_valid[:, None, :, None, :].bool(), float("inf"))
    nearest = dist.argmin(dim=-1)[..., None, None]  # (B, S, M, T, 1, 1)
    nearest_pose = torch.take_along_dim(points[:, None, :, None], nearest, dim=4).squeeze(4)  # (B, S, M, T, 3)
    return torch.cat([relative_pose(ego, poses), relative_pose(ego, nearest_pose)], dim=2)


class DecoderLayer(nn.Module):
    """Pre-LN residual block: the ego token's cross-attention to its scene's tokens, then an MLP."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        D = config.d_model
        self.ln_attn = nn.LayerNorm(D)
        self.attn = CrossAttention(D, config.num_heads, config.dropout)
        self.ln_mlp = nn.LayerNorm(D)
        self.mlp = MLP(D, config.mlp_ratio * D, D, config.dropout)

    def forward(self, query: Tensor, tokens: Tensor, relations: Tensor, mask: Tensor) -> Tensor:
        """Args:
            query: (B', 1, 1, D) the ego token of each of B' scenes.
            tokens: (B', 1, L, D) the scene's encoded tokens (keys and values).
            relations: (B', 1, L, D) embeddings of each element's pose in the ego's frame.
            mask: (B', 1, L) bool, valid elements.

        Returns:
            (B', 1, 1, D).
        """
        query = query + self.attn(self.ln_attn(query), self.attn.memory(tokens, relations), mask)
        return query + self.mlp(self.ln_mlp(query))


class SceneEvaluator(nn.Module):
    """The scene evaluator R (see the module docstring).

    Args:
        config: sizes (`EvaluatorConfig.paper()` or `.small()`, with the generator's feature config).
    """

    plan_scale: Tensor

    def __init__(self, config: EvaluatorConfig):
        super().__init__()
        layers = config.layer_config()
        D, T_f = config.d_model, config.features.future_steps
        self.config = config
        self.futures = AgentHistoryEncoder(layers)
        self.polylines = PolylineEncoder(layers)
        self.map_type = nn.Embedding(len(MapElement), D)
        self.signal = nn.Embedding(len(SignalState), D)
        self.speed_limit = nn.Linear(2, D)
        self.relation = RelationEmbedding(
            D, config.relation_hidden, config.fourier_bands, config.relation_wavelengths, config.heading_harmonics
        )
        self.encoder = nn.ModuleList(QueryCentricLayer(layers) for _ in range(config.encoder_layers))
        self.ln_encoder = nn.LayerNorm(D)
        if config.future_relations:
            self.future_relation = RelationEmbedding(
                D, config.relation_hidden, config.fourier_bands, config.relation_wavelengths, config.heading_harmonics
            )
            self.future_step = nn.Parameter(torch.zeros(T_f, D))
        if config.route:
            self.route = PolylineEncoder(layers)
            self.ln_route = nn.LayerNorm(D)
        self.decoder = nn.ModuleList(DecoderLayer(layers) for _ in range(config.decoder_layers))
        self.ln_decoder = nn.LayerNorm(D)
        self.score_head = MLP(D, D, 1)
        self.plan_head = MLP(D, D, T_f * len(FutureFeature))
        scale = torch.ones(len(FutureFeature))
        scale[[FutureFeature.X, FutureFeature.Y]] = config.position_scale
        scale[FutureFeature.SPEED] = config.speed_scale
        self.register_buffer("plan_scale", scale, persistent=False)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def map_tokens(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
        """The M map polylines' tokens (B, M, D), anchor poses (B, M, 3) and validity (B, M)."""
        points, valid = batch["map_points"].float(), batch["map_valid"].bool()
        pose = polyline_anchor(points, valid)
        limit = batch["map_speed_limit"].float()
        limit_feats = torch.stack([limit / self.config.speed_scale, (limit > 0).float()], dim=-1)  # (B, M, 2)
        tokens = (
            self.polylines(points, valid, pose)
            + self.map_type(batch["map_type"].long().clamp(0, len(MapElement) - 1))
            + self.signal(batch["map_signal"].long().clamp(0, len(SignalState) - 1))
            + self.speed_limit(limit_feats)
        )
        return tokens, pose, valid.any(-1)

    def decoder_memory(
        self, batch: dict[str, Tensor], scenes: Tensor, tokens: Tensor, poses: Tensor, valid: Tensor, ego_pose: Tensor
    ) -> tuple[Tensor, Tensor, Tensor]:
        """What the ego's token attends to in each of the B·S scenes: the keys and values, their relations to the
        ego, their validity.

        Args:
            batch: the B context samples.
            scenes: (B, S, N_a, T_f, D_f) the generated scenes.
            tokens: (B S, L, D) the encoded scenes 𝒮^e; poses (B, L, 3) and valid (B, L) of their elements at t.
            ego_pose: (B, 1, 3) the ego at t.

        Returns:
            (B S, 1, L', D) memory, (B S, 1, L', D) relations, (B S, 1, L') mask: L' = L, or L + R with `route`
            (the R route polylines through their own polyline encoder, as the generator's ego-route attention).
        """
        cfg, S = self.config, scenes.shape[1]
        points, point_ok = batch["map_points"].float(), batch["map_valid"].bool()
        if cfg.route:
            route_points, route_valid = batch["route_points"].float(), batch["route_valid"].bool()
            route_pose, route_ok = polyline_anchor(route_points, route_valid), route_valid.any(-1)
            route = self.ln_route(self.route(route_points, route_valid, route_pose))  # (B, R, D)
            route = torch.where(route_ok.unsqueeze(-1), route, 0.0).repeat_interleave(S, 0)
            tokens = torch.cat([tokens, route], dim=1)
            poses, valid = torch.cat([poses, route_pose], dim=1), torch.cat([valid, route_ok], dim=1)
            points, point_ok = torch.cat([points, route_points], dim=1), torch.cat([point_ok, route_valid], dim=1)
        relations = self.relation(relative_pose(ego_pose, poses)).repeat_interleave(S, 0)  # (B S, L', D)
        if cfg.future_relations:  # max over τ of the ego's view of each element at τ, per scene
            aligned = time_aligned_poses(scenes, points, point_ok)  # (B, S, L', T, 3)
            seen = (self.future_relation(aligned) + self.future_step).amax(dim=3)  # (B, S, L', D)
            relations = relations + seen.flatten(0, 1)
        return tokens.unsqueeze(1), relations.unsqueeze(1), valid.repeat_interleave(S, 0).unsqueeze(1)

    def forward(self, batch: dict[str, Tensor], scenes: Tensor) -> SceneScores:
        """Score S generated scenes of each of B contexts in one pass.

        Args:
            batch: the B context samples (keys of `gendrive.features.spec`; `future` is not read).
            scenes: (B, S, N_a, T_f, D_f) generated states, channels `FutureFeature`, ego frame at t.

        Returns:
            `SceneScores`.

        Raises:
            ValueError: `scenes` is not (B, S, N_a, T_f, D_f) for this config's sizes.
        """
        cfg = self.config
        f = cfg.features
        if scenes.dim() != 5 or tuple(scenes.shape[2:]) != (f.num_predicted, f.future_steps, f.future_dim):
            raise ValueError(
                f"scenes must be (B, S, {f.num_predicted}, {f.future_steps}, {f.future_dim}) (N_a, T_f, D_f of the "
                f"evaluator's feature config), got {tuple(scenes.shape)}"
            )
        B, S, Na, T, _ = scenes.shape
        now = batch["agents"][:, :Na, -1].float()  # (B, N_a, D_o): the agents at t
        agent_pose = now[..., [AgentFeature.X, AgentFeature.Y, AgentFeature.HEADING]]  # (B, N_a, 3)
        agent_ok = batch["agents_valid"][:, :Na, -1].bool()  # (B, N_a)

        # 1. tokens: every scene's agent futures, the context's map once
        tracks = future_tracks(scenes.float(), now[..., [AgentFeature.LENGTH, AgentFeature.WIDTH]])
        track_ok = agent_ok[:, None, :, None].expand(B, S, Na, T)
        agent_tokens = self.futures(
            tracks.flatten(0, 1),
            track_ok.flatten(0, 1),
            batch["agents_type"][:, :Na].long().repeat_interleave(S, 0),
            agent_pose.repeat_interleave(S, 0),
        ).unflatten(0, (B, S))  # (B, S, N_a, D)
        map_tokens, map_pose, map_ok = self.map_tokens(batch)  # (B, M, D), (B, M, 3), (B, M)
        poses = torch.cat([agent_pose, map_pose], dim=1)  # (B, L, 3), L = N_a + M
        valid = torch.cat([agent_ok, map_ok], dim=1)  # (B, L)
        x = torch.cat([agent_tokens, map_tokens.unsqueeze(1).expand(-1, S, -1, -1)], dim=2)  # (B, S, L, D)
        x = torch.where(valid[:, None, :, None], x, 0.0).flatten(0, 1)  # (B S, L, D)

        # 2. query-centric encoder; neighbourhoods and relations once per context, shared by its S scenes
        L = poses.shape[1]
        dist = torch.cdist(poses[..., :2], poses[..., :2], compute_mode="donot_use_mm_for_euclid_dist")  # (B, L, L)
        dist = dist.masked_fill(~valid[:, None, :], float("inf"))
        near, neighbors = torch.topk(dist, min(cfg.knn, L), dim=-1, largest=False)  # (B, L, k)
        neighbor_valid = torch.isfinite(near) & valid.unsqueeze(-1)
        neighbor_pose = poses[torch.arange(B, device=poses.device)[:, None, None], neighbors]  # (B, L, k, 3)
        relations = self.relation(relative_pose(poses.unsqueeze(2), neighbor_pose))  # (B, L, k, D)
        laid_out = NeighborAttention.relation_layout(relations, cfg.num_heads).repeat_interleave(S, 0)
        neighbors, neighbor_valid = neighbors.repeat_interleave(S, 0), neighbor_valid.repeat_interleave(S, 0)
        for layer in self.encoder:
            x = layer(x, neighbors, laid_out, neighbor_valid)
        scene_valid = valid.repeat_interleave(S, 0)  # (B S, L)
        tokens = torch.where(scene_valid.unsqueeze(-1), self.ln_encoder(x), 0.0)  # 𝒮^e, (B S, L, D)

        # 3. decoder: the ego's token attends to its own scene's N_a + M tokens (and the route's R with `route`)
        memory, ego_relations, mask = self.decoder_memory(batch, scenes, tokens, poses, valid, agent_pose[:, :1])
        query = tokens[:, None, :1]  # 𝒜^e, (B S, 1, 1, D)
        for layer in self.decoder:
            query = layer(query, memory, ego_relations, mask)
        feature = self.ln_decoder(query).view(B, S, -1)  # 𝒜, (B, S, D)

        # 4. heads
        score = self.score_head(feature).squeeze(-1).float()  # (B, S)
        plan = self.plan_head(feature).float().view(B, S, T, len(FutureFeature)) * self.plan_scale
        return SceneScores(score=score, ego_plan=plan)

    def save_pretrained(self, directory: str | Path, extra_config: dict[str, Any] | None = None) -> None:
        """Write `model.safetensors` and `config.json` ({"evaluator": ..., **extra_config}) into `directory`."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        save_weights(self, directory / WEIGHTS_FILE)
        config = {CONFIG_KEY: self.config.to_dict(), **(extra_config or {})}
        (directory / CONFIG_FILE).write_text(json.dumps(config, indent=2) + "\n")

    @classmethod
    def from_pretrained(cls, directory: str | Path, device: torch.device | str = "cpu") -> SceneEvaluator:
        """Load an evaluator written by `save_pretrained` (or a `gendrive train reward` checkpoint directory)."""
        directory = Path(directory)
        model = cls(read_config(directory)[0])
        try:
            model.load_state_dict(load_file(directory / WEIGHTS_FILE, device=str(device)))
        except (OSError, RuntimeError) as exc:
            raise ReadError(directory / WEIGHTS_FILE, f"cannot load the evaluator's weights: {exc}") from exc
        return model.to(device)


def read_config(directory: str | Path) -> tuple[EvaluatorConfig, dict[str, Any]]:
    """The evaluator config of a checkpoint and the rest of its config.json, without loading the weights.

    Raises:
        ReadError: no config.json, or not a scene evaluator's.
    """
    path = Path(directory) / CONFIG_FILE
    try:
        data = json.loads(path.read_text())
        return EvaluatorConfig.from_dict(data[CONFIG_KEY]), data
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise ReadError(path, f"not a scene evaluator's config (`gendrive train reward` writes one): {exc}") from exc


def generator_config(spec: str | Path) -> ModelConfig:
    """The model config of a generator run, checkpoint or `pretrained:NAME` (its config.json's "model").

    Raises:
        ReadError: no generator config there.
    """
    folder = pretrained_path(str(spec)) if is_pretrained(spec) else Path(spec)
    path = folder / CONFIG_FILE
    try:
        return ModelConfig.from_dict(json.loads(path.read_text())["model"])
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise ReadError(path, f"not a gendrive generator's run or checkpoint: {exc}") from exc


def check_generator(directory: str | Path, generator: ModelConfig) -> EvaluatorConfig:
    """Refuse an evaluator checkpoint that was not trained on scenes of the kind this generator makes.

    What the evaluator reads is compared: the samples' feature config (N_a, T_f, the intervals, M, R, ...), its own
    and that of the generator it was trained with. The generator's widths and depths are not: they do not change
    what a scene is, so an evaluator trained on a small generator's scenes also scores a deeper or wider one's.

    Args:
        directory: the evaluator's checkpoint directory.
        generator: the config of the generator whose scenes it is to score.

    Returns:
        The evaluator's config.

    Raises:
        ReadError: not an evaluator checkpoint, or one that records no generator.
        ValueError: the evaluator's feature config or its recorded generator's differs from `generator`'s (the
            message lists the differing fields).
    """
    config, data = read_config(directory)
    try:
        trained_on = ModelConfig.from_dict(data[GENERATOR_KEY]["model"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ReadError(Path(directory) / CONFIG_FILE, f"records no generator config: {exc}") from exc
    problems = {f"features.{line}" for line in config_differences(generator.features, config.features)}
    problems |= {f"features.{line}" for line in config_differences(generator.features, trained_on.features)}
    if problems:
        raise ValueError(
            f"the scene evaluator {directory} was trained for another generator config (this generator's value "
            f"!= the evaluator's): {'; '.join(sorted(problems))}"
        )
    return config

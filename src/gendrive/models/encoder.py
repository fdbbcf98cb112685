"""The query-centric scene encoder of §III-A: (O, M) -> C ∈ R^{(N+M) × D}.

1. Each agent's history, in the agent's own frame at t, goes through one time-axis self-attention layer
   (N × T_h × D_o -> N × D); each map polyline, in the frame of its first point, through a point MLP and a max-pool
   (M × N_p × D_p -> M × D).
2. The N + M tokens are fused by a query-centric Transformer encoder: token i attends to its `knn` nearest
   elements j, with the embedded pose of j in i's frame added to keys and values (see `layers.py`). No absolute
   coordinate enters any token, so C is invariant to a global rotation and translation of the scene.

The encoder also embeds what the denoiser needs from the scene, once per plan: the agent-agent relations of the
N_a predicted agents, and the ego's R route polylines with their relations to the ego.

Following the module docstrings of nanoGPT, shapes are commented at each reshape: B scenes, N agents, T_h history
steps, M map polylines, N_p points, R route polylines, L = N + M tokens, k neighbours, D width.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from gendrive.data.roadmap import SignalState
from gendrive.data.scenario import AgentType
from gendrive.features.spec import AgentFeature, MapElement, MapFeature
from gendrive.models.config import ModelConfig
from gendrive.models.frames import relative_pose, rotate, to_local, wrap_angle
from gendrive.models.layers import MLP, FactoredRelations, NeighborAttention, RelationEmbedding, SelfAttention

#: Box sizes are divided by this before entering the network [m].
SIZE_SCALE = 5.0


@dataclass
class SceneEncoding:
    """The scene condition C and the relations the denoiser reuses (all in the ego frame at t).

    Attributes:
        tokens: C, (B, N + M, D); zero at padded elements.
        valid: (B, N + M) bool: agents valid at t, polylines with at least one valid point.
        poses: (B, N + M, 3) anchor pose of each element (agent pose at t; first polyline point and heading).
        neighbors: (B, N + M, k) indices of each element's k nearest elements.
        neighbor_valid: (B, N + M, k) bool.
        relations: embeddings of each neighbour's pose in the element's frame, (B, N + M, k) pairs kept factored
            (`FactoredRelations.materialize` gives the (B, rows, k, D) embeddings).
        agent_relations: (B, N_a, N_a, D) embeddings of agent j's pose in agent i's frame.
        route_tokens: (B, R, D) route polylines.
        route_valid: (B, R) bool.
        route_relations: (B, R, D) embeddings of each route polyline's pose in the ego's frame.
    """

    tokens: Tensor
    valid: Tensor
    poses: Tensor
    neighbors: Tensor
    neighbor_valid: Tensor
    relations: FactoredRelations
    agent_relations: Tensor
    route_tokens: Tensor
    route_valid: Tensor
    route_relations: Tensor


class AgentHistoryEncoder(nn.Module):
    """One time-axis self-attention layer over each agent's history, read out at the current step t.

    Per step features, in the agent's frame at t: x, y, cos/sin of the heading, vx, vy, length, width.
    """

    def __init__(self, config: ModelConfig):
        super().__init__()
        D = config.d_model
        self.position_scale, self.speed_scale = config.position_scale, config.speed_scale
        self.embed = nn.Linear(8, D)
        self.step = nn.Parameter(torch.zeros(config.features.history_steps, D))
        self.ln_attn = nn.LayerNorm(D)
        self.attn = SelfAttention(D, config.num_heads, config.dropout)
        self.ln_mlp = nn.LayerNorm(D)
        self.mlp = MLP(D, config.mlp_ratio * D, D, config.dropout)
        self.agent_type = nn.Embedding(len(AgentType), D)
        self.ego = nn.Embedding(2, D)

    def forward(self, agents: Tensor, valid: Tensor, types: Tensor, anchor: Tensor) -> Tensor:
        """Args:
            agents: (B, N, T_h, D_o) histories in the ego frame, channels `AgentFeature`.
            valid: (B, N, T_h) bool.
            types: (B, N) `AgentType`.
            anchor: (B, N, 3) each agent's pose at t.

        Returns:
            (B, N, D).
        """
        origin, heading = anchor[:, :, None, :2], anchor[:, :, None, 2]  # (B, N, 1, 2), (B, N, 1)
        xy = to_local(agents[..., [AgentFeature.X, AgentFeature.Y]], origin, heading) / self.position_scale
        dh = wrap_angle(agents[..., AgentFeature.HEADING] - heading)
        vel = rotate(agents[..., [AgentFeature.VX, AgentFeature.VY]], -heading) / self.speed_scale
        size = agents[..., [AgentFeature.LENGTH, AgentFeature.WIDTH]] / SIZE_SCALE
        feats = torch.cat([xy, dh.cos().unsqueeze(-1), dh.sin().unsqueeze(-1), vel, size], dim=-1)  # (B,N,T_h,8)
        feats = torch.where(valid.unsqueeze(-1), feats, 0.0)
        x = self.embed(feats) + self.step  # (B, N, T_h, D)
        x = x + self.attn(self.ln_attn(x), valid)
        x = x + self.mlp(self.ln_mlp(x))
        is_ego = torch.zeros_like(types)
        is_ego[:, 0] = 1
        return x[:, :, -1] + self.agent_type(types.clamp(0, len(AgentType) - 1)) + self.ego(is_ego)  # (B, N, D)


class PolylineEncoder(nn.Module):
    """A point MLP and a max-pool over each polyline's valid points, in the frame of its first valid point.

    Per point features: x, y, cos/sin of the heading, all relative to the anchor.
    """

    def __init__(self, config: ModelConfig):
        super().__init__()
        D = config.d_model
        self.position_scale = config.position_scale
        self.point = nn.Sequential(nn.Linear(4, D // 2), nn.ReLU(inplace=True), nn.Linear(D // 2, D))

    def forward(self, points: Tensor, valid: Tensor, anchor: Tensor) -> Tensor:
        """Args:
            points: (B, M, N_p, D_p) polylines in the ego frame, channels `MapFeature`.
            valid: (B, M, N_p) bool.
            anchor: (B, M, 3) each polyline's anchor pose.

        Returns:
            (B, M, D); 0 for polylines without valid points.
        """
        origin, heading = anchor[:, :, None, :2], anchor[:, :, None, 2]
        xy = to_local(points[..., [MapFeature.X, MapFeature.Y]], origin, heading) / self.position_scale
        dh = wrap_angle(points[..., MapFeature.HEADING] - heading)
        feats = torch.cat([xy, dh.cos().unsqueeze(-1), dh.sin().unsqueeze(-1)], dim=-1)  # (B, M, N_p, 4)
        feats = torch.where(valid.unsqueeze(-1), feats, 0.0)
        x = self.point(feats).masked_fill_(~valid.unsqueeze(-1), float("-inf")).amax(dim=-2)  # (B, M, D)
        return torch.where(valid.any(-1, keepdim=True), x, 0.0)


def polyline_anchor(points: Tensor, valid: Tensor) -> Tensor:
    """(B, M, N_p, D_p), (B, M, N_p) -> (B, M, 3): position and heading of each polyline's first valid point."""
    first = valid.int().argmax(dim=-1, keepdim=True)  # (B, M, 1)
    chans = [MapFeature.X, MapFeature.Y, MapFeature.HEADING]
    return torch.gather(points[..., chans], 2, first[..., None].expand(-1, -1, -1, 3)).squeeze(2)


class QueryCentricLayer(nn.Module):
    """Pre-LN residual block: k-nearest-neighbour relative attention, then an MLP."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        D = config.d_model
        self.ln_attn = nn.LayerNorm(D)
        self.attn = NeighborAttention(D, config.num_heads, config.dropout)
        self.ln_mlp = nn.LayerNorm(D)
        self.mlp = MLP(D, config.mlp_ratio * D, D, config.dropout)

    def forward(self, x: Tensor, neighbors: Tensor, relations: Tensor | FactoredRelations, mask: Tensor) -> Tensor:
        """x (B, L, D) -> (B, L, D); the other arguments as in `NeighborAttention.forward`."""
        x = x + self.attn(self.ln_attn(x), neighbors, relations, mask)
        return x + self.mlp(self.ln_mlp(x))


class SceneEncoder(nn.Module):
    """(agent histories, map polylines, route) -> `SceneEncoding` (C and the relations)."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        D = config.d_model
        self.config = config
        self.agents = AgentHistoryEncoder(config)
        self.polylines = PolylineEncoder(config)
        self.route = PolylineEncoder(config)
        self.map_type = nn.Embedding(len(MapElement), D)
        self.signal = nn.Embedding(len(SignalState), D)
        self.speed_limit = nn.Linear(2, D)
        self.relation = RelationEmbedding(
            D, config.relation_hidden, config.fourier_bands, config.relation_wavelengths, config.heading_harmonics
        )
        self.layers = nn.ModuleList(QueryCentricLayer(config) for _ in range(config.encoder_layers))
        self.ln_f = nn.LayerNorm(D)

    def forward(self, batch: dict[str, Tensor]) -> SceneEncoding:
        """Encode a batch of samples (keys of `gendrive.features.spec`, each with a leading batch axis B)."""
        cfg = self.config
        agents, agents_valid = batch["agents"].float(), batch["agents_valid"].bool()
        map_points, map_valid = batch["map_points"].float(), batch["map_valid"].bool()
        route_points, route_valid = batch["route_points"].float(), batch["route_valid"].bool()
        B = agents.shape[0]

        # 1. per-element encodings in local frames
        agent_pose = agents[:, :, -1, [AgentFeature.X, AgentFeature.Y, AgentFeature.HEADING]]  # (B, N, 3)
        agent_ok = agents_valid[:, :, -1]  # (B, N)
        agent_tokens = self.agents(agents, agents_valid, batch["agents_type"].long(), agent_pose)  # (B, N, D)
        map_pose = polyline_anchor(map_points, map_valid)  # (B, M, 3)
        map_ok = map_valid.any(-1)  # (B, M)
        limit = batch["map_speed_limit"].float()
        limit_feats = torch.stack([limit / cfg.speed_scale, (limit > 0).float()], dim=-1)  # (B, M, 2)
        map_tokens = (
            self.polylines(map_points, map_valid, map_pose)
            + self.map_type(batch["map_type"].long().clamp(0, len(MapElement) - 1))
            + self.signal(batch["map_signal"].long().clamp(0, len(SignalState) - 1))
            + self.speed_limit(limit_feats)
        )  # (B, M, D)
        x = torch.cat([agent_tokens, map_tokens], dim=1)  # (B, L, D)
        poses = torch.cat([agent_pose, map_pose], dim=1)  # (B, L, 3)
        valid = torch.cat([agent_ok, map_ok], dim=1)  # (B, L)
        x = torch.where(valid.unsqueeze(-1), x, 0.0)

        # 2. k nearest valid elements of every element, and their relative poses
        L = x.shape[1]
        dist = torch.cdist(poses[..., :2], poses[..., :2], compute_mode="donot_use_mm_for_euclid_dist")  # (B, L, L)
        dist = dist.masked_fill(~valid[:, None, :], float("inf"))
        near, neighbors = torch.topk(dist, min(cfg.knn, L), dim=-1, largest=False)  # (B, L, k)
        neighbor_valid = torch.isfinite(near) & valid.unsqueeze(-1)
        neighbor_pose = poses[torch.arange(B, device=x.device)[:, None, None], neighbors]  # (B, L, k, 3)
        relations = self.relation.factored(relative_pose(poses.unsqueeze(2), neighbor_pose), cfg.num_heads)

        # 3. query-centric fusion
        for layer in self.layers:
            x = layer(x, neighbors, relations, neighbor_valid)
        tokens = torch.where(valid.unsqueeze(-1), self.ln_f(x), 0.0)

        # 4. what the denoiser reuses: agent-agent relations of the N_a predicted agents, the ego's route
        na = cfg.features.num_predicted
        agent_relations = self.relation(relative_pose(agent_pose[:, :na, None], agent_pose[:, None, :na]))
        route_pose = polyline_anchor(route_points, route_valid)  # (B, R, 3)
        route_ok = route_valid.any(-1)
        route_tokens = self.route(route_points, route_valid, route_pose)  # (B, R, D)
        route_relations = self.relation(relative_pose(agent_pose[:, :1], route_pose))  # (B, R, D)
        return SceneEncoding(
            tokens=tokens,
            valid=valid,
            poses=poses,
            neighbors=neighbors,
            neighbor_valid=neighbor_valid,
            relations=relations,
            agent_relations=agent_relations,
            route_tokens=route_tokens,
            route_valid=route_ok,
            route_relations=route_relations,
        )

"""Building blocks shared by the encoder and the denoiser: MLP, relative-pose embedding and three attentions.

Every attention is batched (no loop over agents or polylines) and pre-LN residual blocks are built from them in
`encoder.py` and `denoiser.py`. Relative poses enter attention the query-centric way (QCNet, Zhou et al. 2023;
VBD's `QCMHA`, qiaozhijian/VBD vbd/model/modules.py): the embedding r_ij of the pose of element j in the frame of
query i is added to key j and to value j, per head: score_ij = q_i · (k_j + r_ij) / sqrt(d),
out_i = Σ_j softmax(score)_ij (v_j + r_ij).

Speed (benchmarks/model_latency.py): relations shared by many attention calls are laid out once
(`NeighborAttention.relation_layout`, `AgentAttention.relation_layout`, `CrossAttention.memory`) so that each
call multiplies without copying them; the encoder's (N + M) × k relations stay factored as r_ij = W h_ij + b
(`FactoredRelations`), which removes the largest matmul of the encoder and reads C = relation_hidden < D numbers
per pair, shared by all heads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class MLP(nn.Module):
    """Linear -> GELU -> Linear (-> dropout)."""

    def __init__(self, d_in: int, d_hidden: int, d_out: int, dropout: float = 0.0):
        super().__init__()
        self.fc = nn.Linear(d_in, d_hidden)
        self.proj = nn.Linear(d_hidden, d_out)
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: Tensor) -> Tensor:
        return self.dropout(self.proj(F.gelu(self.fc(x))))


class RelationEmbedding(nn.Module):
    """Fourier features of a relative pose (Δx, Δy, Δheading) followed by an MLP, -> R^D.

    Positions use `bands` fixed frequencies 2π/λ with λ log-spaced in `wavelengths` [m]; the heading uses the
    harmonics cos(n Δθ), sin(n Δθ), n = 1 ... `harmonics` (periodic, so wrapping is harmless); log(1 + distance)
    is appended. (QCNet's and VBD's FourierEmbedding learn their frequencies; fixed ones suffice here.)
    """

    freqs: Tensor
    harmonics: Tensor

    def __init__(self, d_model: int, hidden: int, bands: int, wavelengths: tuple[float, float], harmonics: int):
        super().__init__()
        lo, hi = wavelengths
        wl = torch.logspace(math.log10(lo), math.log10(hi), bands)
        self.register_buffer("freqs", 2 * math.pi / wl, persistent=False)
        self.register_buffer("harmonics", torch.arange(1, harmonics + 1, dtype=torch.float32), persistent=False)
        d_in = 4 * bands + 2 * harmonics + 1
        self.mlp = nn.Sequential(  # the ReLU in place: h is the largest tensor of the encoder
            nn.Linear(d_in, hidden), nn.LayerNorm(hidden), nn.ReLU(inplace=True), nn.Linear(hidden, d_model)
        )

    def hidden(self, rel: Tensor) -> Tensor:
        """(..., 3) relative poses [m, m, rad] -> (..., hidden): the MLP's hidden layer h = ReLU(LN(W_1 φ + b_1))."""
        rel = rel.float()
        xy = rel[..., :2].unsqueeze(-1) * self.freqs  # (..., 2, bands)
        th = rel[..., 2:3] * self.harmonics  # (..., harmonics)
        dist = torch.log1p(torch.linalg.vector_norm(rel[..., :2], dim=-1, keepdim=True))
        feats = torch.cat([xy.cos().flatten(-2), xy.sin().flatten(-2), th.cos(), th.sin(), dist], dim=-1)
        return self.mlp[:3](feats)

    def forward(self, rel: Tensor) -> Tensor:
        """(..., 3) relative poses [m, m, rad] -> (..., D): r = W h + b."""
        return self.mlp[3](self.hidden(rel))

    def factored(self, rel: Tensor, num_heads: int) -> FactoredRelations:
        """(B, L, k, 3) relative poses -> the same embeddings as `forward`, kept factored for `NeighborAttention`."""
        out = self.mlp[3]
        hidden = self.hidden(rel)  # (B, L, k, C)
        heads = (num_heads, out.out_features // num_heads)
        return FactoredRelations(hidden, out.weight.view(*heads, -1), out.bias.view(heads))


@dataclass
class FactoredRelations:
    """Relation embeddings r_ij = W h_ij + b of L queries with k keys each, kept as h_ij (`RelationEmbedding.factored`).

    The relation terms of attention then read C = `relation_hidden` numbers per pair, shared by the H heads, and
    the (L × k × D) relations are never formed: per head h,
    q_h·r_ij = (W_hᵀ q_h)·h_ij + q_h·b_h, where the last term is the same for every key of query i and so cancels
    in the softmax, and Σ_j a_ij r_ij = W_h (Σ_j a_ij h_ij) + b_h, since the weights a_ij sum to 1.

    Attributes:
        hidden: (B, L, k, C) h_ij.
        weight: (H, d, C) W split by head (a view of the embedding's output layer, so gradients reach it).
        bias: (H, d) b split by head.
    """

    hidden: Tensor
    weight: Tensor
    bias: Tensor

    def materialize(self, rows: int) -> Tensor:
        """r_ij of the first `rows` queries, (B, rows, k, D) (the denoiser's agents)."""
        H, d, C = self.weight.shape
        return F.linear(self.hidden[:, :rows], self.weight.reshape(H * d, C), self.bias.reshape(H * d))

    def scores(self, q: Tensor) -> Tensor:
        """q (B, L, H, d) -> (B, L, H, k): q_h·r_ij up to a per-query constant (softmax-invariant, see above)."""
        B, L, H, _ = q.shape
        projected = torch.einsum("blhd,hdc->blhc", q, self.weight).reshape(B * L, H, -1)  # W_hᵀ q_h, (B L, H, C)
        by_key = self.hidden.flatten(0, 1) @ projected.transpose(1, 2)  # (B L, k, H): h_ij read in place
        return by_key.view(B, L, -1, H).transpose(-1, -2)

    def values(self, weights: Tensor) -> Tensor:
        """weights (B, L, H, k), each row summing to 1 -> Σ_j a_ij r_ij, (B, L, H, d)."""
        B, L, H, kn = weights.shape
        pooled = (weights.reshape(B * L, H, kn) @ self.hidden.flatten(0, 1)).view(B, L, H, -1)  # Σ_j a_ij h_ij
        return torch.einsum("blhc,hdc->blhd", pooled, self.weight) + self.bias


def nonempty(mask: Tensor) -> Tensor:
    """Let rows with no valid key attend to every key (their output is discarded), so softmax never sees -inf only."""
    return mask | ~mask.any(dim=-1, keepdim=True)


class SelfAttention(nn.Module):
    """Plain masked multi-head self-attention over the second-to-last axis (the time axis of agent histories).

    Args:
        d_model: D.
        num_heads: heads.
        dropout: dropout on the output projection.
    """

    def __init__(self, d_model: int, num_heads: int, dropout: float = 0.0):
        super().__init__()
        self.num_heads = num_heads
        self.qkv = nn.Linear(d_model, 3 * d_model)
        self.out = nn.Linear(d_model, d_model)
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: Tensor, mask: Tensor) -> Tensor:
        """x (..., T, D), mask (..., T) bool valid keys -> (..., T, D)."""
        *lead, T, D = x.shape
        H = self.num_heads
        q, k, v = self.qkv(x).reshape(-1, T, 3, H, D // H).permute(2, 0, 3, 1, 4)  # each (R, H, T, d), R rows
        attn_mask = nonempty(mask.reshape(-1, T))[:, None, None, :]  # (R, 1, 1, T)
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=attn_mask)  # (R, H, T, d): 4-D for fused kernels
        return self.dropout(self.out(out.transpose(1, 2).reshape(*lead, T, D)))


class NeighborAttention(nn.Module):
    """Query-centric self-attention where each token attends to its own k nearest tokens (the encoder's fusion).

    Written to stay memory-light at paper size (L = 450 tokens, k = 64): q·k_j comes from one dense (L × L) score
    matrix per head, gathered at the neighbours, and Σ_j a_ij v_j from the weights scattered back into it, so that
    per-neighbour keys and values are never materialised; only the relation terms q·r_ij and Σ_j a_ij r_ij touch
    the relations, laid out once per scene: as (L × k × D) embeddings by `relation_layout`, or factored
    (`FactoredRelations`, the encoder's: C < D numbers per pair shared by the heads).
    """

    def __init__(self, d_model: int, num_heads: int, dropout: float = 0.0):
        super().__init__()
        self.num_heads = num_heads
        self.qkv = nn.Linear(d_model, 3 * d_model)
        self.out = nn.Linear(d_model, d_model)
        self.dropout = nn.Dropout(dropout)

    @staticmethod
    def relation_layout(relations: Tensor, num_heads: int) -> Tensor:
        """(B, L, k, D) relations -> (B, L, H, k, d), the layout `forward` multiplies with (shared by all layers)."""
        B, L, kn, D = relations.shape
        return relations.view(B, L, kn, num_heads, D // num_heads).transpose(2, 3).contiguous()

    def forward(self, x: Tensor, neighbors: Tensor, relations: Tensor | FactoredRelations, mask: Tensor) -> Tensor:
        """Args:
            x: (B, L, D) tokens.
            neighbors: (B, L, k) indices into L of each query's keys (distinct within a row).
            relations: embeddings of the key poses in each query's frame: (B, L, H, k, d) from `relation_layout`,
                or `FactoredRelations` of (B, L, k) pairs.
            mask: (B, L, k) bool, valid keys.

        Returns:
            (B, L, D).
        """
        B, L, D = x.shape
        H, d, kn = self.num_heads, D // self.num_heads, neighbors.shape[-1]
        q, k, v = self.qkv(x).view(B, L, 3, H, d).unbind(2)  # each (B, L, H, d)
        q = q / math.sqrt(d)  # every score below is then scaled already
        index = neighbors[:, None].expand(B, H, L, kn)  # (B, H, L, k)
        dense = q.transpose(1, 2) @ k.permute(0, 2, 3, 1)  # (B, H, L, L)
        if isinstance(relations, FactoredRelations):
            relation_scores = relations.scores(q)
        else:
            relation_scores = (q.unsqueeze(-2) @ relations.transpose(-1, -2)).squeeze(-2)  # q·r_ij, (B, L, H, k)
        scores = dense.gather(-1, index).transpose(1, 2) + relation_scores  # + q·k_j
        weights = scores.masked_fill_(~nonempty(mask)[:, :, None], float("-inf")).softmax(dim=-1)  # (B, L, H, k)
        # the weights back in (B, H, L, L); without gradients, into the memory of the dense scores (read already)
        spread = dense.zero_() if not dense.requires_grad else torch.zeros_like(dense)
        spread.scatter_(-1, index, weights.transpose(1, 2).to(spread.dtype))
        out = (spread @ v.transpose(1, 2)).transpose(1, 2)  # Σ_j a_ij v_j, (B, L, H, d)
        if isinstance(relations, FactoredRelations):
            out = out + relations.values(weights)
        else:
            out = out + (weights.unsqueeze(-2) @ relations).squeeze(-2)  # Σ_j a_ij r_ij
        return self.dropout(self.out(out.reshape(B, L, D)))


class AgentAttention(nn.Module):
    """Relative self-attention among the N_a agents of each generated scene, relations shared by the S samples.

    The relation terms are applied algebraically, q·(k_j + r_ij) = q·k_j + q·r_ij and Σ a_ij (v_j + r_ij), so that
    the (N_a × N_a × D) relations are stored once per scene however many samples are drawn, and laid out once per
    plan (`relation_layout`) for all K steps and every block.
    """

    def __init__(self, d_model: int, num_heads: int, dropout: float = 0.0):
        super().__init__()
        self.num_heads = num_heads
        self.qkv = nn.Linear(d_model, 3 * d_model)
        self.out = nn.Linear(d_model, d_model)
        self.dropout = nn.Dropout(dropout)

    @staticmethod
    def relation_layout(relations: Tensor, num_heads: int) -> Tensor:
        """(B, N_a, N_a, D) relations -> (B, H, N_a, N_a, d), the layout `forward` multiplies with."""
        B, N, _, D = relations.shape
        return relations.view(B, N, N, num_heads, D // num_heads).permute(0, 3, 1, 2, 4).contiguous()

    def forward(self, x: Tensor, relations: Tensor, mask: Tensor) -> Tensor:
        """Args:
            x: (B, S, N_a, D) agent tokens of S samples per scene.
            relations: r_ij, agent j in agent i's frame: (B, N_a, N_a, D), or (B, H, N_a, N_a, d) from
                `relation_layout` (once for many calls).
            mask: (B, N_a) bool, valid agents (keys).

        Returns:
            (B, S, N_a, D).
        """
        B, S, N, D = x.shape
        H, d = self.num_heads, D // self.num_heads
        r = self.relation_layout(relations, H) if relations.dim() == 4 else relations  # (B, H, N_i, N_j, d)
        q, k, v = self.qkv(x).view(B, S, N, 3, H, d).permute(3, 0, 1, 4, 2, 5)  # each (B, S, H, N, d)
        q = q / math.sqrt(d)  # every score below is then scaled already
        by_query = q.permute(0, 2, 3, 1, 4)  # (B, H, N_i, S, d): one matmul per (scene, head, query agent)
        relation_scores = (by_query @ r.transpose(-1, -2)).permute(0, 3, 1, 2, 4)  # q_i·r_ij, (B, S, H, N, N)
        ignored = torch.zeros(B, 1, 1, 1, N, dtype=relation_scores.dtype, device=x.device)  # -inf at padded keys
        scores = relation_scores + ignored.masked_fill_(~nonempty(mask)[:, None, None, None, :], float("-inf"))
        scores = scores.contiguous()  # (the sum may keep the permuted layout of its first term)
        scores.view(-1, N, N).baddbmm_(q.reshape(-1, N, d), k.reshape(-1, N, d).transpose(1, 2))  # + q·k_j
        weights = scores.softmax(dim=-1)  # (B, S, H, N, N)
        relation_values = (weights.permute(0, 2, 3, 1, 4) @ r).permute(0, 3, 1, 2, 4)  # Σ_j a_ij r_ij
        out = weights @ v + relation_values  # (B, S, H, N, d)
        return self.dropout(self.out(out.transpose(2, 3).reshape(B, S, N, D)))


class CrossAttention(nn.Module):
    """Cross-attention of S queries per group to a fixed set of keys per group (the denoiser's scene and route).

    Keys and values depend only on the scene encoding, so `memory` projects them once per plan; `forward` then
    runs every diffusion step and sample in one `scaled_dot_product_attention` call with the S samples as the
    query length.
    """

    def __init__(self, d_model: int, num_heads: int, dropout: float = 0.0):
        super().__init__()
        self.num_heads = num_heads
        self.q = nn.Linear(d_model, d_model)
        self.kv = nn.Linear(d_model, 2 * d_model)
        self.out = nn.Linear(d_model, d_model)
        self.dropout = nn.Dropout(dropout)

    def memory(self, tokens: Tensor, relations: Tensor, index: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Project keys and values: k_gj = W_k m_j + r_gj, v_gj = W_v m_j + r_gj.

        Args:
            tokens: (B, L, D) memory tokens.
            relations: (B, G, K, D) embeddings of each key's pose in the frame of its group's query.
            index: (B, G, K) indices into L of each group's keys; None when `tokens` is (B, G, K, D) already.

        Returns:
            (keys, values), each (B, G, H, K, d).
        """
        B, G, K, D = relations.shape
        kv = self.kv(tokens)
        if index is not None:  # rows b L + j of the flattened (B L, 2D) projections, one contiguous copy each
            offsets = torch.arange(B, device=index.device)[:, None, None] * tokens.shape[1]
            kv = kv.flatten(0, 1).index_select(0, (index + offsets).flatten())  # (B G K, 2D)
        kv = kv.view(B, G, K, 2, D).add_(relations.unsqueeze(-2))  # + r_gj, to both, in the fresh projections
        k, v = kv.view(B, G, K, 2, self.num_heads, -1).permute(3, 0, 1, 4, 2, 5)  # each (B, G, H, K, d)
        return k, v

    def forward(self, x: Tensor, memory: tuple[Tensor, Tensor], mask: Tensor) -> Tensor:
        """Args:
            x: (B, S, G, D) queries: S samples of G groups (agents, or the ego alone).
            memory: from `memory`, each (B, G, H, K, d).
            mask: (B, G, K) bool, valid keys.

        Returns:
            (B, S, G, D).
        """
        B, S, G, D = x.shape
        H = self.num_heads
        q = self.q(x).view(B, S, G, H, D // H).permute(0, 2, 3, 1, 4).reshape(B * G, H, S, D // H)
        k, v = (t.flatten(0, 1) for t in memory)  # (B G, H, K, d): 4-D for fused kernels
        mask = nonempty(mask).flatten(0, 1)[:, None, None, :]  # (B G, 1, 1, K)
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask).view(B, G, H, S, D // H)
        return self.dropout(self.out(out.permute(0, 3, 1, 2, 4).reshape(B, S, G, D)))

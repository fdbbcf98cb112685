"""The optimised attention paths equal a straightforward restatement of the equations.

`layers.py` computes the relation terms algebraically (laid out once, factored as r = W h + b, keys and values of
the scene projected once per plan); here every attention is restated the textbook way, with each key k_j + r_ij
and value v_j + r_ij formed explicitly (README "Scene generator", layers.py module docstring), and patched into
the model in place of the optimised forward passes: the encoder, one denoising step, a full sampled chain under a
fixed generator and a training step's gradients must agree.
"""

import dataclasses
import math

import pytest
import torch
from torch import Tensor

from gendrive.features import SMALL
from gendrive.models import GenDrive, ModelConfig, state_from_history
from gendrive.models.frames import relative_pose
from gendrive.models.layers import (
    AgentAttention,
    CrossAttention,
    FactoredRelations,
    NeighborAttention,
    RelationEmbedding,
    nonempty,
)
from gendrive.testing import random_batch

TINY = dataclasses.replace(ModelConfig.small(), d_model=32, num_heads=4, encoder_layers=2, decoder_layers=2, knn=12)


def attend(q: Tensor, keys: Tensor, values: Tensor, mask: Tensor, num_heads: int) -> Tensor:
    """Σ_j softmax_j(q·key_j / sqrt(d)) value_j per head: q (..., D), keys, values (..., K, D), mask (..., K)."""
    *lead, K, D = keys.shape
    d = D // num_heads
    qh, kh, vh = q.view(*lead, num_heads, d), keys.view(*lead, K, num_heads, d), values.view(*lead, K, num_heads, d)
    scores = torch.einsum("...hd,...khd->...hk", qh, kh) / math.sqrt(d)
    weights = scores.masked_fill(~nonempty(mask).unsqueeze(-2), float("-inf")).softmax(-1)
    return torch.einsum("...hk,...khd->...hd", weights, vh).reshape(*lead, D)


def full_relations(relations: Tensor | FactoredRelations, num_heads: int) -> Tensor:
    """Neighbour relations as (B, L, k, D) embeddings, from either form `NeighborAttention` takes."""
    if isinstance(relations, FactoredRelations):
        return relations.materialize(relations.hidden.shape[1])
    B, L, H, kn, d = relations.shape
    return relations.transpose(2, 3).reshape(B, L, kn, H * d)


def reference_neighbor(self: NeighborAttention, x, neighbors, relations, mask):
    q, k, v = self.qkv(x).chunk(3, dim=-1)
    r = full_relations(relations, self.num_heads)
    rows = torch.arange(x.shape[0])[:, None, None]
    out = attend(q, k[rows, neighbors] + r, v[rows, neighbors] + r, mask, self.num_heads)  # (B, L, D)
    return self.out(out)


def reference_agent(self: AgentAttention, x, relations, mask):
    B, S, N, D = x.shape
    if relations.dim() == 5:  # (B, H, N, N, d) -> (B, N, N, D)
        relations = relations.permute(0, 2, 3, 1, 4).reshape(B, N, N, D)
    q, k, v = self.qkv(x).chunk(3, dim=-1)  # (B, S, N, D)
    r = relations[:, None]  # (B, 1, N_i, N_j, D)
    keys, values = k[:, :, None] + r, v[:, :, None] + r  # (B, S, N_i, N_j, D): k_j + r_ij
    return self.out(attend(q, keys, values, mask[:, None, None].expand(B, S, N, N), self.num_heads))


def reference_memory(self: CrossAttention, tokens, relations, index=None):
    if index is not None:
        tokens = torch.stack([tokens[b][index[b]] for b in range(tokens.shape[0])])  # (B, G, K, D)
    k, v = self.kv(tokens).chunk(2, dim=-1)
    return k + relations, v + relations  # each (B, G, K, D)


def reference_cross(self: CrossAttention, x, memory, mask):
    keys, values = memory  # (B, G, K, D)
    S = x.shape[1]
    expand = (-1, S, -1, -1, -1)
    out = attend(self.q(x), keys[:, None].expand(expand), values[:, None].expand(expand), mask[:, None], self.num_heads)
    return self.out(out)


@pytest.fixture
def reference(monkeypatch):
    """Replace the optimised attention passes with the restatements above (restored after the test)."""

    def use() -> None:
        monkeypatch.setattr(NeighborAttention, "forward", reference_neighbor)
        monkeypatch.setattr(AgentAttention, "forward", reference_agent)
        monkeypatch.setattr(CrossAttention, "memory", reference_memory)
        monkeypatch.setattr(CrossAttention, "forward", reference_cross)

    return use


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    model = GenDrive(TINY).eval()
    with torch.no_grad():  # non-zero biases everywhere, so that dropped terms would show
        for p in model.parameters():
            if p.dim() == 1:
                p.add_(0.1 * torch.randn_like(p))
    return model


def test_factored_relations_are_the_embeddings_they_factor():
    torch.manual_seed(0)
    emb = RelationEmbedding(32, hidden=16, bands=4, wavelengths=(2.0, 100.0), harmonics=3)
    rel = torch.randn(2, 7, 5, 3) * torch.tensor([20.0, 20.0, 3.0])
    factored = emb.factored(rel, num_heads=4)
    assert factored.hidden.shape == (2, 7, 5, 16) and factored.weight.shape == (4, 8, 16)
    torch.testing.assert_close(factored.materialize(7), emb(rel), atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(factored.materialize(3), emb(rel)[:, :3], atol=1e-6, rtol=1e-5)


def test_neighbor_attention_over_factored_relations_equals_the_explicit_keys():
    torch.manual_seed(1)
    B, L, kn, D, H = 2, 9, 4, 16, 2
    attn, emb = (
        NeighborAttention(D, H).eval(),
        RelationEmbedding(D, hidden=8, bands=4, wavelengths=(2.0, 50.0), harmonics=2),
    )
    x = torch.randn(B, L, D)
    neighbors = torch.stack([torch.stack([torch.randperm(L)[:kn] for _ in range(L)]) for _ in range(B)])
    mask = torch.rand(B, L, kn) > 0.3
    mask[0, 0] = False  # a query without any valid key: still finite
    poses = torch.randn(B, L, 3) * 10
    rel = relative_pose(poses[:, :, None], poses[torch.arange(B)[:, None, None], neighbors])
    factored = emb.factored(rel, H)
    laid_out = NeighborAttention.relation_layout(emb(rel), H)
    expected = reference_neighbor(attn, x, neighbors, factored, mask)
    torch.testing.assert_close(attn(x, neighbors, factored, mask), expected, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(attn(x, neighbors, laid_out, mask), expected, atol=1e-5, rtol=1e-5)


def test_agent_attention_with_relations_laid_out_once_equals_the_explicit_keys():
    torch.manual_seed(2)
    B, S, N, D, H = 2, 3, 5, 16, 4
    attn = AgentAttention(D, H).eval()
    x, relations = torch.randn(B, S, N, D), torch.randn(B, N, N, D)
    mask = torch.rand(B, N) > 0.3
    mask[:, 0] = True
    expected = reference_agent(attn, x, relations, mask)
    torch.testing.assert_close(attn(x, relations, mask), expected, atol=1e-5, rtol=1e-5)
    laid_out = AgentAttention.relation_layout(relations, H)
    torch.testing.assert_close(attn(x, laid_out, mask), expected, atol=1e-5, rtol=1e-5)


def test_cross_attention_memory_projected_once_equals_the_explicit_keys():
    torch.manual_seed(3)
    B, S, G, L, K, D, H = 2, 3, 4, 10, 6, 16, 4
    attn = CrossAttention(D, H).eval()
    x, tokens, relations = torch.randn(B, S, G, D), torch.randn(B, L, D), torch.randn(B, G, K, D)
    index = torch.randint(0, L, (B, G, K))
    mask = torch.rand(B, G, K) > 0.3
    expected = reference_cross(attn, x, reference_memory(attn, tokens, relations, index), mask)
    torch.testing.assert_close(attn(x, attn.memory(tokens, relations, index), mask), expected, atol=1e-5, rtol=1e-5)


def run(model: GenDrive, batch: dict, noisy: Tensor) -> dict[str, Tensor]:
    """Encoder tokens, one denoising step, a sampled chain (fixed generator) and a training step's gradients."""
    na = TINY.features.num_predicted
    with torch.no_grad():
        encoding = model.encoder(batch)
        ctx = model.denoiser.prepare(encoding, state_from_history(batch["agents"][:, :na]))
        step = model.denoiser(ctx, noisy, 6)
    gen = model.generate(batch, 3, torch.Generator().manual_seed(4), return_chain=True)
    model.zero_grad()
    k = torch.tensor([2, 9])
    model(
        batch, k, torch.randn(2, na, TINY.features.future_steps, 2, generator=torch.Generator().manual_seed(5))
    ).loss.backward()
    grads = {name: p.grad.clone() for name, p in model.named_parameters() if p.grad is not None}
    model.zero_grad()
    return {"tokens": encoding.tokens, "step": step, "chain": gen.chain, "log_probs": gen.log_probs, **grads}


def test_encoder_denoiser_chain_and_gradients_equal_the_reference_computation(model, reference):
    batch = random_batch(SMALL, batch_size=2, seed=9, num_agents=11, num_polylines=60)
    noisy = torch.randn(2, 4, SMALL.num_predicted, SMALL.future_steps, 2, generator=torch.Generator().manual_seed(6))
    fast = run(model, batch, noisy)
    reference()
    slow = run(model, batch, noisy)
    assert fast.keys() == slow.keys() and len(fast) > 4
    for name in fast:
        scale = slow[name].abs().max().clamp(min=1e-6)
        torch.testing.assert_close(fast[name] / scale, slow[name] / scale, atol=1e-5, rtol=0, msg=name)

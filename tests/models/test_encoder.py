import dataclasses
import math

import pytest
import torch

from gendrive.features import SMALL
from gendrive.models.config import ModelConfig
from gendrive.models.encoder import SceneEncoder
from gendrive.models.frames import relative_pose
from gendrive.models.layers import NeighborAttention, RelationEmbedding
from gendrive.testing import move_sample, random_batch

TINY = dataclasses.replace(ModelConfig.small(), d_model=32, num_heads=2, encoder_layers=2, decoder_layers=1, knn=12)


@pytest.fixture(scope="module")
def encoder():
    torch.manual_seed(0)
    return SceneEncoder(TINY).eval()


def test_encoding_shapes_and_padding_are_as_documented(encoder):
    batch = random_batch(SMALL, batch_size=2, seed=3, num_agents=7, num_polylines=40)
    with torch.no_grad():
        enc = encoder(batch)
    L, D, na = SMALL.num_agents + SMALL.num_map_polylines, TINY.d_model, SMALL.num_predicted
    assert enc.tokens.shape == (2, L, D)
    assert enc.neighbors.shape == (2, L, TINY.knn) and enc.relations.materialize(L).shape == (2, L, TINY.knn, D)
    assert enc.agent_relations.shape == (2, na, na, D)
    assert enc.route_tokens.shape == (2, SMALL.num_route_polylines, D) and enc.route_relations.shape[1:] == (8, D)
    assert enc.valid[:, :7].all() and not enc.valid[:, 7 : SMALL.num_agents].any()
    assert (enc.tokens[~enc.valid] == 0).all() and torch.isfinite(enc.tokens).all()
    # neighbours are valid elements only, the element itself first (distance 0)
    assert (enc.neighbors[:, :, 0][enc.valid] == torch.arange(L).expand(2, L)[enc.valid]).all()
    picked_valid = torch.gather(enc.valid, 1, enc.neighbors.flatten(1)).view_as(enc.neighbors)
    assert (picked_valid | ~enc.neighbor_valid).all()


def garbage_padding(batch, seed):
    """The batch with random values in every padded slot (agents, steps, polylines, points, route)."""
    gen = torch.Generator().manual_seed(seed)
    out = dict(batch)
    for key, valid in (("agents", "agents_valid"), ("map_points", "map_valid"), ("route_points", "route_valid")):
        noise = 50 * torch.randn(batch[key].shape, generator=gen)
        out[key] = torch.where(batch[valid][..., None], batch[key], noise)
    return out


def pad(batch, extra_agents, extra_polylines):
    """The batch with more (all-padding) agent and polyline slots appended."""
    out = dict(batch)
    for keys, extra in (
        (("agents", "agents_valid", "agents_type"), extra_agents),
        (("map_points", "map_valid", "map_type", "map_signal", "map_speed_limit"), extra_polylines),
    ):
        for key in keys:
            x = batch[key]
            out[key] = torch.cat([x, 7 * torch.ones((x.shape[0], extra, *x.shape[2:]), dtype=x.dtype)], dim=1)
            if key.endswith("valid"):
                out[key][:, -extra:] = False
    return out


def test_padded_agents_and_polylines_change_nothing(encoder):
    batch = random_batch(SMALL, batch_size=2, seed=5, num_agents=9, num_polylines=50)
    with torch.no_grad():
        ref = encoder(batch)
        noisy = encoder(garbage_padding(batch, 0))
        longer = encoder(pad(garbage_padding(batch, 1), extra_agents=5, extra_polylines=11))
    v = ref.valid
    torch.testing.assert_close(noisy.tokens[v], ref.tokens[v], atol=1e-5, rtol=1e-5)
    N = SMALL.num_agents
    long_tokens = torch.cat([longer.tokens[:, :N], longer.tokens[:, N + 5 : -11]], dim=1)
    torch.testing.assert_close(long_tokens[v], ref.tokens[v], atol=1e-5, rtol=1e-5)
    rv = ref.route_valid
    torch.testing.assert_close(noisy.route_tokens[rv], ref.route_tokens[rv], atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("angle, shift", [(math.pi / 2, (0.0, 0.0)), (2.3, (-350.0, 1200.0)), (-0.7, (40.0, -5.0))])
def test_encoding_is_invariant_to_a_global_rotation_and_translation(encoder, angle, shift):
    batch = random_batch(SMALL, batch_size=2, seed=11)
    with torch.no_grad():
        ref = encoder(batch)
        moved = encoder(move_sample(batch, angle, shift))
    assert (moved.neighbors[ref.valid] == ref.neighbors[ref.valid]).all()
    torch.testing.assert_close(moved.tokens, ref.tokens, atol=2e-4, rtol=1e-4)
    na = SMALL.num_predicted
    pairs = ref.valid[:, :na, None] & ref.valid[:, None, :na]
    torch.testing.assert_close(moved.agent_relations[pairs], ref.agent_relations[pairs], atol=2e-4, rtol=1e-4)
    torch.testing.assert_close(moved.route_tokens, ref.route_tokens, atol=2e-4, rtol=1e-4)
    # ...while the encoding does depend on the scene itself
    other = encoder(random_batch(SMALL, batch_size=2, seed=12))
    assert not torch.allclose(other.tokens, ref.tokens, atol=1e-2)


def test_relative_pose_is_the_key_in_the_query_frame():
    query = torch.tensor([1.0, 2.0, math.pi / 2])
    key = torch.tensor([1.0, 5.0, -math.pi + 0.1])
    torch.testing.assert_close(
        relative_pose(query, key), torch.tensor([3.0, 0.0, math.pi / 2 + 0.1 - 2 * math.pi + 2 * math.pi])
    )


def test_neighbor_attention_equals_attention_over_gathered_keys_with_relations():
    torch.manual_seed(0)
    B, L, kn, D, H = 2, 9, 4, 16, 2
    attn = NeighborAttention(D, H).eval()
    x = torch.randn(B, L, D)
    neighbors = torch.stack([torch.stack([torch.randperm(L)[:kn] for _ in range(L)]) for _ in range(B)])
    rel = torch.randn(B, L, kn, D)
    mask = torch.rand(B, L, kn) > 0.3
    mask[..., 0] = True
    out = attn(x, neighbors, NeighborAttention.relation_layout(rel, H), mask)
    q, k, v = attn.qkv(x).chunk(3, dim=-1)
    expected = torch.zeros(B, L, D)
    for b in range(B):
        for i in range(L):
            for h in range(H):
                sl = slice(h * D // H, (h + 1) * D // H)
                keys = k[b, neighbors[b, i], sl] + rel[b, i, :, sl]
                vals = v[b, neighbors[b, i], sl] + rel[b, i, :, sl]
                s = (keys @ q[b, i, sl]) / math.sqrt(D // H)
                w = s.masked_fill(~mask[b, i], float("-inf")).softmax(-1)
                expected[b, i, sl] = w @ vals
    torch.testing.assert_close(out, attn.out(expected), atol=1e-5, rtol=1e-5)


def test_relation_embedding_is_periodic_in_the_heading():
    emb = RelationEmbedding(16, hidden=8, bands=4, wavelengths=(2.0, 100.0), harmonics=3)
    rel = torch.tensor([[3.0, -1.0, math.pi - 1e-4], [3.0, -1.0, -math.pi + 1e-4]])
    out = emb(rel)
    torch.testing.assert_close(out[0], out[1], atol=1e-3, rtol=1e-3)

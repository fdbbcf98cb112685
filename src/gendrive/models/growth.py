"""A trained generator grown deeper (not in the paper): more encoder layers and denoiser blocks, the same function.

A warm start for a deeper model from a shallower trained one (`gendrive train base --init CKPT --set
encoder_layers=4 --set decoder_layers=4`). Every weight of the source keeps its name and value; the added blocks
come after the source's (before each stack's final LayerNorm), keep their fresh initialisation except the linear
layers whose outputs are added to the residual stream (attention output projections, the MLP's second layer),
which start at zero. Every block is pre-LN residual (`x + f(LN(x))`), so an added block is the identity at the
start and the grown model computes exactly the source's function (tested); training then uses the new depth.
Zero-initialised residual branches as in Goyal et al. 2017 ("Accurate, Large Minibatch SGD", zero-γ) and
Bachlechner et al. 2020 (ReZero); growing a trained Transformer by stacking layers as in Gong et al. 2019
("Efficient Training of BERT by Progressively Stacking").
"""

from __future__ import annotations

import re

import torch
from torch import Tensor

from gendrive.models.config import ModelConfig, config_differences

#: The config fields a grown model increases (the other fields keep the weights' shapes or the source cannot grow).
GROWABLE = ("encoder_layers", "decoder_layers")

#: state-dict prefixes of the two stacks, numbered by block.
_BLOCK = re.compile(r"^(encoder\.layers|denoiser\.blocks)\.(\d+)\.(.+)$")

#: the parameters of a block whose outputs join the residual stream (zeroed in an added block).
_RESIDUAL_OUTPUT = re.compile(r"^((self_|scene_|route_)?attn\.out|mlp\.proj)\.(weight|bias)$")


def grows(source: ModelConfig, target: ModelConfig) -> bool:
    """Whether `target` has more encoder layers or denoiser blocks than `source`."""
    return any(getattr(target, name) > getattr(source, name) for name in GROWABLE)


def grow_state(
    source_state: dict[str, Tensor], source: ModelConfig, target_state: dict[str, Tensor], target: ModelConfig
) -> dict[str, Tensor]:
    """The target model's state: the source's weights, and the added blocks' fresh weights (`target_state`, e.g. a
    new model's `state_dict()`) with their residual output projections zeroed (module docstring).

    Raises:
        ValueError: fewer layers than the source's, or a weight of the target the source does not have at its shape
            (another width, say; the message lists the config fields that differ besides the depths).
    """
    fewer = [
        f"{n}: {getattr(source, n)} > {getattr(target, n)}" for n in GROWABLE if getattr(target, n) < getattr(source, n)
    ]
    if fewer:
        raise ValueError(f"cannot grow the model: layers can be added, not removed ({'; '.join(fewer)})")
    depth = {"encoder.layers": source.encoder_layers, "denoiser.blocks": source.decoder_layers}
    grown: dict[str, Tensor] = {}
    for key, fresh in target_state.items():
        block = _BLOCK.match(key)
        if block is not None and int(block.group(2)) >= depth[block.group(1)]:
            added = _RESIDUAL_OUTPUT.match(block.group(3)) is not None
            grown[key] = torch.zeros_like(fresh) if added else fresh.clone()
            continue
        if key not in source_state or source_state[key].shape != fresh.shape:
            others = [d for d in config_differences(source, target) if d.split(":")[0] not in GROWABLE]
            raise ValueError(
                f"cannot grow the model: the source has no weight {key} of shape {tuple(fresh.shape)} "
                f"(other config differences: {'; '.join(others) or 'none'})"
            )
        grown[key] = source_state[key].to(fresh.dtype).clone()
    return grown

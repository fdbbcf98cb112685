"""A DDPO step's own samples, without the update, for the reward benchmarks (`reward_agreement.py`,
`reward_ego_share.py`): `--contexts` contexts of a cache split (a seeded random choice), `--samples` unguided scenes
of each from the generator (Alg. 1 line 3, `gendrive.train.ddpo.rollout`), 8 contexts per generation as a small
DDPO step, and every reward `--rewards` names (`gendrive.sim.rewards.reward_from_name`, as `gendrive train ddpo
--reward` takes them)."""

from __future__ import annotations

import argparse
from collections.abc import Iterator

import numpy as np
import torch
from torch import Tensor

from gendrive.features.dataset import CachedSamples
from gendrive.models.generator import GenDrive, Generation
from gendrive.prefs import rules_reward
from gendrive.sim.rewards import RewardContext, reward_from_name
from gendrive.train.checkpoint import resolve_checkpoint
from gendrive.train.ddpo import SAMPLE_INDEX, RewardFn, rollout

CONTEXTS_PER_STEP = 8
#: (the contexts' batch with `SAMPLE_INDEX`, their generated scenes) of one small step
Step = tuple[dict[str, Tensor], Generation]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options that pick the samples and the rewards."""
    parser.add_argument("--data", required=True, help="a sample cache (the fine-tuning data)")
    parser.add_argument("--split", default="train")
    parser.add_argument("--generator", required=True, help="a run, checkpoint or pretrained:NAME")
    parser.add_argument("--rewards", required=True, help="comma-separated --reward names of gendrive train ddpo")
    parser.add_argument("--contexts", type=int, default=64)
    parser.add_argument("--samples", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)


def rewards_and_steps(args: argparse.Namespace) -> tuple[dict[str, RewardFn], Iterator[Step]]:
    """The named rewards, and the (batch, generated scenes) of each small step, generated lazily."""
    torch.set_num_threads(1)
    samples = CachedSamples(args.data, args.split)
    base = resolve_checkpoint(args.generator)
    model = GenDrive.from_pretrained(base).eval()
    rules_reward.register()
    context = RewardContext(samples, None, torch.device("cpu"), str(base))
    rewards = {name: reward_from_name(name, context) for name in args.rewards.split(",")}
    indices = np.random.default_rng(args.seed).permutation(len(samples))[: args.contexts].tolist()

    def steps() -> Iterator[Step]:
        generator = torch.Generator().manual_seed(args.seed)
        for start in range(0, len(indices), CONTEXTS_PER_STEP):
            chunk = indices[start : start + CONTEXTS_PER_STEP]
            batch = samples[chunk]
            batch[SAMPLE_INDEX] = torch.tensor(chunk)
            yield batch, rollout(model, batch, args.samples, generator).scenes
            print(f"{start + len(chunk)}/{len(indices)} contexts", flush=True)

    return rewards, steps()

"""How much of a DDPO reward's spread over a context's samples is the ego's doing, and how much the other agents'?

Usage:
    python benchmarks/reward_ego_share.py --data runs/cache10k --generator pretrained:sumo-small-v2-avg20k \
        --rewards rules,pdm,pretrained:sumo-small-evaluator-v2 --contexts 64 --samples 8 [--split train]

DDPO's ratio ρ_k is the ego's transition probability (issue 11, Eq. (6)), so an advantage only teaches the ego
what the ego did. A reward that scores the whole generated scene (`rules`, a learned evaluator) also varies with
what the other agents were generated to do. For a DDPO step's own samples (`step_samples.py`: `--contexts`
contexts of the split, `--samples` unguided scenes of each, as `reward_agreement.py` draws them), every reward
scores three versions of the S scenes:

* `joint`: the scenes as generated;
* `ego`: the S ego futures, each with the other agents of sample 0 (only the ego varies);
* `others`: the ego of sample 0, each with the other agents of its own sample (only the others vary).

Reported per reward: the mean over contexts of the variance over the S samples of each version, the ego's share
var(ego) / (var(ego) + var(others)), and how alike `joint` and `ego` rank a context's samples (mean Spearman).
A reward whose spread is mostly the others' gives the ego's ratio little to learn from.

Writes benchmarks/results/reward_ego_share.json with the machine facts.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

import step_samples
from gendrive.models.generator import Generation
from machine_facts import machine

OUT = Path(__file__).parent / "results" / "reward_ego_share.json"


def swap_agents(scenes: Generation, vary_ego: bool) -> Generation:
    """The S scenes with one part frozen to sample 0's: the others (`vary_ego`) or the ego (not `vary_ego`)."""
    states, actions, dense = scenes.states.clone(), scenes.actions.clone(), scenes.ego_dense.clone()
    if vary_ego:
        states[:, :, 1:], actions[:, :, 1:] = states[:, :1, 1:], actions[:, :1, 1:]
    else:
        states[:, :, :1], actions[:, :, :1] = states[:, :1, :1], actions[:, :1, :1]
        dense[:] = dense[:, :1]
    return dataclasses.replace(scenes, states=states, actions=actions, ego_dense=dense, chain=None, log_probs=None)


def spread(joint: np.ndarray, ego: np.ndarray, others: np.ndarray) -> dict:
    """Variances over each context's samples and the rank agreement of `joint` with `ego` (module docstring)."""
    var = {name: float(v.var(axis=1).mean()) for name, v in (("joint", joint), ("ego", ego), ("others", others))}
    rhos = [spearmanr(a, b).statistic for a, b in zip(joint, ego, strict=True) if np.ptp(a) > 0 and np.ptp(b) > 0]
    total = var["ego"] + var["others"]
    return {
        "variance": var,
        "ego_share": var["ego"] / total if total > 0 else None,
        "spearman_joint_ego": float(np.mean(rhos)) if rhos else None,
        "contexts_ranked": len(rhos),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    step_samples.add_arguments(parser)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    facts_before, started = machine(), time.perf_counter()

    rewards, steps = step_samples.rewards_and_steps(args)
    versions = ("joint", "ego", "others")
    scores: dict[str, dict[str, list[np.ndarray]]] = {n: {v: [] for v in versions} for n in rewards}
    for batch, scenes in steps:
        variants = {"joint": scenes, "ego": swap_agents(scenes, True), "others": swap_agents(scenes, False)}
        for name, reward in rewards.items():
            for version, variant in variants.items():
                scores[name][version].append(reward(batch, variant).double().numpy())

    report = {
        "command": "python benchmarks/reward_ego_share.py "
        + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if k != "out"),
        "rewards": {name: spread(*(np.concatenate(scores[name][v]) for v in versions)) for name in rewards},
        "seconds": time.perf_counter() - started,
        "machine_before": facts_before,
        "machine_after": machine(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1) + "\n")
    print(json.dumps(report["rewards"], indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

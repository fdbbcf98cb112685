"""Do the DDPO rewards rank a step's own samples alike? The learned evaluators against the `rules` and `pdm` rewards.

Usage:
    python benchmarks/reward_agreement.py --data runs/cache10k --generator runs/ema-ckpts/step-00020000 \
        --rewards rules,pdm,runs/reward-ema20k --contexts 64 --samples 8 [--split train] [--seed 0]

What `gendrive train ddpo` does at a step, without the update (`step_samples.py`: `--contexts` contexts of the
split, `--samples` unguided scenes of each), each scene scored by every reward (`gendrive.sim.rewards
.reward_from_name`, as `--reward` names them). For every
two rewards: the mean over contexts of Spearman's rank correlation between their scores of a context's samples
(contexts where either is constant left out), the share of sample pairs of a context both order the same way
(pairs either scores equal left out; and over the pairs a judge reward, `rules` or `pdm`, would decide: its score
difference above `--tie-margin`), and the Pearson correlation of the advantages DDPO would use (each reward
normalised over all samples, Alg. 1 line 5). A learned reward that gives DDPO the judge's gradient ranks the
samples as the judge does.

Writes benchmarks/results/reward_agreement.json with the machine facts.
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path

import numpy as np
import torch
from scipy.stats import spearmanr

import step_samples
from gendrive.train.ddpo import normalize_rewards
from machine_facts import machine

OUT = Path(__file__).parent / "results" / "reward_agreement.json"
JUDGE_REWARDS = ("rules", "pdm")  # scores in [0, 1] whose judges call differences up to the tie margin ties


def agreement(x: np.ndarray, y: np.ndarray, margin_x: float, margin_y: float) -> dict:
    """How alike two (C, S) reward arrays rank each context's samples (module docstring); the pair order is also
    counted over the pairs whose score differences exceed the margins (a judge's tie margin, 0 for learned ones)."""
    rhos, same, pairs, same_decided, decided = [], 0, 0, 0, 0
    for a, b in zip(x, y, strict=True):
        if np.ptp(a) > 0 and np.ptp(b) > 0:
            rhos.append(spearmanr(a, b).statistic)
        i, j = np.triu_indices(len(a), 1)
        da, db = a[i] - a[j], b[i] - b[j]
        agree = np.sign(da) == np.sign(db)
        kept = (da != 0) & (db != 0)
        same, pairs = same + int(agree[kept].sum()), pairs + int(kept.sum())
        kept &= (np.abs(da) > margin_x) & (np.abs(db) > margin_y)
        same_decided, decided = same_decided + int(agree[kept].sum()), decided + int(kept.sum())
    ax = normalize_rewards(torch.from_numpy(x)).numpy().ravel()
    ay = normalize_rewards(torch.from_numpy(y)).numpy().ravel()
    return {
        "spearman_mean": float(np.mean(rhos)) if rhos else None,
        "contexts": len(rhos),
        "pair_order_agreement": same / pairs if pairs else None,
        "sample_pairs": pairs,
        "decided_pair_order_agreement": same_decided / decided if decided else None,
        "decided_sample_pairs": decided,
        "advantage_pearson": float(np.corrcoef(ax, ay)[0, 1]) if ax.std() > 0 and ay.std() > 0 else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    step_samples.add_arguments(parser)
    parser.add_argument("--tie-margin", type=float, default=0.05, help="the judge rewards' (rules, pdm) tie margin")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    facts_before, started = machine(), time.perf_counter()

    rewards, steps = step_samples.rewards_and_steps(args)
    names = list(rewards)
    scores: dict[str, list[np.ndarray]] = {name: [] for name in names}
    for batch, scenes in steps:
        for name, reward in rewards.items():
            scores[name].append(reward(batch, scenes).double().numpy())
    table = {name: np.concatenate(parts) for name, parts in scores.items()}
    margin = {name: args.tie_margin if name in JUDGE_REWARDS else 0.0 for name in names}

    report = {
        "command": "python benchmarks/reward_agreement.py "
        + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if k != "out"),
        "rewards": {name: {"mean": float(v.mean()), "std": float(v.std())} for name, v in table.items()},
        "agreement": {
            f"{a} ~ {b}": agreement(table[a], table[b], margin[a], margin[b])
            for a, b in itertools.combinations(names, 2)
        },
        "seconds": time.perf_counter() - started,
        "machine_before": facts_before,
        "machine_after": machine(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1) + "\n")
    print(json.dumps(report["agreement"], indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

"""Generator checkpoints open loop on spread-out samples of their training cache's splits and of held-out towns.

Usage:
    gendrive data cache ~/.cache/gendrive/bench/sumo-300/scenarios --out runs/cache-sumo300 --config small \
        --stride 0.5 --val-fraction 0     # the benchmark's towns, which no training seed shares
    python benchmarks/validation_gap.py --data runs/cache10k --held-out runs/cache-sumo300 \
        --checkpoints pretrained:sumo-small-v5 runs/v5-deep/checkpoints/step-00016000 [--batches 24 --samples 4]

Reported per checkpoint and split (`train`, `val`: the training cache's; `held_out`: the `--held-out` cache's
samples, drawn the same way): Eq. (3) loss, ego ADE / FDE at 5 s, all agents' ADE / FDE, the ego's off-road rate.

Every checkpoint sees the same `--batches` x 16 samples of each split, drawn uniformly over the split (a seeded
shuffle, one sample per draw), with the same noise (`gendrive.train.base.evaluate`, `--samples` generated scenes
per sample). Train against validation tells a model that has run out of capacity (both alike and high) from one
that fits its training scenarios better than new ones (validation clearly above train). Before the training loop's
own validation drew its batches this way, it took the first batches of the split in order, i.e. the samples of a
handful of scenarios, whose figures this script replaces.

Writes benchmarks/results/validation_gap.json with the machine facts.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from gendrive.features.dataset import CachedSamples
from gendrive.models.generator import GenDrive
from gendrive.train.base import evaluate, validation_sampler
from gendrive.train.checkpoint import resolve_checkpoint
from machine_facts import machine

OUT = Path(__file__).parent / "results" / "validation_gap.json"
METRICS = ("loss", "ego_ade", "ego_fde", "ade", "fde", "ego_offroad")


def split_metrics(model: GenDrive, data: Path, split: str, batches: int, samples: int, seed: int) -> dict:
    """`evaluate` on `batches` batches of 16 drawn uniformly over `split` of cache `data` (the same for every
    model)."""
    dataset = CachedSamples(data, split)
    sampler = validation_sampler(len(dataset), 16, seed)  # the training loop's validation draw
    loader = DataLoader(dataset, sampler=sampler, batch_size=None)
    metrics = evaluate(model, loader, torch.device("cpu"), samples, batches, seed=seed)
    return {name: float(metrics[name]) for name in METRICS}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, required=True, help="a sample cache (gendrive data cache)")
    parser.add_argument("--held-out", type=Path, help="a cache of scenarios from towns the training never saw")
    parser.add_argument("--checkpoints", nargs="+", required=True, help="runs, checkpoints or pretrained:NAME")
    parser.add_argument("--batches", type=int, default=24)
    parser.add_argument("--samples", type=int, default=4)
    parser.add_argument("--seed", type=int, default=5)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    torch.set_num_threads(1)
    facts_before, started = machine(), time.perf_counter()
    rows = {}
    for spec in args.checkpoints:
        model = GenDrive.from_pretrained(resolve_checkpoint(spec)).eval()
        rows[spec] = {
            s: split_metrics(model, args.data, s, args.batches, args.samples, args.seed) for s in ("train", "val")
        }
        if args.held_out is not None:
            rows[spec]["held_out"] = split_metrics(model, args.held_out, "train", args.batches, args.samples, args.seed)
        print(spec, json.dumps(rows[spec]), flush=True)
    report = {
        "command": "python benchmarks/validation_gap.py --data {} --held-out {} --checkpoints {} --batches {} "
        "--samples {}".format(args.data, args.held_out, " ".join(args.checkpoints), args.batches, args.samples),
        "samples_per_split": args.batches * 16,
        "checkpoints": rows,
        "seconds": time.perf_counter() - started,
        "machine_before": facts_before,
        "machine_after": machine(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

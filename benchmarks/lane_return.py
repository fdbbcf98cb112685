"""Does a generator steer back to its lane? An open-loop probe on validation samples.

Usage:
    python benchmarks/lane_return.py --checkpoint pretrained:sumo-small-v1 --cache runs/cache10k \
        [--checkpoint runs/other ...] [--samples 256] [--offset 1.0]

For each checkpoint, on the same `--samples` validation samples (seeded), the ego is moved `--offset` metres to
the left, then to the right, of where it was logged (the rest of the scene moved the other way in the ego frame;
the ego's own history kept, as if it had been driving beside its lane) and 4 scenes are generated per sample.
`return_share` is how much of the offset the mean generated ego has taken back at 5 s (and at 3 s), relative to
the unmoved plan's end point: 1 means the plan ends where the unmoved plan ends (back on the lane), 0 that it
stays parallel, at the offset. Only moving egos (> 2 m/s) with a fully logged 5 s future count. Also reported:
ego FDE at 5 s of the unmoved plans against the log.

Writes benchmarks/results/lane_return.json (one entry per checkpoint) with the machine facts.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from checkpoint_probe import validation_batch, write_runs
from gendrive.features.spec import AgentFeature, FutureFeature, MapFeature
from gendrive.models.generator import GenDrive
from gendrive.train.checkpoint import resolve_checkpoint
from machine_facts import machine

OUT = Path(__file__).parent / "results" / "lane_return.json"


def moved(batch: dict[str, torch.Tensor], dy: float) -> dict[str, torch.Tensor]:
    """The batch with the ego `dy` metres to the left of its logged pose (the scene moved by -dy)."""
    out = {k: v.clone() for k, v in batch.items()}
    out["agents"][:, 1:, :, AgentFeature.Y] -= dy
    out["map_points"][..., MapFeature.Y] -= dy
    out["route_points"][..., MapFeature.Y] -= dy
    out["future"][:, 1:, :, FutureFeature.Y] -= dy
    return out


def probe(checkpoint: str, batch: dict[str, torch.Tensor], offset: float, seed: int) -> dict:
    model = GenDrive.from_pretrained(resolve_checkpoint(checkpoint)).eval()
    speed = torch.hypot(batch["agents"][:, 0, -1, AgentFeature.VX], batch["agents"][:, 0, -1, AgentFeature.VY])
    keep = (speed > 2.0) & batch["future_valid"][:, 0].all(-1)
    ends = {}
    for dy in (0.0, offset, -offset):
        generation = model.generate(moved(batch, dy), num_samples=4, generator=torch.Generator().manual_seed(seed))
        ends[dy] = generation.states[:, :, 0].mean(1)[keep]  # (B', T_f, 4) mean over the 4 scenes
    logged = batch["future"][keep, 0]
    result = {"checkpoint": checkpoint, "samples": int(keep.sum())}
    for label, step in (("3s", 5), ("5s", 9)):
        y0 = ends[0.0][:, step, FutureFeature.Y]
        # moved left by +offset, the lane is at -offset: taking back the whole offset moves y by -offset
        left = float(((y0 - ends[offset][:, step, FutureFeature.Y]) / offset).mean())
        right = float(((ends[-offset][:, step, FutureFeature.Y] - y0) / offset).mean())
        result[f"return_share_{label}"] = {"left": left, "right": right, "mean": (left + right) / 2}
    fde = torch.hypot(*(ends[0.0][:, 9, :2] - logged[:, 9, :2]).unbind(-1))
    result["ego_fde_5s_m"] = float(fde.mean())
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", action="append", required=True)
    parser.add_argument("--cache", default="runs/cache10k")
    parser.add_argument("--samples", type=int, default=256)
    parser.add_argument("--offset", type=float, default=1.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    batch = validation_batch(args.cache, args.samples, args.seed)
    facts = machine()
    results = [probe(c, batch, args.offset, args.seed) for c in args.checkpoint]
    for r in results:
        print(json.dumps(r))
    settings = {"cache": args.cache, "samples": args.samples, "offset_m": args.offset, "seed": args.seed}
    write_runs(OUT, settings, facts, results)


if __name__ == "__main__":
    main()

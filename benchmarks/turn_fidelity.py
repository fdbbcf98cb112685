"""Do generated ego plans follow curves? An open-loop probe of heading and lateral error by speed.

Usage:
    python benchmarks/turn_fidelity.py --checkpoint pretrained:sumo-small-v2 [--checkpoint runs/other ...] \
        [--cache runs/cache10k] [--samples 768] [--seed 0]

On the same `--samples` validation samples of a cache (seeded), 2 scenes are generated per sample and checkpoint.
The ego's generated states are compared with its logged future in the logged pose's frame at every step:
longitudinal and lateral error, heading error, and the heading change over the horizon (the turn) of the plan
against the log's. Only egos with a fully logged 5 s future count. Bins: the ego's current speed (0-2, 2-8, 8-14,
>= 14 m/s) and, for the fast ones, straight logs (turn < 0.05 rad over 5 s) against curving ones. A
`turn_ratio` below 1 means the plans turn less than the log (under-turn).

Writes benchmarks/results/turn_fidelity.json (one entry per checkpoint) with the machine facts.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import torch

from checkpoint_probe import validation_batch, write_runs
from gendrive.features.spec import AgentFeature, FutureFeature
from gendrive.models.frames import to_local, wrap_angle
from gendrive.models.generator import GenDrive
from gendrive.train.checkpoint import resolve_checkpoint
from machine_facts import machine

OUT = Path(__file__).parent / "results" / "turn_fidelity.json"
SPEED_BINS = ((0.0, 2.0), (2.0, 8.0), (8.0, 14.0), (14.0, math.inf))
STRAIGHT_RAD = 0.05


def turn(states: torch.Tensor) -> torch.Tensor:
    """Heading change from the first to the last step of (..., T, 4) states [rad]."""
    return wrap_angle(states[..., -1, FutureFeature.HEADING] - states[..., 0, FutureFeature.HEADING])


def errors(generated: torch.Tensor, logged: torch.Tensor) -> dict[str, torch.Tensor]:
    """Per sample and scene, at every step: longitudinal, lateral and heading error in the logged pose's frame.

    Args:
        generated: (B, S, T, 4) ego states, ego frame.
        logged: (B, T, 4) the logged ego future.
    """
    heading = logged[:, None, :, FutureFeature.HEADING]
    local = to_local(generated[..., :2], logged[:, None, :, :2], heading)
    plan_turn = turn(generated)
    return {
        "lon": local[..., 0],
        "lat": local[..., 1],
        "heading": wrap_angle(generated[..., FutureFeature.HEADING] - heading),
        "turn": plan_turn,
        "log_turn": turn(logged)[:, None].expand_as(plan_turn),
    }


def summarise(e: dict[str, torch.Tensor], rows: torch.Tensor) -> dict[str, float]:
    """Means over the selected samples (and their scenes) at 1 s and 5 s (steps 1 and 9 of 0.5 s)."""
    pick = {k: v[rows] for k, v in e.items()}
    out = {"samples": int(rows.sum())}
    for label, step in (("1s", 1), ("5s", 9)):
        out[f"abs_lon_{label}_m"] = float(pick["lon"][..., step].abs().mean())
        out[f"abs_lat_{label}_m"] = float(pick["lat"][..., step].abs().mean())
        out[f"abs_heading_{label}_rad"] = float(pick["heading"][..., step].abs().mean())
    out["lat_over_1m_5s"] = float((pick["lat"][..., 9].abs() > 1.0).float().mean())
    plan_turn, log_turn = float(pick["turn"].abs().mean()), float(pick["log_turn"].abs().mean())
    out |= {"plan_turn_rad": plan_turn, "log_turn_rad": log_turn, "turn_ratio": plan_turn / max(log_turn, 1e-9)}
    return out


def probe(checkpoint: str, batch: dict[str, torch.Tensor], seed: int) -> dict:
    model = GenDrive.from_pretrained(resolve_checkpoint(checkpoint)).eval()
    generation = model.generate(batch, num_samples=2, generator=torch.Generator().manual_seed(seed))
    logged = batch["future"][:, 0]
    e = errors(generation.states[:, :, 0], logged)
    speed = torch.hypot(batch["agents"][:, 0, -1, AgentFeature.VX], batch["agents"][:, 0, -1, AgentFeature.VY])
    full = batch["future_valid"][:, 0].all(-1)
    log_turn = turn(logged).abs()
    result = {"checkpoint": checkpoint, "all": summarise(e, full)}
    for lo, hi in SPEED_BINS:
        result[f"speed_{lo:g}_{hi:g}"] = summarise(e, full & (speed >= lo) & (speed < hi))
    fast = full & (speed >= SPEED_BINS[-1][0])
    result["fast_straight"] = summarise(e, fast & (log_turn < STRAIGHT_RAD))
    result["fast_curving"] = summarise(e, fast & (log_turn >= STRAIGHT_RAD))
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", action="append", required=True)
    parser.add_argument("--cache", default="runs/cache10k")
    parser.add_argument("--samples", type=int, default=768)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    batch = validation_batch(args.cache, args.samples, args.seed)
    facts = machine()
    results = []
    for checkpoint in args.checkpoint:
        results.append(probe(checkpoint, batch, args.seed))
        fast = results[-1]["fast_curving"]
        print(
            f"{checkpoint}: fast curving n={fast['samples']} turn {fast['plan_turn_rad']:.3f} / log "
            f"{fast['log_turn_rad']:.3f} rad, |lat| 5 s {fast['abs_lat_5s_m']:.2f} m; all |lat| 5 s "
            f"{results[-1]['all']['abs_lat_5s_m']:.2f} m"
        )
    settings = {"cache": args.cache, "samples": args.samples, "seed": args.seed, "scenes_per_sample": 2}
    write_runs(OUT, settings, facts, results)


if __name__ == "__main__":
    main()

"""Open-loop checks of a trained Gen-Drive model on a sample cache (and optionally held-out scenarios).

What issue 6 asked to verify before tuning, measured on real samples instead of test scenes:

* the sample frame: the ego at the origin with heading 0, the route's pieces near the ego;
* the dynamics round trip f(f^-1(x)) against the logged futures, and the normalised target actions' spread;
* the diffusion: denoising the noised truth at k (1, 3, 5, 10) against the full reverse chain (k = K ... 1);
* the ego plan (ADE / FDE at 5 s, S samples) against constant velocity, on the validation split and, with
  `--scenarios`, on samples every 2 s of held-out scenarios (other towns).

Writes `benchmarks/results/model_checks.json`.

    python benchmarks/model_checks.py --cache runs/demo/cache --checkpoint runs/demo/train \\
        --scenarios runs/demo/data/eval
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

import numpy as np
import torch

from gendrive.data import read_scenarios
from gendrive.features.dataset import CachedSamples
from gendrive.features.sample import SampleBuilder
from gendrive.features.spec import AgentFeature
from gendrive.models.generator import GenDrive
from gendrive.train.checkpoint import resolve_checkpoint

RESULT = Path(__file__).resolve().parent / "results" / "model_checks.json"


def ego_errors(plan: torch.Tensor, batch: dict[str, torch.Tensor]) -> dict[str, float]:
    """ADE and FDE [m] of ego plans (B, S, T_f, >=2) against the logged ego future; constant velocity's FDE."""
    future, valid = batch["future"][:, 0], batch["future_valid"][:, 0]
    err = torch.linalg.vector_norm(plan[..., :2] - future[:, None, :, :2], dim=-1)  # (B, S, T_f)
    ade = (err * valid[:, None]).sum(-1) / valid.sum(-1).clamp(min=1)[:, None]
    last = valid[:, -1]
    speed = torch.linalg.vector_norm(batch["agents"][:, 0, -1, [AgentFeature.VX, AgentFeature.VY]], dim=-1)
    horizon = torch.arange(1, future.shape[1] + 1) * 0.5
    cv = torch.stack([speed[:, None] * horizon, torch.zeros_like(speed[:, None] * horizon)], dim=-1)
    cv_err = torch.linalg.vector_norm(cv - future[..., :2], dim=-1)
    return {
        "ego_ade_m": float(ade[valid.any(-1)].mean()),
        "ego_fde_m": float(err[last][:, :, -1].mean()),
        "constant_velocity_fde_m": float(cv_err[last][:, -1].mean()),
        "samples": len(future),
    }


@torch.no_grad()
def checks(model: GenDrive, batch: dict[str, torch.Tensor], samples: int, seed: int) -> dict:
    gen = torch.Generator().manual_seed(seed)
    t = model.targets(batch)
    mask = t.mask
    raw = model.scaler.unnormalize(t.actions)
    roll = model.dynamics.rollout(t.current_state, raw)
    gap = torch.linalg.vector_norm(roll[..., :2] - t.future[..., :2], dim=-1)
    ego = batch["agents"][:, 0, -1]
    route_xy, route_ok = batch["route_points"][..., :2], batch["route_valid"]
    route_gap = torch.where(route_ok, torch.linalg.vector_norm(route_xy, dim=-1), torch.inf).flatten(1).amin(1)
    out = {
        "ego_pose_max_abs": [
            float(v) for v in ego[:, [AgentFeature.X, AgentFeature.Y, AgentFeature.HEADING]].abs().amax(0)
        ],
        "ego_to_route_m_median": float(route_gap[torch.isfinite(route_gap)].median()),
        "round_trip_m": {
            "ego_mean": float(gap[:, 0][mask[:, 0]].mean()),
            "all_mean": float(gap[mask].mean()),
            "all_p99": float(gap[mask].quantile(0.99)),
        },
        "normalised_action_std": [float(v) for v in t.actions[mask].std(0)],
        "action_std": [float(v) for v in raw[mask].std(0)],
    }
    denoised = {}
    for k in (1, 3, 5, model.config.diffusion_steps):
        noise = torch.randn(t.actions.shape, generator=gen)
        pred = model(batch, torch.full((len(mask),), k), noise).pred_states
        denoised[f"k={k}"] = ego_errors(pred[:, None, 0], batch)
    out["denoised_from_truth"] = denoised
    scenes = model.generate(batch, num_samples=samples, generator=gen)
    out["sampled_chain"] = ego_errors(scenes.ego_plan, batch)
    return out


def held_out_batch(path: str, model: GenDrive, every_s: float) -> dict[str, torch.Tensor]:
    rows = []
    for scenario in read_scenarios(path):
        builder = SampleBuilder(scenario, model.config.features)
        rows += [builder.build(int(step)) for step in builder.valid_steps(every_s)]
    return {k: torch.from_numpy(np.stack([r[k] for r in rows])) for k in rows[0]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cache", required=True)
    parser.add_argument("--checkpoint", required=True, help="a run directory or a checkpoint")
    parser.add_argument("--scenarios", help="held-out scenarios (a dataset folder)")
    parser.add_argument("--max-samples", type=int, default=400)
    parser.add_argument("--samples", type=int, default=4, help="S for the sampled chain")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    checkpoint = resolve_checkpoint(args.checkpoint)
    model = GenDrive.from_pretrained(checkpoint).eval()
    val = CachedSamples(args.cache, "val")
    index = np.linspace(0, len(val) - 1, min(args.max_samples, len(val))).astype(int)
    result = {
        "checkpoint": str(checkpoint),
        "cache": args.cache,
        "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count(), "torch": torch.__version__},
        "validation": checks(model, val[np.unique(index)], args.samples, args.seed),
    }
    if args.scenarios:
        batch = held_out_batch(args.scenarios, model, 2.0)
        keep = torch.from_numpy(np.linspace(0, len(batch["agents"]) - 1, args.max_samples).astype(int)).unique()
        result["held_out"] = checks(model, {k: v[keep] for k, v in batch.items()}, args.samples, args.seed)
    RESULT.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

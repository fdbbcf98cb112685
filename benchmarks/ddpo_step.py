"""Time of one DDPO fine-tuning step (Algorithm 1) at the small and the paper's sizes, and of the paper's schedule.

One step = the rollout of m scenes (C = m / S contexts encoded once, S scenes each, every reverse transition kept;
`gendrive.train.ddpo.rollout`), the reward, the reward normalisation, the scene encodings of the update and I
policy updates of Eq. (5) over all K steps (`policy_update`), exactly as `gendrive train ddpo` runs them, on random
but valid contexts already in memory (`gendrive.testing.random_batch`): data loading, logging and checkpoints
are not measured. The reward is a stand-in (the ego's final lateral position: no cost); the PDM reward's own cost
is measured apart, per context, on a cache of the example scenes (`gendrive.testing.example_scenarios`: a highway
and a signalised four-way intersection), the PDM score of S plans of each context. The paper's schedule is
T = 1000 steps of m = 32 scenes and I = 5 updates; its extrapolated time is 1000 x the median step (reward
excluded) plus 1000 x C x the PDM reward per context. Writes `benchmarks/results/ddpo_step.json`.

    python benchmarks/ddpo_step.py                            # small: 3 steps, paper: 1 step, m = 32, I = 5
    python benchmarks/ddpo_step.py --paper-steps 2 --micro-batch 4
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from gendrive.data.shards import write_shard
from gendrive.features.cache import CacheOptions, build_cache
from gendrive.features.dataset import CachedSamples
from gendrive.features.spec import FutureFeature
from gendrive.models import GenDrive, ModelConfig
from gendrive.sim.rewards import RewardContext, reward_from_name
from gendrive.testing import example_scenarios, random_batch
from gendrive.train.base import ProcessInfo, step_generator
from gendrive.train.ddpo import SAMPLE_INDEX, encode_contexts, normalize_rewards, policy_update, rollout
from gendrive.train.ddpo_args import DDPOArgs

RESULTS = Path(__file__).resolve().parent / "results"


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def step_times(config: ModelConfig, args: DDPOArgs, steps: int, warmup: int, device: torch.device) -> dict:
    """Median phase times of `steps` DDPO steps (after `warmup` untimed ones) of a fresh generator."""
    torch.manual_seed(0)
    model = GenDrive(config).to(device).eval()
    for name, parameter in model.named_parameters():
        parameter.requires_grad_(name.startswith("denoiser."))
    optimizer = torch.optim.AdamW(model.denoiser.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    process = ProcessInfo(1, 0, 0, device)
    C, S = args.contexts_per_step, args.samples_per_context
    phases: dict[str, list[float]] = {"rollout_s": [], "update_s": [], "step_s": []}
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    for i in range(warmup + steps):
        batch = {k: v.to(device) for k, v in random_batch(config.features, C, seed=C * i).items()}
        sync(device)
        start = time.perf_counter()
        roll = rollout(model, batch, S, step_generator(0, 0, i))
        advantages = normalize_rewards(roll.scenes.ego_plan[..., -1, FutureFeature.Y].float())
        sync(device)
        sampled = time.perf_counter()
        chunks = encode_contexts(model, batch, args.micro_batch)
        for _ in range(args.inner_iterations):
            policy_update(model, optimizer, chunks, roll, advantages, args, process)
        sync(device)
        done = time.perf_counter()
        if i >= warmup:
            phases["rollout_s"].append(sampled - start)
            phases["update_s"].append(done - sampled)
            phases["step_s"].append(done - start)
    out = {
        "contexts": C,
        "samples_per_context": S,
        "scenes_per_step": C * S,
        "inner_iterations": args.inner_iterations,
        "micro_batch": args.micro_batch,
        "steps_timed": steps,
        "parameters": model.num_parameters(),
        "trainable_parameters": sum(p.numel() for p in model.denoiser.parameters()),
        **{f"median_{name}": statistics.median(values) for name, values in phases.items()},
        "all_step_s": phases["step_s"],
    }
    out["scenes_per_s"] = C * S / out["median_step_s"]
    if device.type == "cuda":
        out["peak_memory_gib"] = torch.cuda.max_memory_allocated(device) / 2**30
    return out


def pdm_reward_time(config: ModelConfig, samples_per_context: int, repeats: int) -> dict:
    """Seconds of the PDM reward per context (S plans), on a cache of the example scenes (map index included)."""
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        data.mkdir()
        write_shard(data / "shard-00000.arrow", example_scenarios())
        options = CacheOptions(config=config.features, config_name="custom", stride=2.0, val_fraction=0.0)
        build_cache(data, Path(tmp) / "cache", options)
        samples = CachedSamples(Path(tmp) / "cache")
        torch.manual_seed(0)
        model = GenDrive(config).eval()
        rows = list(range(len(samples)))
        batch = samples[rows]
        batch[SAMPLE_INDEX] = torch.tensor(rows)
        scenes = model.generate(batch, samples_per_context, generator=torch.Generator().manual_seed(0))
        times, first = [], None
        for r in range(repeats + 1):
            reward = reward_from_name("pdm", RewardContext(samples))  # a fresh map index cache each time
            start = time.perf_counter()
            scores = reward(batch, scenes)
            elapsed = (time.perf_counter() - start) / len(rows)
            if r == 0:
                first = elapsed
            else:
                times.append(elapsed)
        return {
            "contexts": len(rows),
            "scenarios": len({samples.sample_info(i)["scenario_id"] for i in rows}),
            "samples_per_context": samples_per_context,
            "median_s_per_context": statistics.median(times),
            "first_run_s_per_context": first,
            "mean_score": float(np.mean(scores.numpy())),
        }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto")
    parser.add_argument("--scenes", type=int, default=32, help="m")
    parser.add_argument("--samples-per-context", type=int, default=4)
    parser.add_argument("--inner", type=int, default=5, help="I")
    parser.add_argument("--micro-batch", type=int, default=0, help="contexts per backward pass (0: all)")
    parser.add_argument("--small-steps", type=int, default=3)
    parser.add_argument("--paper-steps", type=int, default=1)
    parser.add_argument("--pdm-repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    parser.add_argument("--out", type=Path, default=RESULTS / "ddpo_step.json")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    use_cuda = args.device == "cuda" or (args.device == "auto" and torch.cuda.is_available())
    device = torch.device("cuda" if use_cuda else "cpu")
    ddpo = DDPOArgs(
        scenes_per_step=args.scenes,
        samples_per_context=args.samples_per_context,
        inner_iterations=args.inner,
        micro_batch=args.micro_batch,
    )
    load_before = os.getloadavg()
    small = step_times(ModelConfig.small(), ddpo, args.small_steps, 1, device)
    paper = step_times(ModelConfig.paper(), ddpo, args.paper_steps, 0, device)
    pdm = pdm_reward_time(ModelConfig.small(), args.samples_per_context, args.pdm_repeats)
    schedule_steps = 1000
    reward_s = schedule_steps * ddpo.contexts_per_step * pdm["median_s_per_context"]
    report = {
        "machine": {
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "torch_threads": torch.get_num_threads(),
            "torch": torch.__version__,
            "device": torch.cuda.get_device_name(device) if use_cuda else "cpu",
            "load_average_before": load_before,
            "load_average_after": os.getloadavg(),
            "peak_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
        },
        "small": small,
        "paper": paper,
        "pdm_reward": pdm,
        "paper_schedule": {
            "steps": schedule_steps,
            "scenes_per_step": ddpo.scenes_per_step,
            "inner_iterations": ddpo.inner_iterations,
            "small_model_hours": schedule_steps * small["median_step_s"] / 3600,
            "paper_model_hours": schedule_steps * paper["median_step_s"] / 3600,
            "pdm_reward_hours": reward_s / 3600,
        },
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()

"""Time of one DDPO fine-tuning step (Algorithm 1) at the small and the paper's sizes, and of the paper's schedule.

One step = the rollout of m scenes (C = m / S contexts encoded once, S scenes each, every reverse transition kept;
`gendrive.train.ddpo.rollout`), the reward, the reward normalisation, the scene encodings of the update and I
policy updates of Eq. (5) over all K steps (`policy_update`), exactly as `gendrive train ddpo` runs them, on random
but valid contexts already in memory (`gendrive.testing.random_batch`): data loading, logging and checkpoints
are not measured. The reward is a stand-in (the ego's final lateral position: no cost); the costs of the `pdm` and
`rules` rewards are measured apart, per context, on a cache of the example scenes (`gendrive.testing
.example_scenarios`: a highway and a signalised four-way intersection), the score of S scenes of each context.

On this 2-core CPU a paper-size step at m = 32 takes minutes, so the paper size is timed at a reduced m
(`--paper-scenes`, 8 by default) and its m = 32 step extrapolated linearly in m (the work is a batch of m scenes;
the small model, timed at both m, shows how close to linear the step is: `small_scaling`, its m = 32 step over its
reduced-m step, against the linear m / m_reduced). The paper's schedule is T = 1000 steps of m = 32 scenes and
I = 5 updates; its time is 1000 x the (extrapolated) step plus 1000 x C x a reward's time per context. The JSON
carries the machine facts (`machine_facts.machine`: lscpu model, cores, load average, versions) and the load
before and after. Writes `benchmarks/results/ddpo_step.json` (`--device cuda`: `ddpo_step_cuda.json`).

    python benchmarks/ddpo_step.py                      # small: 3 steps at m = 32 and 8, paper: 1 step at m = 8
    python benchmarks/ddpo_step.py --paper-scenes 32 --paper-steps 2 --micro-batch 4
    python benchmarks/ddpo_step.py --device cuda --paper-scenes 32 --paper-steps 3
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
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
from gendrive.prefs import rules_reward
from gendrive.sim.rewards import RewardContext, reward_from_name
from gendrive.testing import example_scenarios, random_batch
from gendrive.train.base import ProcessInfo, step_generator
from gendrive.train.ddpo import SAMPLE_INDEX, encode_contexts, normalize_rewards, policy_update, rollout
from gendrive.train.ddpo_args import DDPOArgs
from machine_facts import machine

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


def reward_times(config: ModelConfig, names: tuple[str, ...], samples_per_context: int, repeats: int) -> dict:
    """Seconds of each reward per context (S scenes), on a cache of the example scenes (map indices included)."""
    rules_reward.register()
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
        out = {}
        for name in names:
            times, first = [], None
            for r in range(repeats + 1):
                reward = reward_from_name(name, RewardContext(samples))  # a fresh map index cache each time
                start = time.perf_counter()
                scores = reward(batch, scenes)
                elapsed = (time.perf_counter() - start) / len(rows)
                if r == 0:
                    first = elapsed
                else:
                    times.append(elapsed)
            out[name] = {
                "contexts": len(rows),
                "scenarios": len({samples.sample_info(i)["scenario_id"] for i in rows}),
                "samples_per_context": samples_per_context,
                "median_s_per_context": statistics.median(times),
                "first_run_s_per_context": first,
                "mean_score": float(np.mean(scores.numpy())),
            }
        return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto")
    parser.add_argument("--scenes", type=int, default=32, help="m")
    parser.add_argument("--paper-scenes", type=int, default=8, help="m of the paper-size steps (extrapolated to m)")
    parser.add_argument("--samples-per-context", type=int, default=4)
    parser.add_argument("--inner", type=int, default=5, help="I")
    parser.add_argument("--micro-batch", type=int, default=0, help="contexts per backward pass (0: all)")
    parser.add_argument("--small-steps", type=int, default=3)
    parser.add_argument("--paper-steps", type=int, default=1)
    parser.add_argument("--reward-repeats", type=int, default=2)
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    parser.add_argument("--out", type=Path, default=None, help="[default: results/ddpo_step.json, _cuda on a GPU]")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    use_cuda = args.device == "cuda" or (args.device == "auto" and torch.cuda.is_available())
    device = torch.device("cuda" if use_cuda else "cpu")
    out = args.out or RESULTS / ("ddpo_step_cuda.json" if use_cuda else "ddpo_step.json")
    ddpo = DDPOArgs(
        scenes_per_step=args.scenes,
        samples_per_context=args.samples_per_context,
        inner_iterations=args.inner,
        micro_batch=args.micro_batch,
    )
    reduced = dataclasses.replace(ddpo, scenes_per_step=args.paper_scenes)
    factor = ddpo.scenes_per_step / reduced.scenes_per_step
    load_before = os.getloadavg()
    start = time.perf_counter()
    small = step_times(ModelConfig.small(), ddpo, args.small_steps, 1, device)
    small_reduced = step_times(ModelConfig.small(), reduced, args.small_steps, 1, device)
    paper = step_times(ModelConfig.paper(), reduced, args.paper_steps, 0, device)
    paper_step_s = paper["median_step_s"] * factor
    rewards = reward_times(ModelConfig.small(), ("pdm", "rules"), args.samples_per_context, args.reward_repeats)
    schedule_steps = 1000
    report = {
        "machine": {
            **machine(),
            "torch_threads": torch.get_num_threads(),
            "device": torch.cuda.get_device_name(device) if use_cuda else "cpu",
            "load_average_before": list(load_before),
            "load_average_after": list(os.getloadavg()),
            "peak_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
            "benchmark_wall_s": time.perf_counter() - start,
        },
        "small": small,
        "small_reduced": small_reduced,
        "small_scaling": {
            "step_ratio": small["median_step_s"] / small_reduced["median_step_s"],
            "linear_ratio": factor,
        },
        "paper": paper,
        "paper_extrapolated": {
            "scenes_per_step": ddpo.scenes_per_step,
            "step_s": paper_step_s,
            "scenes_per_s": ddpo.scenes_per_step / paper_step_s,
            "rule": f"measured at m = {reduced.scenes_per_step}, times {factor:g} (linear in m)",
        },
        "rewards": rewards,
        "paper_schedule": {
            "steps": schedule_steps,
            "scenes_per_step": ddpo.scenes_per_step,
            "inner_iterations": ddpo.inner_iterations,
            "small_model_hours": schedule_steps * small["median_step_s"] / 3600,
            "paper_model_hours": schedule_steps * paper_step_s / 3600,
            **{
                f"{name}_reward_hours": schedule_steps * ddpo.contexts_per_step * r["median_s_per_context"] / 3600
                for name, r in rewards.items()
            },
        },
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()

"""Latency of the scene evaluator R (§III-B): S generated scenes of one context scored in one batched forward.

For the `paper` and `small` presets (`EvaluatorConfig`), on a full sample of that size (every agent and polyline
valid, `gendrive.testing.random_sample`) and S scenes (perturbed copies of its logged future), measures the wall
time and the process CPU time of `SceneEvaluator.forward` under `torch.inference_mode` (bf16 autocast on CUDA),
best of `--repeats` and median, the FLOPs of one forward (`FlopCounterMode`: matmuls and attention), and, for
reference on the same machine at the same time, the generator's 16-sample plan (`GenDrive.generate`) of that
preset. Machine facts and the load average before and after go with the figures: on a shared machine the best
run is the better estimate of the uncontended latency. With `--future-relations` each preset is also measured
with `EvaluatorConfig.future_relations` on (keys `PRESET+future_relations`), in the same run. Writes
`benchmarks/results/evaluator_latency.json`.

    python benchmarks/evaluator_latency.py                  # CPU, and CUDA when available
    python benchmarks/evaluator_latency.py --device cpu --repeats 9 --samples 16
    python benchmarks/evaluator_latency.py --device cpu --presets small --future-relations --threads 1 \
        --out benchmarks/results/evaluator_latency_future_relations.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import time
from pathlib import Path

import torch
from torch.utils.flop_counter import FlopCounterMode

from gendrive.models import GenDrive, ModelConfig
from gendrive.models.config import EvaluatorConfig
from gendrive.models.evaluator import SceneEvaluator
from gendrive.models.generator import autocast_for
from gendrive.testing import random_batch

RESULTS = Path(__file__).resolve().parent / "results"


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def timed(fn, device: torch.device, repeats: int, warmup: int = 1) -> dict[str, float]:
    """Best and median wall and CPU time of `fn` [ms]."""
    for _ in range(warmup):
        fn()
    sync(device)
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        sync(device)
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return {
        "wall_ms_min": 1e3 * min(wall),
        "wall_ms_median": 1e3 * statistics.median(wall),
        "cpu_ms_min": 1e3 * min(cpu),
        "cpu_ms_median": 1e3 * statistics.median(cpu),
    }


def flops_of(fn) -> int:
    counter = FlopCounterMode(display=False)
    with counter:
        fn()
    return counter.get_total_flops()


def bench_preset(
    name: str, device: torch.device, repeats: int, samples: list[int], future_relations: bool = False
) -> dict:
    torch.manual_seed(0)
    config = dataclasses.replace(EvaluatorConfig.preset(name), future_relations=future_relations)
    evaluator = SceneEvaluator(config).to(device).eval()
    f = evaluator.config.features
    batch = random_batch(f, 1, seed=0, num_agents=f.num_agents, num_polylines=f.num_map_polylines)
    batch = {k: v.to(device) for k, v in batch.items()}
    gen = torch.Generator().manual_seed(0)
    result: dict = {"parameters": evaluator.num_parameters(), "config": evaluator.config.to_dict()}
    for S in samples:
        noise = torch.randn(1, S, *batch["future"].shape[1:], generator=gen).to(device)
        scenes = batch["future"][:, None] + noise

        def score(scenes=scenes):
            with torch.inference_mode(), autocast_for(device):
                return evaluator(batch, scenes).score

        result[f"score_S{S}"] = {**timed(score, device, repeats), "flops": flops_of(score)}
    generator = GenDrive(ModelConfig.preset(name)).to(device).eval()

    def plan():
        return generator.generate(batch, num_samples=16, generator=torch.Generator(device=device).manual_seed(0))

    result["generator_plan_S16"] = timed(plan, device, max(3, repeats // 2))
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--samples", type=int, nargs="+", default=[1, 16])
    parser.add_argument("--presets", nargs="+", default=["paper", "small"], choices=["paper", "small"])
    parser.add_argument("--future-relations", action="store_true", help="also measure each preset with them")
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    parser.add_argument("--out", type=Path, default=RESULTS / "evaluator_latency.json")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    devices = ["cpu", "cuda"] if args.device == "auto" else [args.device]
    devices = [d for d in devices if d == "cpu" or torch.cuda.is_available()]
    machine = {
        "platform": platform.platform(),
        "processor": platform.processor() or "unknown",
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        "load_average_before": os.getloadavg(),
    }
    variants = [(p, False) for p in args.presets] + [(p, True) for p in args.presets if args.future_relations]
    results = {
        d: {
            p + ("+future_relations" if fr else ""): bench_preset(p, torch.device(d), args.repeats, args.samples, fr)
            for p, fr in variants
        }
        for d in devices
    }
    machine["load_average_after"] = os.getloadavg()
    report = {"machine": machine, "repeats": args.repeats, "results": results}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    for d, per_preset in results.items():
        for p, r in per_preset.items():
            line = ", ".join(
                f"S={S}: {r[f'score_S{S}']['wall_ms_min']:.0f} ms best ({r[f'score_S{S}']['cpu_ms_min']:.0f} ms CPU)"
                for S in args.samples
            )
            print(f"{d} {p}: {line}; generator plan S=16 {r['generator_plan_S16']['wall_ms_min']:.0f} ms best")
    print(f"load average before {machine['load_average_before']}, after {machine['load_average_after']}")


if __name__ == "__main__":
    main()

"""Planning latency of the Gen-Drive generator at paper size: one plan = encode once + K denoising steps for S scenes.

Measures, on CPU and (when present) CUDA, the wall time of `GenDrive.generate` for S = 1 and S = 16 on a full
paper-size sample (N = 100 agents, M = 350 polylines, all valid), split into the encoder and the denoising steps;
counts parameters and FLOPs per plan (`torch.utils.flop_counter.FlopCounterMode`: matmuls, convolutions and
attention; elementwise work is not counted), and relates the achieved FLOP/s to the machine's measured dense
matmul throughput. Medians and minima are both reported: on a machine shared with other jobs the minimum is the
better estimate of the uncontended latency. Writes `benchmarks/results/model_latency.json`.

    python benchmarks/model_latency.py                  # CPU, and CUDA when available
    python benchmarks/model_latency.py --device cuda --repeats 20
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import torch
from torch.utils.flop_counter import FlopCounterMode

from gendrive.features import FeatureConfig
from gendrive.models import GenDrive, ModelConfig, state_from_history
from gendrive.models.generator import autocast_for
from gendrive.testing import random_batch

RESULTS = Path(__file__).resolve().parent / "results"


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def timed(fn, device: torch.device, repeats: int, warmup: int = 2) -> list[float]:
    for _ in range(warmup):
        fn()
    sync(device)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        sync(device)
        times.append(time.perf_counter() - start)
    return times


def matmul_peak(device: torch.device, dtype: torch.dtype) -> float:
    """Measured dense matmul throughput [FLOP/s] of this device (4096^2 on GPU, 2048^2 on CPU)."""
    n = 4096 if device.type == "cuda" else 2048
    a, b = torch.randn(n, n, device=device, dtype=dtype), torch.randn(n, n, device=device, dtype=dtype)
    t = min(timed(lambda: a @ b, device, repeats=5))
    return 2 * n**3 / t


def flops_of(fn) -> int:
    counter = FlopCounterMode(display=False)
    with counter:
        fn()
    return counter.get_total_flops()


def bench_device(device: torch.device, repeats: int, samples: list[int]) -> dict:
    torch.manual_seed(0)
    config = ModelConfig.paper()
    model = GenDrive(config).to(device).eval()
    f = config.features
    batch = {
        k: v.to(device)
        for k, v in random_batch(f, 1, seed=0, num_agents=f.num_agents, num_polylines=f.num_map_polylines).items()
    }
    result: dict = {
        "device": torch.cuda.get_device_name(device) if device.type == "cuda" else platform.processor() or "cpu"
    }
    with torch.inference_mode(), autocast_for(device):
        enc_times = timed(lambda: model.encoder(batch), device, repeats)
        encoding = model.encoder(batch)
        current = state_from_history(batch["agents"][:, : f.num_predicted].float())
        ctx = model.denoiser.prepare(encoding, current)
        result["encoder_ms"] = {"median": 1e3 * statistics.median(enc_times), "min": 1e3 * min(enc_times)}
        for S in samples:
            noisy = torch.randn(1, S, f.num_predicted, f.future_steps, 2, device=device)
            step = timed(lambda noisy=noisy: model.denoiser(ctx, noisy, 5), device, repeats)
            result[f"denoise_step_ms_S{S}"] = {"median": 1e3 * statistics.median(step), "min": 1e3 * min(step)}
    for S in samples:
        gen = torch.Generator(device=device)

        def plan(S=S, gen=gen):
            gen.manual_seed(0)
            return model.generate(batch, num_samples=S, generator=gen)

        times = timed(plan, device, repeats)
        flops = flops_of(plan)
        result[f"plan_S{S}"] = {
            "median_ms": 1e3 * statistics.median(times),
            "min_ms": 1e3 * min(times),
            "flops": flops,
            "achieved_gflops_per_s": flops / min(times) / 1e9,
        }
    dtype = torch.bfloat16 if device.type == "cuda" else torch.float32
    peak = matmul_peak(device, dtype)
    result["matmul_peak_gflops_per_s"] = peak / 1e9
    result["matmul_peak_dtype"] = str(dtype)
    for S in samples:
        entry = result[f"plan_S{S}"]
        entry["fraction_of_matmul_peak"] = entry["achieved_gflops_per_s"] * 1e9 / peak  # at the minimum latency
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--samples", type=int, nargs="+", default=[1, 16])
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    parser.add_argument("--out", type=Path, default=RESULTS / "model_latency.json")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    devices = ["cpu", "cuda"] if args.device == "auto" else [args.device]
    devices = [d for d in devices if d == "cpu" or torch.cuda.is_available()]
    model = GenDrive(ModelConfig.paper())
    report = {
        "machine": {
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "torch_threads": torch.get_num_threads(),
            "torch": torch.__version__,
            "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
            "load_average": os.getloadavg(),
        },
        "config": "paper",
        "sizes": FeatureConfig().shapes(),
        "parameters": {
            "total": model.num_parameters(),
            "encoder": sum(p.numel() for p in model.encoder.parameters()),
            "denoiser": sum(p.numel() for p in model.denoiser.parameters()),
        },
        "diffusion_steps": model.config.diffusion_steps,
        "results": {d: bench_device(torch.device(d), args.repeats, args.samples) for d in devices},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report["results"], indent=2))


if __name__ == "__main__":
    main()

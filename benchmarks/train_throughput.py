"""Training throughput of the base diffusion model (samples/s), small and paper configs.

One training step = forward (Eq. 3), backward, gradient clipping and an AdamW step, on random but valid batches
already in memory (`gendrive.testing.random_batch`), so data loading is not measured. bf16 autocast on CUDA,
as in `gendrive train base`. Writes `benchmarks/results/train_throughput.json`.

    python benchmarks/train_throughput.py                       # small B=16, paper B=4 on CPU (B=16 on CUDA)
    python benchmarks/train_throughput.py --steps 20 --paper-batch 2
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

from gendrive.models import GenDrive, ModelConfig
from gendrive.models.generator import autocast_for
from gendrive.testing import random_batch

RESULTS = Path(__file__).resolve().parent / "results"


def throughput(config: ModelConfig, batch_size: int, steps: int, device: torch.device) -> dict:
    torch.manual_seed(0)
    model = GenDrive(config).to(device).train()
    opt = torch.optim.AdamW(model.parameters(), lr=2e-4, weight_decay=0.01)
    batches = [
        {k: v.to(device) for k, v in random_batch(config.features, batch_size, seed=i).items()} for i in range(2)
    ]
    gen = torch.Generator().manual_seed(0)
    f = config.features
    times = []
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    for i in range(steps + 2):  # two warm-up steps
        batch = batches[i % 2]
        k = torch.randint(1, config.diffusion_steps + 1, (batch_size,), generator=gen).to(device)
        noise = torch.randn(batch_size, f.num_predicted, f.future_steps, 2, generator=gen).to(device)
        start = time.perf_counter()
        with autocast_for(device):
            loss = model(batch, k, noise).loss
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        if i >= 2:
            times.append(time.perf_counter() - start)
    step = statistics.median(times)
    out = {
        "batch_size": batch_size,
        "steps_timed": steps,
        "median_step_s": step,
        "samples_per_s": batch_size / step,
        "parameters": model.num_parameters(),
    }
    if device.type == "cuda":
        out["peak_memory_gib"] = torch.cuda.max_memory_allocated(device) / 2**30
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto")
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--small-batch", type=int, default=16)
    parser.add_argument("--paper-batch", type=int, default=0, help="0: 4 on CPU, 16 (the paper's) on CUDA")
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    parser.add_argument("--out", type=Path, default=RESULTS / "train_throughput.json")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    use_cuda = args.device == "cuda" or (args.device == "auto" and torch.cuda.is_available())
    device = torch.device("cuda" if use_cuda else "cpu")
    paper_batch = args.paper_batch or (16 if use_cuda else 4)
    report = {
        "machine": {
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "torch_threads": torch.get_num_threads(),
            "torch": torch.__version__,
            "device": torch.cuda.get_device_name(device) if use_cuda else "cpu",
            "load_average": os.getloadavg(),
        },
        "small": throughput(ModelConfig.small(), args.small_batch, args.steps, device),
        "paper": throughput(ModelConfig.paper(), paper_batch, args.steps, device),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()

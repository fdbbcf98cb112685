"""Benchmark: loader throughput (samples/s) from a sample cache, for a few batch / block / worker settings.

    python benchmarks/loader.py --cache CACHE        # a cache from `gendrive data cache` (e.g. the one
                                                     # benchmarks/convert_and_cache.py --out DIR leaves in DIR/cache)

Each setting reads whole epochs until at least `--seconds` have passed (after one warm-up epoch, so the files are
in the page cache: this measures decoding and batching, not the disk). Wall-clock samples/s depend on what else
loads the machine; with num_workers 0 the samples per CPU-second of this process do not. Writes
benchmarks/results/loader.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch

from gendrive.features.dataset import make_dataloader

ROOT = Path(__file__).resolve().parents[1]


def throughput(cache: Path, batch_size: int, block_size: int, num_workers: int, seconds: float) -> dict:
    loader = make_dataloader(cache, batch_size=batch_size, block_size=block_size, num_workers=num_workers, seed=0)
    for _ in loader:  # warm-up epoch (workers started, pages cached)
        pass
    samples, epochs, start, cpu = 0, 0, time.perf_counter(), time.process_time()
    while time.perf_counter() - start < seconds:
        loader.sampler.set_epoch(epochs + 1)
        for batch in loader:
            samples += len(batch["frame"])
        epochs += 1
    elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu
    return {
        "batch_size": batch_size,
        "block_size": block_size,
        "num_workers": num_workers,
        "samples": samples,
        "epochs": epochs,
        "seconds": elapsed,
        "samples_per_s": samples / elapsed,
        # with workers the decoding runs in them, so this is only the main process's share
        "samples_per_cpu_s_main_process": samples / cpu,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cache", type=Path, required=True)
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--result", type=Path, default=ROOT / "benchmarks" / "results" / "loader.json")
    args = parser.parse_args()
    torch.set_num_threads(1)
    runs = [
        throughput(args.cache, batch, block, workers, args.seconds)
        for batch, block, workers in [(16, 1, 0), (16, 16, 0), (64, 1, 0), (64, 64, 0), (16, 1, 2), (64, 64, 2)]
    ]
    manifest = json.loads((args.cache / "manifest.json").read_text())
    result = {
        "command": f"python benchmarks/loader.py --cache {args.cache} --seconds {args.seconds}",
        "machine": {
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "torch": torch.__version__,
            "numpy": np.__version__,
            "load_average_1_5_15": list(os.getloadavg()),
        },
        "cache": {
            "config": manifest["config_name"],
            "train_samples": manifest["counts"]["samples"]["train"],
            "bytes_per_sample": manifest["bytes_per_sample"],
        },
        "paper_training_need_samples_per_s": 16 * 10,
        "runs": runs,
    }
    args.result.parent.mkdir(parents=True, exist_ok=True)
    args.result.write_text(json.dumps(result, indent=2) + "\n")
    for run in runs:
        print(
            f"batch {run['batch_size']:3d} block {run['block_size']:3d} workers {run['num_workers']}: "
            f"{run['samples_per_s']:.0f} samples/s ({run['samples_per_cpu_s_main_process']:.0f} per main-process CPU-s)"
        )
    print(f"wrote {args.result}")


if __name__ == "__main__":
    main()

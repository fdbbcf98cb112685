"""Benchmark `gendrive data synth`: scenarios per second for a fresh dataset.

    python benchmarks/synth.py --scenarios 1000 --workers 2

Writes `benchmarks/results/synth.json` with the wall time, the CPU time of this process and its children (the SUMO
runs), the load average around the run (the machine may be shared) and the machine facts.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import tempfile
import time
from pathlib import Path

from gendrive.data.synth import SynthConfig, synthesize
from gendrive.data.synth.sumo import sumo_version


def _cpu_seconds() -> float:
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenarios", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "synth.json")
    args = parser.parse_args()
    config = SynthConfig()
    with tempfile.TemporaryDirectory() as tmp:
        load_before = os.getloadavg()
        cpu0, t0 = _cpu_seconds(), time.perf_counter()
        report = synthesize(Path(tmp) / "data", args.scenarios, seed=args.seed, workers=args.workers, config=config)
        wall, cpu = time.perf_counter() - t0, _cpu_seconds() - cpu0
        load_after = os.getloadavg()
        size = sum(p.stat().st_size for p in (Path(tmp) / "data").rglob("*") if p.is_file())
    try:
        import torch

        torch_version = torch.__version__
    except ImportError:
        torch_version = None
    result = {
        "benchmark": "synth",
        "command": f"python benchmarks/synth.py --scenarios {args.scenarios} --workers {args.workers} "
        f"--seed {args.seed}",
        "scenarios": report.written,
        "failed_runs": len(report.failures),
        "workers": args.workers,
        "scenarios_per_run": config.scenarios_per_run,
        "wall_seconds": round(wall, 1),
        "scenarios_per_second": round(report.written / wall, 2),
        "cpu_seconds": round(cpu, 1),
        "cpu_seconds_per_scenario": round(cpu / max(report.written, 1), 3),
        "dataset_megabytes": round(size / 1e6, 1),
        "load_average_before": [round(x, 2) for x in load_before],
        "load_average_after": [round(x, 2) for x in load_after],
        "scenario_types": report.tags,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "torch": torch_version,
        "sumo": sumo_version(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()

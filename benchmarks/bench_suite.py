"""Benchmark the sumo-300 suite end to end: build it, evaluate planners on it, compare them.

    python benchmarks/bench_suite.py --out runs/bench-suite --workers 2

Runs the commands a user runs, with `GENDRIVE_BENCH_DIR=OUT` so that the benchmark lives in `OUT/sumo-300`:
`gendrive bench build sumo-300 -j W` (timed; an existing build is removed first unless `--keep`), then
`gendrive eval --bench sumo-300 --planner P -j W --out OUT/eval/P` for each planner and
`gendrive compare OUT/eval/A OUT/eval/B --out OUT/compare/B-vs-A.json` for each pair in `--compare`. Writes
`benchmarks/results/bench_sumo300.json`: the build's wall and CPU time (this process's children: the CLI and its
SUMO runs and workers), the benchmark's content hash and selection, per planner the score, collision and progress
with their bootstrap 95 % intervals and the per-type scores with counts and intervals, the comparisons, and the
machine facts (platform, CPU count, load average before and after each step, torch and SUMO versions, commit).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

from gendrive.data.synth.sumo import sumo_version
from gendrive.sim.bench import read_benchmark
from gendrive.sim.bench.manifest import ROOT_ENV

NAME = "sumo-300"


def _children_cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _run(args: list[str], env: dict[str, str]) -> dict:
    """Run `gendrive ARGS`; its wall and CPU time and the load average around it."""
    command = [str(Path(sys.executable).with_name("gendrive")), *args]
    load_before, cpu0, t0 = os.getloadavg(), _children_cpu_seconds(), time.perf_counter()
    done = subprocess.run(command, env=env, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _children_cpu_seconds() - cpu0
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed ({done.returncode}):\n{done.stdout}\n{done.stderr}")
    return {
        "command": "gendrive " + " ".join(args),
        "wall_seconds": round(wall, 1),
        "cpu_seconds": round(cpu, 1),
        "load_average_before": [round(x, 2) for x in load_before],
        "load_average_after": [round(x, 2) for x in os.getloadavg()],
    }


def _rounded(entry: dict) -> dict:
    """count, score / collision / progress and their intervals, to 4 decimals."""
    out = {"count": entry["count"]} if "count" in entry else {}
    for name in ("score", "collision", "progress"):
        out[name] = round(entry[name], 4)
        out[f"{name}_ci"] = [round(x, 4) for x in entry["ci"][name]]
    return out


def _commit() -> str:
    root = Path(__file__).resolve().parents[1]
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True)
    dirty = subprocess.run(["git", "status", "--porcelain", "src"], cwd=root, capture_output=True, text=True)
    return head.stdout.strip() + (" (src/ has uncommitted changes)" if dirty.stdout.strip() else "")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("runs/bench-suite"), help="benchmark and run outputs")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--planners", nargs="+", default=["log_replay", "idm", "pdm_closed"])
    parser.add_argument(
        "--compare", nargs="+", default=["idm:pdm_closed", "pdm_closed:log_replay"], help="A:B pairs (B - A)"
    )
    parser.add_argument("--keep", action="store_true", help="reuse an existing build instead of timing a new one")
    parser.add_argument("--results", type=Path, default=Path(__file__).parent / "results" / "bench_sumo300.json")
    args = parser.parse_args()
    out = args.out.resolve()
    env = {**os.environ, ROOT_ENV: str(out), "COLUMNS": "160"}
    folder = out / NAME
    if folder.exists() and not args.keep:
        shutil.rmtree(folder)
    build = _run(["bench", "build", NAME, "-j", str(args.workers)], env)
    bench = read_benchmark(folder)
    planners = {}
    for planner in args.planners:
        run = out / "eval" / planner
        step = _run(["eval", "--bench", NAME, "--planner", planner, "-j", str(args.workers), "--out", str(run)], env)
        summary = json.loads((run / "summary.json").read_text())
        planners[planner] = {
            **step,
            "scenarios_given": summary["scenarios_given"],
            "scenarios_scored": summary["scenarios_scored"],
            **_rounded(summary),
            "by_type": {t: _rounded(e) for t, e in summary["by_type"].items()},
        }
    comparisons = {}
    for pair in args.compare:
        a, b = pair.split(":")
        path = out / "compare" / f"{b}-vs-{a}.json"
        _run(["compare", str(out / "eval" / a), str(out / "eval" / b), "--out", str(path)], env)
        saved = json.loads(path.read_text())
        comparisons[f"{b} - {a}"] = {
            "paired": saved["paired"],
            **{
                name: {k: saved["overall"][name][k] for k in ("difference", "interval", "p_value", "significant")}
                for name in ("score", "collision", "progress")
            },
            "significant_types": sorted(t for t, c in saved["by_type"].items() if c["score"]["significant"]),
        }
    try:
        import torch

        torch_version = torch.__version__
    except ImportError:
        torch_version = None
    result = {
        "benchmark": "bench_suite",
        "command": f"python benchmarks/bench_suite.py --out {args.out} --workers {args.workers}",
        "bench": {**bench.provenance(), "folder": str(args.out / NAME), **bench.details["selection"]},
        "build": build,
        "planners": planners,
        "comparisons": comparisons,
        "commit": _commit(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "torch": torch_version,
        "sumo": sumo_version(),
    }
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()

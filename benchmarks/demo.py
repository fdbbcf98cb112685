"""The whole `gendrive demo`: stage timings and closed-loop scores, for the README.

Runs the demo with its defaults into `--out` (a finished folder is reused stage by stage, with the timings that
were measured when each stage ran; `--force` redoes everything) and writes benchmarks/results/demo.json: the
machine (platform, CPU count, load average at the start and the end, torch version and threads), every stage's
wall-clock and CPU seconds, and per planner the held-out scores (score, collision, progress, every metric), with
its aggregation: CLS-NR, or CLS-R for the `<planner>_reactive` rows (reactive IDM agents).

Usage:
    python benchmarks/demo.py [--out runs/demo] [--force]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from gendrive.demo import DemoConfig, DemoPaths, run_demo
from gendrive.demo.pipeline import planner_runs, reactive_runs
from gendrive.sim.compare import summary_aggregation
from gendrive.sim.metrics import CLS_METRICS

RESULT = Path(__file__).parent / "results" / "demo.json"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="runs/demo")
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()
    config = DemoConfig(out=args.out, force=args.force)
    timings = run_demo(config, command=f"gendrive demo --out {args.out}")
    paths = DemoPaths(Path(args.out))
    scores = {}
    for run in (*planner_runs(config), *reactive_runs(config).values()):
        summary = json.loads((paths.evaluation(run.label) / "summary.json").read_text())
        keys = ("scenarios_given", "scenarios_scored", "score", "collision", "progress", *CLS_METRICS)
        scores[run.label] = {"aggregation": summary_aggregation(summary)} | {k: summary[k] for k in keys}
        scores[run.label]["seconds_per_scenario"] = summary["seconds_per_scenario_mean"]
    result = {"config": config.to_dict(), "timings": timings, "scores": scores}
    RESULT.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {RESULT}")


if __name__ == "__main__":
    main()

"""The demo's CLS-R stages alone, on a finished demo folder: their extra wall time and the CLS-NR / CLS-R scores.

Reads the demo settings from `OUT/config.json`, computes every stage's key as `gendrive demo` would, and runs only
the stages `DemoConfig.reactive` adds (`gendrive.demo.pipeline.reactive_runs`: the baselines and Gen-Drive single
with reactive IDM agents), each evaluated on the folder's held-out scenarios into `OUT/eval/<row>_reactive/`; a
stage that already finished there with the same key is reused, with the timing recorded when it ran. Writes
benchmarks/results/demo_reactive.json: the machine, each new stage's wall-clock and CPU seconds with the load
average at its start and end, their total, the same row's CLS-NR stage as that demo run recorded it (at its own
load: compare times only at similar loads), and per row the CLS-NR and CLS-R figures and the paired difference of
score and collision, CLS-R minus CLS-NR by scenario (`gendrive.sim.compare.compare_runs`).

Usage:
    python benchmarks/demo_reactive.py --out /tmp/demo-copy [--workers 2]
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path

from rich.console import Console

from gendrive.demo import DemoConfig, DemoPaths
from gendrive.demo.pipeline import build_stages, reactive_runs
from gendrive.demo.stages import StageRunner
from gendrive.sim.compare import compare_runs
from machine_facts import machine

RESULT = Path(__file__).parent / "results" / "demo_reactive.json"
FIGURES = ("scenarios_scored", "scenarios_given", "score", "collision", "progress", "seconds_per_scenario_mean")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True, help="a finished `gendrive demo` folder (the new stages write there)")
    parser.add_argument("--workers", type=int, default=None, help="evaluation processes (default: the demo's)")
    args = parser.parse_args()
    paths = DemoPaths(Path(args.out))
    saved = json.loads(paths.config.read_text())["demo"]
    saved = {**saved, "out": args.out, "reactive": True, "force": False, "judge_options": tuple(saved["judge_options"])}
    config = DemoConfig(**saved | ({"workers": args.workers} if args.workers else {}))
    facts = machine()
    runner = StageRunner(paths.out, console=Console())
    planned = runner.plan(build_stages(config, paths))
    runs = reactive_runs(config)
    wanted = {f"eval-{run.label}" for run in runs.values()}
    new = [stage for stage, _ in planned if stage.name in wanted]
    timings = [asdict(runner.run(stage, i, len(new))) for i, stage in enumerate(new, start=1)]
    rows = {}
    for label, run in runs.items():
        nr, r = (json.loads((paths.evaluation(x) / "summary.json").read_text()) for x in (label, run.label))
        marker = json.loads((paths.out / "stages" / f"eval-{label}.json").read_text())["timing"]
        paired = compare_runs(paths.evaluation(label), paths.evaluation(run.label)).to_dict()["overall"]
        rows[label] = {summary["aggregation"]: {k: summary[k] for k in FIGURES} for summary in (nr, r)} | {
            "cls_nr_stage": {k: marker[k] for k in ("seconds", "cpu_seconds", "load_average")},
            "cls_r_minus_cls_nr": {k: paired[k] for k in ("score", "collision")},
        }
    result = {
        "what": "the CLS-R stages of `gendrive demo` run alone on a finished demo folder's held-out scenarios",
        "folder": str(paths.out),
        "workers": config.workers,
        "machine_start": facts,
        "machine_end": machine(),
        "stages": timings,
        "seconds_new_stages": sum(t["seconds"] for t in timings),
        "cpu_seconds_new_stages": sum(t["cpu_seconds"] for t in timings),
        "seconds_same_rows_cls_nr": sum(row["cls_nr_stage"]["seconds"] for row in rows.values()),
        "rows": rows,
    }
    RESULT.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {RESULT}: {result['seconds_new_stages']:.1f} s for {len(timings)} stages")


if __name__ == "__main__":
    main()

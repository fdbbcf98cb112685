"""Benchmark `gendrive eval` on a local process pool against Ray on this machine: scenarios/s at 1 and 2 workers.

    python benchmarks/ray_scaling.py --bench runs/bench-suite/sumo-300 --scenarios 24 --planner idm

Evaluates the first `--scenarios` scenarios of a built benchmark (read only) with `evaluate` as `gendrive eval`
does: locally with `-j 1` (inline) and `-j 2` (a pool of 2 processes), and on Ray through `--ray ADDRESS`, on a
one-node cluster started for the purpose (`gendrive.sim.ray_head.LocalRayHead`) with 1, then 2, CPUs, so that Ray
runs 1, then 2, tasks at once. Each setting runs `--repeats` times; on Ray the first (cold) run also pays for the
workers' start and imports and is reported apart. Writes `benchmarks/results/ray_scaling.json`: per setting the
wall seconds of each run (the dispatch loop: reading, simulating, scoring, collecting), scenarios/s of the best
run, the mean in-task seconds per scenario and the seconds per scenario spent outside the tasks, Ray's added
seconds per scenario (wall, and outside the tasks) against the local pool at the same worker count, the 2-worker
speed-ups, whether every setting gave the same rows (timings aside), and the machine
(`machine_facts.machine`: lscpu model, cores, versions, load before and after each
run). The machine is shared (2 cores, other jobs): the load is part of the figure.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from gendrive.sim.evaluate import EvalConfig, evaluate
from gendrive.sim.ray_head import LocalRayHead
from machine_facts import machine

#: columns of scenarios.csv that hold timings
TIMINGS = ("simulation_s", "metrics_s", "planning_s_mean")
RESULT = Path(__file__).parent / "results" / "ray_scaling.json"


def _rows(out: Path) -> list[dict[str, str]]:
    rows = list(csv.DictReader((out / "scenarios.csv").open()))
    return [{k: v for k, v in r.items() if k not in TIMINGS} for r in rows]


def _run(config: EvalConfig) -> tuple[dict, list[dict[str, str]]]:
    """One evaluation: its wall seconds, mean in-task seconds and the load around it; and its rows."""
    load = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="ray-scaling-") as out:
        summary = evaluate(config, out)
        rows = _rows(Path(out))
    if summary["scenarios_scored"] != summary["scenarios_given"]:
        raise SystemExit(f"{summary['scenarios_given'] - summary['scenarios_scored']} scenarios not scored")
    run = {
        "wall_s": round(summary["seconds_total"], 3),
        "task_s_mean": round(summary["seconds_per_scenario_mean"], 4),
        "load_average_before": [round(x, 2) for x in load],
        "load_average_after": [round(x, 2) for x in os.getloadavg()],
    }
    return run, rows


def _setting(config: EvalConfig, workers: int, repeats: int, cold: bool) -> tuple[dict, list[dict[str, str]]]:
    """`repeats` runs (after one cold run when `cold`), the best of them as scenarios/s, and per run the seconds
    per scenario its `workers` slots spent outside the tasks (dispatch, transfer, reading, idle at the end:
    workers x wall / N - mean task seconds), which the machine's load changes less than the wall time."""
    result: dict = {}
    if cold:
        result["cold"], _ = _run(config)
    runs, rows = [], []
    for _ in range(repeats):
        run, rows = _run(config)
        runs.append(run)
    n = len(rows)
    for run in (*runs, result.get("cold", {})):
        if run:
            run["outside_task_s_per_scenario"] = round(workers * run["wall_s"] / n - run["task_s_mean"], 4)
    best = min(runs, key=lambda r: r["wall_s"])
    result.update(
        runs=runs,
        scenarios=n,
        scenarios_per_s=round(n / best["wall_s"], 3),
        wall_s_per_scenario=round(best["wall_s"] / n, 4),
        outside_task_s_per_scenario=best["outside_task_s_per_scenario"],
    )
    return result, rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bench", type=Path, default=Path("runs/bench-suite/sumo-300"), help="a built benchmark")
    parser.add_argument("--scenarios", type=int, default=24)
    parser.add_argument("--planner", default="idm")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--out", type=Path, default=RESULT)
    args = parser.parse_args()
    base = EvalConfig(data=str(args.bench), planner=args.planner, bench=True, limit=args.scenarios)
    settings: dict[str, dict] = {}
    outputs: dict[str, list] = {}
    for workers in (1, 2):
        name = f"local_{workers}"
        settings[name], outputs[name] = _setting(replace(base, workers=workers), workers, args.repeats, False)
        print(name, settings[name]["scenarios_per_s"], "scenarios/s")
    for workers in (1, 2):
        t0 = time.perf_counter()
        with LocalRayHead(num_cpus=workers) as head:
            start_s = time.perf_counter() - t0
            config = replace(base, ray_address=head.address)
            name = f"ray_{workers}"
            settings[name], outputs[name] = _setting(config, workers, args.repeats, True)
            settings[name]["cluster_start_s"] = round(start_s, 1)
        print(name, settings[name]["scenarios_per_s"], "scenarios/s")
    for workers in (1, 2):
        local, ray = settings[f"local_{workers}"], settings[f"ray_{workers}"]
        ray["added_wall_s_per_scenario"] = round(ray["wall_s_per_scenario"] - local["wall_s_per_scenario"], 4)
        ray["added_outside_task_s_per_scenario"] = round(
            ray["outside_task_s_per_scenario"] - local["outside_task_s_per_scenario"], 4
        )
    result = {
        "benchmark": str(args.bench),
        "planner": args.planner,
        "scenarios": args.scenarios,
        "settings": settings,
        "speedup_2_over_1": {
            kind: round(settings[f"{kind}_2"]["scenarios_per_s"] / settings[f"{kind}_1"]["scenarios_per_s"], 3)
            for kind in ("local", "ray")
        },
        "same_rows_everywhere": all(rows == outputs["local_1"] for rows in outputs.values()),
        "machine": machine(),
        "notes": "local_1 runs inline (gendrive eval -j 1), local_2 on a pool of 2 forked processes; ray_N on a "
        "one-node cluster of N CPUs on this machine, started for the run. wall_s covers the dispatch loop only. "
        "The 2 cores are shared with other jobs (see the load averages): speed-ups at 2 workers are bounded by them.",
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(json.dumps({k: result[k] for k in ("speedup_2_over_1", "same_rows_everywhere")}))


if __name__ == "__main__":
    main()

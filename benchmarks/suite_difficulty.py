"""Why does one benchmark score higher than another? The logged ego's task next to one planner's results, per suite.

Usage:
    python benchmarks/suite_difficulty.py --suite sumo-300=runs/bench-suite/sumo-300:runs/pub-eval/single-v2 \
        --suite real=runs/bench-suite/real:runs/real-eval/v2 [--out benchmarks/results/suite_difficulty.json]

Each `--suite NAME=BENCH:RESULT` names a built benchmark and one `gendrive eval` of it. Per scenario the logged ego's
task is measured from the scenario itself: how long the closed loop runs (current step to the last one), the ego's
speed now and its mean over the logged future, and how much it turns (the summed absolute heading change of the
logged future, and the largest heading change over any 5 s window). The planner's per-scenario rows
(`scenarios.csv`) are joined by scenario id. Reported per suite: the medians of the task, the planner's score and
drivable-area compliance overall and in bins of the simulated duration and of the turn (the bins the closed-loop
exits are expected to depend on), so that two suites can be compared at an equal task.

Writes the JSON with the machine facts; prints one table per suite.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from gendrive.data.errors import ReadError
from gendrive.sim.bench.manifest import load_benchmark
from gendrive.sim.results import is_scored, read_rows
from machine_facts import machine

OUT = Path(__file__).parent / "results" / "suite_difficulty.json"
WINDOW_S = 5.0
DURATION_BINS = ((0.0, 9.0), (9.0, 12.0), (12.0, math.inf))
TURN_BINS = ((0.0, 0.2), (0.2, 0.8), (0.8, math.inf))


def ego_task(scenario) -> dict[str, float]:
    """The logged ego's task over the closed loop's span (current step to the last step) of one scenario."""
    agents, ego, now = scenario.agents, scenario.ego_index, scenario.current_index
    valid = agents.valid[ego, now:]
    heading = np.unwrap(agents.heading[ego, now:][valid].astype(np.float64))
    speed = np.hypot(agents.vx[ego, now:], agents.vy[ego, now:])[valid]
    window = max(1, round(WINDOW_S / scenario.dt))
    span = min(window, len(heading) - 1)
    turns = np.abs(heading[span:] - heading[: len(heading) - span])
    return {
        "duration_s": (scenario.num_steps - 1 - now) * scenario.dt,
        "speed_now": float(speed[0]) if len(speed) else 0.0,
        "mean_speed": float(speed.mean()) if len(speed) else 0.0,
        "turn_rad": float(np.abs(np.diff(heading)).sum()) if len(heading) > 1 else 0.0,
        "max_turn_5s_rad": float(turns.max()) if len(turns) else 0.0,
    }


def read_results(folder: Path) -> dict[str, dict[str, float]]:
    """Scenario id -> score and drivable-area compliance of the scored rows of a `gendrive eval` result folder."""
    return {
        row["scenario_id"]: {"score": row["score"], "drivable": row["drivable_area_compliance"]}
        for row in read_rows(folder / "scenarios.csv")
        if is_scored(row)
    }


def binned(rows: list[dict], key: str, bins: tuple[tuple[float, float], ...]) -> list[dict]:
    out = []
    for low, high in bins:
        inside = [r for r in rows if low <= r[key] < high]
        out.append(
            {
                key: [low, None if math.isinf(high) else high],
                "scenarios": len(inside),
                "score": float(np.mean([r["score"] for r in inside])) if inside else None,
                "drivable": float(np.mean([r["drivable"] for r in inside])) if inside else None,
            }
        )
    return out


def summarise(name: str, bench_folder: Path, result_folder: Path) -> dict:
    bench = load_benchmark(bench_folder)
    results = read_results(result_folder)
    failures: list[str] = []
    rows = []
    for scenario in bench.scenarios(on_error=lambda exc: failures.append(str(exc))):
        if scenario.scenario_id in results:
            rows.append({"scenario_id": scenario.scenario_id, **ego_task(scenario), **results[scenario.scenario_id]})
    task_keys = ("duration_s", "speed_now", "mean_speed", "turn_rad", "max_turn_5s_rad")
    return {
        "suite": name,
        "benchmark": str(bench_folder),
        "result": str(result_folder),
        "scenarios_listed": bench.num_scenarios,
        "scenarios_joined": len(rows),
        "read_failures": failures,
        "median": {k: float(np.median([r[k] for r in rows])) for k in task_keys},
        "score": float(np.mean([r["score"] for r in rows])),
        "drivable": float(np.mean([r["drivable"] for r in rows])),
        "by_duration": binned(rows, "duration_s", DURATION_BINS),
        "by_max_turn_5s": binned(rows, "max_turn_5s_rad", TURN_BINS),
        "by_mean_speed": binned(rows, "mean_speed", ((0.0, 5.0), (5.0, 10.0), (10.0, math.inf))),
    }


def print_table(entry: dict) -> None:
    print(f"{entry['suite']}: {entry['scenarios_joined']} of {entry['scenarios_listed']} scenarios joined")
    print("  median " + ", ".join(f"{k} {v:.2f}" for k, v in entry["median"].items()))
    print(f"  score {entry['score']:.3f}, drivable {entry['drivable']:.3f}")
    for table in ("by_duration", "by_max_turn_5s", "by_mean_speed"):
        for row in entry[table]:
            low, high = next(v for k, v in row.items() if isinstance(v, list))
            score = "-" if row["score"] is None else f"{row['score']:.3f}"
            drivable = "-" if row["drivable"] is None else f"{row['drivable']:.3f}"
            print(f"  {table} [{low}, {high}): n {row['scenarios']}, score {score}, drivable {drivable}")


def parse_suite(text: str) -> tuple[str, Path, Path]:
    try:
        name, paths = text.split("=", 1)
        bench, result = paths.split(":", 1)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--suite wants NAME=BENCH:RESULT, got {text!r}") from exc
    return name, Path(bench), Path(result)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--suite", type=parse_suite, action="append", required=True)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    entries = []
    for name, bench, result in args.suite:
        try:
            entry = summarise(name, bench, result)
        except ReadError as exc:
            raise SystemExit(f"{name}: {exc}") from exc
        print_table(entry)
        entries.append(entry)
    args.out.write_text(json.dumps({"suites": entries, "machine": machine()}, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

"""Reactive IDM agents (`gendrive eval --agents idm`, CLS-R) against log replay (`--agents log`, CLS-NR).

Usage:
    python benchmarks/reactive_agents.py [--bench runs/bench-suite/sumo-300] [--limit 20] [--repeats 2]

On the first `--limit` scenarios of a built SUMO benchmark (read-only), every scenario is simulated closed loop
(1 Hz replanning, iLQR, as `gendrive eval`) with the other agents replaying the log and with reactive IDM agents,
the two modes alternating scenario by scenario so that both see the same machine load:

* simulation time per scenario (wall and CPU seconds of `Simulator.run`, metrics excluded) for log replay (the
  cheapest planner, so the worst case of the ratio; best of `--repeats`) and PDM-Closed (one run), and the ratio
  idm / log of the summed CPU time and the median of the per-scenario ratios;
* the scores of log replay and PDM-Closed under both modes: CLS-NR and CLS-R means of score, collision and progress
  over the same scenarios (the devkit's metrics and weights for both).

The numba kernels are compiled before any timing. Writes benchmarks/results/reactive_agents.json with the machine
facts (lscpu model, load average).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from gendrive.planning import get_planner
from gendrive.sim.bench import load_benchmark
from gendrive.sim.metrics import AGGREGATIONS, CLS_METRICS, MetricContext, run_metrics, scenario_score, summarize
from gendrive.sim.simulator import SimulationConfig, Simulator
from machine_facts import machine

OUT = Path(__file__).parent / "results" / "reactive_agents.json"
PLANNERS = {"log_replay": "repeats", "pdm_closed": 1}  # runs per scenario and mode
MODES = ("log", "idm")  # SUMO in the loop: benchmarks/sumo_in_loop.py


def simulate(scenario, planner: str, agents: str) -> tuple[float, float, dict]:
    """Wall and CPU seconds of one closed-loop run, and its score row."""
    simulator = Simulator(SimulationConfig(agents=agents))
    policy = get_planner(planner)
    wall, cpu = time.perf_counter(), time.process_time()
    history = simulator.run(scenario, policy)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    scores = {name: r.score for name, r in run_metrics(MetricContext(history), list(CLS_METRICS)).items()}
    return wall, cpu, {"scenario_id": scenario.scenario_id, **scores, "score": scenario_score(scores)}


def timing(wall: dict[str, list[float]], cpu: dict[str, list[float]]) -> dict:
    ratios = np.array(cpu["idm"]) / np.array(cpu["log"])
    return {
        "wall_s_median": {m: float(np.median(wall[m])) for m in MODES},
        "cpu_s_median": {m: float(np.median(cpu[m])) for m in MODES},
        "cpu_s_total": {m: float(np.sum(cpu[m])) for m in MODES},
        "ratio_idm_over_log_total_cpu": float(np.sum(cpu["idm"]) / np.sum(cpu["log"])),
        "ratio_idm_over_log_median_per_scenario": float(np.median(ratios)),
        "ratio_idm_over_log_max_per_scenario": float(ratios.max()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bench", default="runs/bench-suite/sumo-300", help="a built SUMO benchmark (read only)")
    parser.add_argument("--limit", type=int, default=20, help="scenarios (the benchmark's first ones)")
    parser.add_argument("--repeats", type=int, default=2, help="log-replay runs per scenario and mode (best kept)")
    args = parser.parse_args()
    bench = load_benchmark(args.bench)
    scenarios = []
    for scenario in bench.scenarios(lambda err: print(f"skipped {err.path}: {err.reason}")):
        scenarios.append(scenario)
        if len(scenarios) == args.limit:
            break
    facts_before = machine()
    simulate(scenarios[0], "log_replay", "idm")  # compile the numba kernels
    results = {}
    for planner, runs in PLANNERS.items():
        runs = args.repeats if runs == "repeats" else runs
        wall = {m: [] for m in MODES}
        cpu = {m: [] for m in MODES}
        rows = {m: [] for m in MODES}
        for k, scenario in enumerate(scenarios):
            best = {m: (np.inf, np.inf) for m in MODES}
            for r in range(runs):
                for mode in MODES if (k + r) % 2 == 0 else MODES[::-1]:  # alternate the order
                    w, c, row = simulate(scenario, planner, mode)
                    best[mode] = min(best[mode], (c, w))
                    if r == 0:
                        rows[mode].append(row)
            for mode in MODES:
                cpu[mode].append(best[mode][0])
                wall[mode].append(best[mode][1])
            print(f"{planner} {k + 1}/{len(scenarios)} cpu log {cpu['log'][-1]:.2f} s, idm {cpu['idm'][-1]:.2f} s")
        results[planner] = {
            "runs_per_scenario_and_mode": runs,
            "time": timing(wall, cpu),
            "scores": {
                mode: {"aggregation": AGGREGATIONS[mode], "scenarios": len(rows[mode]), **summarize(rows[mode])}
                for mode in MODES
            },
            "per_scenario": [
                {
                    "scenario_id": rows["log"][k]["scenario_id"],
                    "cpu_s": {m: cpu[m][k] for m in MODES},
                    "score": {AGGREGATIONS[m]: rows[m][k]["score"] for m in MODES},
                }
                for k in range(len(scenarios))
            ],
        }
    report = {
        "benchmark": bench.provenance(),
        "scenarios": len(scenarios),
        "settings": {"replan_hz": 1.0, "tracker": "ilqr", "threads": "OMP_NUM_THREADS as set by the caller"},
        "machine_before": facts_before,
        "machine_after": machine(),
        "results": results,
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(report, indent=1) + "\n")
    for planner, entry in results.items():
        t, s = entry["time"], entry["scores"]
        print(
            f"{planner}: CPU idm/log {t['ratio_idm_over_log_total_cpu']:.2f}x total, "
            f"{t['ratio_idm_over_log_median_per_scenario']:.2f}x median; "
            f"CLS-NR {s['log']['score']:.3f}, CLS-R {s['idm']['score']:.3f} ({len(scenarios)} scenarios)"
        )
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()

"""Seconds per 15 s closed-loop scenario, metrics included, on one core and through the 2-process pool.

Scenes: synthetic 15 s scenarios (2 s history, 150 simulated steps at 0.1 s) on a straight three-lane road with
`--agents` other vehicles, built with `gendrive.testing`. For each planner (log replay, constant velocity, IDM,
PDM-Closed) and tracker (lqr, ilqr) it times, in this process with one BLAS thread, the simulation (planner at 1 Hz
+ tracker + bicycle model) and the nuPlan metrics separately, after one warm-up scenario (numba caches, imports),
with the planners' own planning time. Then it times `gendrive.sim.evaluate` on the same scenarios written as a
shard dataset, in-process and with 2 workers (wall clock of the whole run, process start-up included). With
`--real PATH` (default: ../shared/data/nuscenes_scenarionet_pkl when present) it also times IDM and PDM-Closed on
those recordings, per scenario and per 15 s simulated. Writes benchmarks/results/closed_loop.json.

Usage:
    python benchmarks/closed_loop.py [--scenarios 8] [--agents 30] [--real PATH]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core: before numpy loads its BLAS
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from gendrive.data import read_scenarios
from gendrive.data.shards import write_shard
from gendrive.planning import get_planner
from gendrive.sim.evaluate import EvalConfig, evaluate
from gendrive.sim.metrics import CLS_METRICS, MetricContext, run_metrics
from gendrive.sim.simulator import SimulationConfig, Simulator
from gendrive.testing import AgentSpec, make_scenario, straight_road

ROOT = Path(__file__).resolve().parents[1]
REAL_DATA = ROOT.parent / "shared" / "data" / "nuscenes_scenarionet_pkl"
PLANNERS = ("log_replay", "constant_velocity", "idm", "pdm_closed")


def scenes(count: int, agents: int, seed: int = 0) -> list:
    rng = np.random.default_rng(seed)
    road = straight_road(num_lanes=3, length=600.0)
    out = []
    for i in range(count):
        specs = [AgentSpec(x=50.0, y=3.5, speed=10.0)]
        lanes = rng.integers(0, 3, agents)
        xs = rng.uniform(0, 400, agents)
        specs += [
            AgentSpec(x=float(x), y=3.5 * int(k), speed=float(rng.uniform(5, 12)))
            for x, k in zip(xs, lanes, strict=True)
        ]
        out.append(make_scenario(road, specs, scenario_id=f"bench_{i}"))
    return out


def time_one_core(scenarios: list, planner: str, tracker: str) -> dict:
    sim = Simulator(SimulationConfig(tracker=tracker))
    sim.run(scenarios[0], get_planner(planner))  # warm-up
    sim_s, metric_s, plan_s, steps, cpu_s = [], [], [], [], []
    for scenario in scenarios:
        t0, c0 = time.perf_counter(), time.process_time()
        history = sim.run(scenario, get_planner(planner))
        t1 = time.perf_counter()
        run_metrics(MetricContext(history), list(CLS_METRICS))
        sim_s.append(t1 - t0)
        metric_s.append(time.perf_counter() - t1)
        cpu_s.append(time.process_time() - c0)
        plan_s.append(float(history.planning_time_s.sum()))
        steps.append(history.num_samples - 1)
    total = np.add(sim_s, metric_s)
    return {
        "planner": planner,
        "tracker": tracker,
        "simulation_s_per_scenario": float(np.mean(sim_s)),
        "planning_s_per_scenario": float(np.mean(plan_s)),
        "metrics_s_per_scenario": float(np.mean(metric_s)),
        "total_s_per_scenario": float(np.mean(total)),
        "total_s_per_15s_simulated": float(np.mean(total / np.asarray(steps)) * 150),
        "cpu_s_per_scenario": float(np.mean(cpu_s)),  # CPU time: less sensitive to the shared machine's load
    }


def time_pool(folder: Path, count: int, planner: str, tracker: str, workers: int) -> dict:
    with tempfile.TemporaryDirectory() as out:
        start, cpu = time.perf_counter(), os.times()
        summary = evaluate(EvalConfig(data=str(folder), planner=planner, tracker=tracker, workers=workers), out)
        wall, end = time.perf_counter() - start, os.times()  # the pool's workers have been joined: their CPU counts
    assert summary["scenarios_scored"] == count, summary
    cpu_s = sum(getattr(end, f) - getattr(cpu, f) for f in ("user", "system", "children_user", "children_system"))
    return {
        "planner": planner,
        "tracker": tracker,
        "workers": workers,
        "wall_s": wall,
        "s_per_scenario": wall / count,
        "cpu_s_per_scenario": cpu_s / count,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenarios", type=int, default=8)
    parser.add_argument("--agents", type=int, default=30)
    parser.add_argument("--real", type=Path, default=REAL_DATA if REAL_DATA.exists() else None)
    args = parser.parse_args()
    scenarios = scenes(args.scenarios, args.agents)
    one_core = [time_one_core(scenarios, p, t) for p in PLANNERS for t in ("lqr", "ilqr")]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "bench"
        folder.mkdir()
        write_shard(folder / "shard-00000.arrow", scenarios)
        pool = [
            time_pool(folder, len(scenarios), p, "ilqr", w)
            for p in ("constant_velocity", "idm", "pdm_closed")
            for w in (1, 2)
        ]
    real = None
    if args.real is not None:
        recorded = list(read_scenarios(args.real))
        real = {
            "data": str(args.real),
            "scenarios": len(recorded),
            "one_core": [time_one_core(recorded, p, "ilqr") for p in ("constant_velocity", "idm", "pdm_closed")],
        }
    result = {
        "benchmark": "closed_loop",
        "command": f"python benchmarks/closed_loop.py --scenarios {args.scenarios} --agents {args.agents}",
        "scenario": {"simulated_steps": 150, "step_s": 0.1, "other_agents": args.agents, "replan_hz": 1.0},
        "one_core": one_core,
        "evaluate": pool,
        "real_data": real,
        "load_average_1_5_15_min": list(os.getloadavg()),  # the machine is shared: figures scale with its load
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": np.__version__,
    }
    out = ROOT / "benchmarks" / "results" / "closed_loop.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

"""SUMO in the loop (`gendrive eval --agents sumo`, CLS-R (SUMO)) against log replay and reactive IDM agents.

Usage:
    OMP_NUM_THREADS=1 python benchmarks/sumo_in_loop.py [--bench runs/bench-suite/sumo-300] [--count 10]
        [--stride 30] [--rerun 3]

Takes `--count` scenarios of a built SUMO benchmark (read-only), every `--stride`-th one so that they come from
different towns, and simulates each closed loop (1 Hz replanning, iLQR, as `gendrive eval`) for its 15 s:

* seconds per scenario on one core for log replay under `log`, `idm` and `sumo` agents, CPU time of this process
  plus that of the `sumo` process it ran (TraCI runs SUMO as a subprocess; libsumo would run it in-process), and
  wall time; the SUMO part is `sumo` minus `log` (starting SUMO from the saved state, the 150 lockstep steps, the
  conversion of its agents);
* the benchmark was built before synth saved SUMO states, so the towns of the chosen scenarios are copied into a
  temporary folder and their states at the scenarios' current times saved there with synth's own options
  (`gendrive.data.synth.simulate.save_state_args`), one SUMO run per town, timed and reported apart; on `--rerun`
  of the scenarios the fallback without a state (the town simulated from its beginning to the scenario start) is
  timed too;
* how far the first simulated step is from the log: the gap between SUMO's agents and their logged positions one
  step after the start, with the ego replaying its log;
* the scores of log replay and PDM-Closed with SUMO's agents (CLS-R (SUMO)) next to the log's (CLS-NR) on the same
  scenarios.

The modes alternate their order scenario by scenario so that all see the same machine load; the numba kernels are
compiled before any timing. Writes benchmarks/results/sumo_in_loop.json with the machine facts.
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from gendrive.data.synth.simulate import save_state_args, save_state_file
from gendrive.data.synth.sumo import run_tool
from gendrive.planning import get_planner
from gendrive.sim.agents.sumo_link import backend
from gendrive.sim.bench import load_benchmark
from gendrive.sim.metrics import AGGREGATIONS, CLS_METRICS, MetricContext, run_metrics, scenario_score, summarize
from gendrive.sim.simulator import SimulationConfig, Simulator
from machine_facts import machine

OUT = Path(__file__).parent / "results" / "sumo_in_loop.json"
MODES = ("log", "idm", "sumo")


def cpu_now() -> float:
    """CPU seconds of this process and of its finished children (the `sumo` processes)."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def simulate(scenario, planner: str, agents: str, roots: tuple[str, ...]) -> tuple[float, float, dict, object]:
    """Wall and CPU seconds of one closed-loop run, its score row and its history."""
    simulator = Simulator(SimulationConfig(agents=agents, sumo_roots=roots))
    policy = get_planner(planner)
    wall, cpu = time.perf_counter(), cpu_now()
    history = simulator.run(scenario, policy)
    wall, cpu = time.perf_counter() - wall, cpu_now() - cpu
    scores = {name: r.score for name, r in run_metrics(MetricContext(history), list(CLS_METRICS)).items()}
    return wall, cpu, {"scenario_id": scenario.scenario_id, **scores, "score": scenario_score(scores)}, history


def save_states(scenarios: list, source: Path, work: Path) -> tuple[list, dict]:
    """Copy the towns of `scenarios` from `source` into `work` and save SUMO's state at each scenario's current time
    there (one run per town); the scenarios with `metadata["sumo"]["state"]` naming them, and the timings."""
    towns: dict[str, list[float]] = {}
    for s in scenarios:
        towns.setdefault(s.metadata["sumo"]["config"], []).append(s.metadata["sumo"]["current_time"])
    seconds = {}
    named = {}
    for config, times in towns.items():
        folder = (work / config).parent
        shutil.copytree((source / config).parent, folder, ignore=shutil.ignore_patterns("states"))
        times = sorted(set(times))
        plain = [folder / f"state-{k}.xml" for k in range(len(times))]
        wall, cpu = time.perf_counter(), cpu_now()
        args = ["-c", Path(config).name, "--end", f"{times[-1] + 0.1:g}", *save_state_args(times, plain)]
        run_tool("sumo", args, cwd=folder)
        for t, xml in zip(times, plain, strict=True):
            dest = folder / "states" / f"t{t:.1f}.xml.gz"
            save_state_file(xml, dest)
            xml.unlink()
            named[(config, t)] = dest.relative_to(work).as_posix()
        seconds[config] = {"states": len(times), "simulated_s": times[-1], "wall_s": time.perf_counter() - wall}
        seconds[config]["cpu_s"] = cpu_now() - cpu
    out = []
    for s in scenarios:
        meta = s.metadata["sumo"]
        sumo = {**meta, "state": named[(meta["config"], meta["current_time"])]}
        out.append(replace(s, metadata={**s.metadata, "sumo": sumo}))
    return out, seconds


def start_gap(scenario, history) -> list[float]:
    """Distances [m] between SUMO's agents one step after the start and their logged positions there."""
    log, sim, k = scenario.agents, history.scenario.agents, scenario.current_index + 1
    n = log.num_agents
    both = log.valid[1:, k] & sim.valid[1:n, k]
    return np.hypot(sim.x[1:n, k] - log.x[1:, k], sim.y[1:n, k] - log.y[1:, k])[both].tolist()


def scores(rows: list[dict], mode: str) -> dict:
    return {"aggregation": AGGREGATIONS[mode], "scenarios": len(rows), **summarize(rows)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bench", default="runs/bench-suite/sumo-300", help="a built SUMO benchmark (read only)")
    parser.add_argument("--count", type=int, default=10, help="scenarios")
    parser.add_argument("--stride", type=int, default=30, help="take every k-th scenario of the benchmark")
    parser.add_argument("--rerun", type=int, default=3, help="scenarios also timed without a saved state")
    args = parser.parse_args()
    bench = load_benchmark(args.bench)
    source = bench.root / bench.items[0].path  # the folder of the shard and of networks/
    picked = []
    for k, scenario in enumerate(bench.scenarios(lambda err: print(f"skipped {err.path}: {err.reason}"))):
        if k % args.stride == 0:
            picked.append(scenario)
        if len(picked) == args.count:
            break
    facts_before = machine()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp) / "scenarios"
        scenarios, state_runs = save_states(picked, source, work)
        roots = (str(work),)
        simulate(scenarios[0], "log_replay", "idm", roots)  # compile the numba kernels
        wall = {m: [] for m in MODES}
        cpu = {m: [] for m in MODES}
        rows = {(p, m): [] for p in ("log_replay", "pdm_closed") for m in ("log", "sumo")}
        gaps = []
        per_scenario = []
        for k, scenario in enumerate(scenarios):
            for mode in MODES if k % 2 == 0 else MODES[::-1]:
                w, c, row, history = simulate(scenario, "log_replay", mode, roots)
                wall[mode].append(w)
                cpu[mode].append(c)
                if mode in ("log", "sumo"):
                    rows[("log_replay", mode)].append(row)
                if mode == "sumo":
                    gaps += start_gap(scenario, history)
            for mode in ("log", "sumo"):
                rows[("pdm_closed", mode)].append(simulate(scenario, "pdm_closed", mode, roots)[2])
            per_scenario.append(
                {
                    "scenario_id": scenario.scenario_id,
                    "current_time_s": scenario.metadata["sumo"]["current_time"],
                    "cpu_s": {m: cpu[m][-1] for m in MODES},
                    "wall_s": {m: wall[m][-1] for m in MODES},
                    "score": {f"{p} {AGGREGATIONS[m]}": rows[(p, m)][-1]["score"] for p, m in rows},
                }
            )
            print(f"{k + 1}/{len(scenarios)} cpu " + ", ".join(f"{m} {cpu[m][-1]:.2f} s" for m in MODES))
        rerun = []
        for scenario in picked[: args.rerun]:  # the benchmark's own metadata: no saved state
            w, c, _, _ = simulate(scenario, "log_replay", "sumo", (str(source.resolve()),))
            rerun.append(
                {"scenario_id": scenario.scenario_id, "current_time_s": scenario.metadata["sumo"]["current_time"]}
                | {"cpu_s": c, "wall_s": w}
            )
    sumo_part = np.array(cpu["sumo"]) - np.array(cpu["log"])
    report = {
        "benchmark": bench.provenance(),
        "scenarios": len(scenarios),
        "scenario_seconds": 15.0,
        "settings": {"planner": "log_replay", "replan_hz": 1.0, "tracker": "ilqr", "sumo_backend": backend()},
        "machine_before": facts_before,
        "time": {
            "cpu_s_median": {m: float(np.median(cpu[m])) for m in MODES},
            "cpu_s_mean": {m: float(np.mean(cpu[m])) for m in MODES},
            "wall_s_median": {m: float(np.median(wall[m])) for m in MODES},
            "sumo_part_cpu_s": {
                "median": float(np.median(sumo_part)),
                "mean": float(np.mean(sumo_part)),
                "max": float(np.max(sumo_part)),
            },
            "target_sumo_part_s": 1.0,
            "state_saving_one_off": state_runs,
            "without_saved_state": rerun,
        },
        "start_gap_m": {
            "agents": len(gaps),
            "median": float(np.median(gaps)),
            "p90": float(np.percentile(gaps, 90)),
            "max": float(np.max(gaps)),
        },
        "scores": {f"{p} {AGGREGATIONS[m]}": scores(r, m) for (p, m), r in rows.items()},
        "per_scenario": per_scenario,
        "machine_after": machine(),
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(report, indent=1) + "\n")
    t = report["time"]
    print(
        f"CPU s per scenario (median): log {t['cpu_s_median']['log']:.2f}, idm {t['cpu_s_median']['idm']:.2f}, "
        f"sumo {t['cpu_s_median']['sumo']:.2f}; SUMO part {t['sumo_part_cpu_s']['median']:.2f} s median, "
        f"{t['sumo_part_cpu_s']['max']:.2f} max ({backend()})"
    )
    for key, entry in report["scores"].items():
        print(
            f"{key}: score {entry['score']:.3f}, collision {entry['collision']:.3f}, progress {entry['progress']:.3f}"
        )
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()

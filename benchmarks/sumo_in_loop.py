"""SUMO in the loop (`gendrive eval --agents sumo`, CLS-R (SUMO)) against log replay and reactive IDM agents.

Usage:
    OMP_NUM_THREADS=1 python benchmarks/sumo_in_loop.py [--bench runs/bench-suite/sumo-300] [--count 10]
        [--stride 30] [--rerun 3]

Takes `--count` scenarios of a built SUMO benchmark (read-only), every `--stride`-th one so that they come from
different towns, and simulates each closed loop (1 Hz replanning, iLQR, as `gendrive eval`) for its 15 s:

* seconds per scenario on one core for log replay under `log`, `idm` and `sumo` agents, the last through each
  SUMO backend (`traci`: a `sumo` subprocess over a socket; `libsumo`: in-process, where it can be used), CPU time
  of this process plus that of the `sumo` process it ran, and wall time; the SUMO part is `sumo` minus `log`
  (starting SUMO from the saved state, the 150 lockstep steps, the conversion of its agents);
* whether both backends give the same tracks, and whether each gives the same tracks again on a second run (SUMO
  continuing a loaded state is not always reproducible: the second runs tell a backend difference from that);
* the benchmark was built before synth saved SUMO states, so the towns of the chosen scenarios are copied into a
  temporary folder and their states at the scenarios' current times saved there with synth's own options
  (`gendrive.data.synth.simulate.save_state_args`), one SUMO run per town, timed and reported apart; on `--rerun`
  of the scenarios the fallback without a state (the town simulated from its beginning to the scenario start) is
  timed too;
* how far the first simulated step is from the log: the gap between SUMO's agents and their logged positions one
  step after the start, with the ego replaying its log;
* the scores of log replay and PDM-Closed with SUMO's agents (CLS-R (SUMO), the default backend) next to the
  log's (CLS-NR) on the same scenarios.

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
from gendrive.sim.agents.sumo_link import libsumo_problem, resolve_backend
from gendrive.sim.bench import load_benchmark
from gendrive.sim.metrics import AGGREGATIONS, CLS_METRICS, MetricContext, run_metrics, scenario_score, summarize
from gendrive.sim.simulator import SimulationConfig, Simulator
from machine_facts import machine

OUT = Path(__file__).parent / "results" / "sumo_in_loop.json"
TRACK_FIELDS = ("ids", "x", "y", "heading", "vx", "vy", "valid")


def cpu_now() -> float:
    """CPU seconds of this process and of its finished children (the `sumo` processes)."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def simulate(
    scenario, planner: str, agents: str, roots: tuple[str, ...], backend: str = "auto"
) -> tuple[float, float, dict, object]:
    """Wall and CPU seconds of one closed-loop run, its score row and its history."""
    simulator = Simulator(SimulationConfig(agents=agents, sumo_roots=roots, sumo_backend=backend))
    policy = get_planner(planner)
    wall, cpu = time.perf_counter(), cpu_now()
    history = simulator.run(scenario, policy)
    wall, cpu = time.perf_counter() - wall, cpu_now() - cpu
    return wall, cpu, score_row(scenario, history), history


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


def score_row(scenario, history) -> dict:
    """The score row of a finished run."""
    scores = {name: r.score for name, r in run_metrics(MetricContext(history), list(CLS_METRICS)).items()}
    return {"scenario_id": scenario.scenario_id, **scores, "score": scenario_score(scores)}


def start_gap(scenario, history) -> list[float]:
    """Distances [m] between SUMO's agents one step after the start and their logged positions there."""
    log, sim, k = scenario.agents, history.scenario.agents, scenario.current_index + 1
    n = log.num_agents
    both = log.valid[1:, k] & sim.valid[1:n, k]
    return np.hypot(sim.x[1:n, k] - log.x[1:, k], sim.y[1:n, k] - log.y[1:, k])[both].tolist()


def same_tracks(a, b) -> bool:
    """Whether two runs' agent tracks are equal, array for array."""
    x, y = a.scenario.agents, b.scenario.agents
    return all(np.array_equal(getattr(x, f), getattr(y, f)) for f in TRACK_FIELDS)


def spread(values) -> dict:
    return {"median": float(np.median(values)), "mean": float(np.mean(values)), "max": float(np.max(values))}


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
        backends = ("traci", "libsumo") if not libsumo_problem() else ("traci",)
        modes = ("log", "idm", *(f"sumo-{b}" for b in backends))
        wall = {m: [] for m in modes}
        cpu = {m: [] for m in modes}
        rows = {(p, m): [] for p in ("log_replay", "pdm_closed") for m in ("log", "sumo")}
        gaps = []
        per_scenario = []
        for k, scenario in enumerate(scenarios):
            histories = {}
            for mode in modes if k % 2 == 0 else modes[::-1]:
                agents, _, backend = mode.partition("-")
                w, c, row, histories[mode] = simulate(scenario, "log_replay", agents, roots, backend or "auto")
                wall[mode].append(w)
                cpu[mode].append(c)
                if mode == "log":
                    rows[("log_replay", "log")].append(row)
            default = histories[f"sumo-{resolve_backend()}"]
            rows[("log_replay", "sumo")].append(score_row(scenario, default))
            gaps += start_gap(scenario, default)
            agree = {}
            if len(backends) == 2:
                agree["identical_tracks"] = same_tracks(histories["sumo-traci"], histories["sumo-libsumo"])
            for b in backends:  # a second run of each backend: does SUMO repeat itself?
                again = simulate(scenario, "log_replay", "sumo", roots, b)[3]
                agree[f"{b}_repeats_itself"] = same_tracks(histories[f"sumo-{b}"], again)
            for mode in ("log", "sumo"):
                rows[("pdm_closed", mode)].append(simulate(scenario, "pdm_closed", mode, roots)[2])
            per_scenario.append(
                {
                    "scenario_id": scenario.scenario_id,
                    "current_time_s": scenario.metadata["sumo"]["current_time"],
                    "cpu_s": {m: cpu[m][-1] for m in modes},
                    "wall_s": {m: wall[m][-1] for m in modes},
                    "backends": agree,
                    "score": {f"{p} {AGGREGATIONS[m]}": rows[(p, m)][-1]["score"] for p, m in rows},
                }
            )
            print(f"{k + 1}/{len(scenarios)} cpu " + ", ".join(f"{m} {cpu[m][-1]:.2f} s" for m in modes), agree)
        rerun = []
        for scenario in picked[: args.rerun]:  # the benchmark's own metadata: no saved state
            w, c, _, _ = simulate(scenario, "log_replay", "sumo", (str(source.resolve()),))
            rerun.append(
                {"scenario_id": scenario.scenario_id, "current_time_s": scenario.metadata["sumo"]["current_time"]}
                | {"cpu_s": c, "wall_s": w}
            )
    sumo_part = {b: np.array(cpu[f"sumo-{b}"]) - np.array(cpu["log"]) for b in backends}
    agreement = {key: sum(s["backends"][key] for s in per_scenario) for key in per_scenario[0]["backends"]}
    report = {
        "benchmark": bench.provenance(),
        "scenarios": len(scenarios),
        "scenario_seconds": 15.0,
        "settings": {"planner": "log_replay", "replan_hz": 1.0, "tracker": "ilqr", "sumo_backend": resolve_backend()},
        "backends": list(backends),
        "libsumo_problem": libsumo_problem(),
        "machine_before": facts_before,
        "time": {
            "cpu_s_median": {m: float(np.median(cpu[m])) for m in modes},
            "cpu_s_mean": {m: float(np.mean(cpu[m])) for m in modes},
            "wall_s_median": {m: float(np.median(wall[m])) for m in modes},
            "sumo_part_cpu_s": {b: spread(part) for b, part in sumo_part.items()},
            "sumo_part_traci_over_libsumo": (
                float(np.median(sumo_part["traci"]) / np.median(sumo_part["libsumo"])) if len(backends) == 2 else None
            ),
            "target_sumo_part_s": 1.0,
            "state_saving_one_off": state_runs,
            "without_saved_state": rerun,
        },
        "backend_agreement": {"scenarios": len(per_scenario), **agreement},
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
        "CPU s per scenario (median): "
        + ", ".join(f"{m} {v:.2f}" for m, v in t["cpu_s_median"].items())
        + "; SUMO part "
        + ", ".join(f"{b} {v['median']:.2f} s median, {v['max']:.2f} max" for b, v in t["sumo_part_cpu_s"].items())
    )
    print(f"backends: {report['backend_agreement']}")
    for key, entry in report["scores"].items():
        print(
            f"{key}: score {entry['score']:.3f}, collision {entry['collision']:.3f}, progress {entry['progress']:.3f}"
        )
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()

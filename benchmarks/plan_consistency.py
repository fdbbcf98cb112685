"""How much does the plan change from one replanning step to the next? Single sample against 16 + a selection rule.

Usage:
    python benchmarks/plan_consistency.py --checkpoint runs/ema-ckpts/step-00020000 --limit 36 \
        [--bench runs/bench-suite/sumo-300] [--variant single=1: --variant pdm=16:pdm ...]

Each variant (`NAME=SAMPLES:RULE`, RULE empty for one sample) drives the same scenarios of the benchmark (every
k-th, so that the nine scenario types stay balanced) closed loop as `gendrive eval` does (1 Hz replanning, iLQR
tracker, log agents). For every pair of consecutive plans, the new plan is compared with the previous one at the
same absolute times over their overlap (the previous plan's last 4 s): the mean and the largest distance between
the two rear-axle positions. Reported per variant: the median and 90th percentile of both over all replanning
steps, the share of steps whose plans part by more than 2 m anywhere, and the runs' comfort, drivable-area and
score means, so that a drop in comfort can be set against the plan switching it may come from.

Writes benchmarks/results/plan_consistency.json with the machine facts.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from gendrive.planning import get_planner
from gendrive.sim.bench import load_benchmark
from gendrive.sim.history import SimulationHistory
from gendrive.sim.metrics import CLS_METRICS, MetricContext, run_metrics, scenario_score
from gendrive.sim.simulator import SimulationConfig, Simulator
from machine_facts import machine

OUT = Path(__file__).parent / "results" / "plan_consistency.json"
PARTING_M = 2.0  # a step "switches" when the two plans part by more than this anywhere on their overlap


def plan_changes(history: SimulationHistory) -> tuple[np.ndarray, np.ndarray]:
    """(mean, max) distance [m] between each plan and the one before it over their common times, per step."""
    means, maxima = [], []
    for (_, old), (_, new) in zip(history.plans, history.plans[1:], strict=False):
        times = old.times[(old.times >= new.times[0]) & (old.times <= new.times[-1])]
        if len(times) < 2:
            continue
        (x_new, y_new, _, _), (x_old, y_old, _, _) = new.interpolate(times), old.interpolate(times)
        gap = np.hypot(x_new - x_old, y_new - y_old)
        means.append(gap.mean())
        maxima.append(gap.max())
    return np.asarray(means), np.asarray(maxima)


def run_variant(scenarios: list, checkpoint: str, samples: int, rule: str) -> dict:
    options = {"checkpoint": checkpoint, "samples": samples, "threads": 1}
    if rule:
        options["select"] = rule
    simulator = Simulator(SimulationConfig())
    planner = get_planner(
        "gendrive", **options
    )  # one model per variant, re-initialised per scenario (as `gendrive eval`)
    means, maxima, rows = [], [], []
    for k, scenario in enumerate(scenarios):
        history = simulator.run(scenario, planner)
        mean, largest = plan_changes(history)
        means.append(mean)
        maxima.append(largest)
        scores = {name: r.score for name, r in run_metrics(MetricContext(history), list(CLS_METRICS)).items()}
        rows.append({"scenario_id": scenario.scenario_id, "score": scenario_score(scores), **scores})
        print(f"{samples}:{rule or '-'} {k + 1}/{len(scenarios)} score {rows[-1]['score']:.2f}", flush=True)
    mean, largest = np.concatenate(means), np.concatenate(maxima)
    return {
        "samples": samples,
        "rule": rule or None,
        "replanning_steps": len(mean),
        "mean_gap_m": {"median": float(np.median(mean)), "p90": float(np.percentile(mean, 90))},
        "max_gap_m": {"median": float(np.median(largest)), "p90": float(np.percentile(largest, 90))},
        f"share_parting_over_{PARTING_M:g}_m": float((largest > PARTING_M).mean()),
        "score": float(np.mean([r["score"] for r in rows])),
        "ego_is_comfortable": float(np.mean([r["ego_is_comfortable"] for r in rows])),
        "drivable_area_compliance": float(np.mean([r["drivable_area_compliance"] for r in rows])),
        "per_scenario": rows,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--bench", default="runs/bench-suite/sumo-300", help="a built benchmark (read only)")
    parser.add_argument("--limit", type=int, default=36, help="scenarios, spread evenly over the benchmark")
    parser.add_argument("--variant", action="append", help="NAME=SAMPLES:RULE (default: single=1: and pdm=16:pdm)")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    variants = {}
    for spec in args.variant or ["single=1:", "pdm=16:pdm"]:
        name, _, rest = spec.partition("=")
        samples, _, rule = rest.partition(":")
        variants[name] = (int(samples), rule)
    bench = load_benchmark(args.bench)
    everything = list(bench.scenarios(lambda err: print(f"skipped {err.path}: {err.reason}")))
    step = max(len(everything) // args.limit, 1)
    scenarios = everything[::step][: args.limit]
    facts_before = machine()
    results = {name: run_variant(scenarios, args.checkpoint, s, r) for name, (s, r) in variants.items()}
    report = {
        "command": "python benchmarks/plan_consistency.py "
        + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if k not in ("variant", "out"))
        + "".join(f" --variant {name}={s}:{r}" for name, (s, r) in variants.items()),
        "benchmark": bench.provenance(),
        "scenarios": len(scenarios),
        "variants": {name: f"{s}:{r}" for name, (s, r) in variants.items()},
        "machine_before": facts_before,
        "machine_after": machine(),
        "results": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1) + "\n")
    for name, r in results.items():
        print(
            f"{name}: plan gap median {r['mean_gap_m']['median']:.2f} m (max {r['max_gap_m']['median']:.2f} m), "
            f"parting > {PARTING_M:g} m {r[f'share_parting_over_{PARTING_M:g}_m']:.2f}, "
            f"comfort {r['ego_is_comfortable']:.2f}, score {r['score']:.3f}"
        )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

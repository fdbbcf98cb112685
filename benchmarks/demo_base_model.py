"""The demo's own base model under other training settings: the demo's first stages only, for the README.

Runs `gendrive demo`'s stages up to its "Gen-Drive single" evaluation (synthesis of the training and held-out
towns, cache, training, closed-loop evaluation of one sample per plan on the 50 held-out scenarios) into `--out`,
with the demo's defaults and the training settings given here, through the demo's own stage runner: a later
`gendrive demo --out OUT` with the same settings reuses these stages. Writes (or extends)
benchmarks/results/demo_base_model.json: per run the settings, the stage timings and the held-out score.

Usage:
    python benchmarks/demo_base_model.py --out runs/demo-base
    python benchmarks/demo_base_model.py --out runs/demo-perturb --perturb 0.5
    python benchmarks/demo_base_model.py --out runs/demo-perturb-ema --perturb 0.5 --ema 0.999
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path

import torch
from rich.console import Console

from gendrive.demo import DemoConfig, DemoPaths
from gendrive.demo.pipeline import build_stages, machine_facts
from gendrive.demo.stages import StageRunner

RESULT = Path(__file__).parent / "results" / "demo_base_model.json"
STAGES = ("synth-train", "synth-eval", "cache", "train", "eval-gendrive_single")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True)
    parser.add_argument("--perturb", type=float, default=0.0)
    parser.add_argument("--ema", type=float, default=0.0)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    config = DemoConfig(
        out=args.out, perturb=args.perturb, ema=args.ema, workers=args.workers, pretrained="", pref_model="trained"
    )
    torch.set_num_threads(config.threads)
    paths = DemoPaths(Path(args.out))
    paths.out.mkdir(parents=True, exist_ok=True)
    start = machine_facts()
    runner = StageRunner(paths.out, False, Console())
    stages = [stage for stage in build_stages(config, paths) if stage.name in STAGES]
    planned = runner.plan(stages)
    timings = [asdict(runner.run(stage, i, len(planned))) for i, (stage, _) in enumerate(planned, 1)]
    summary = json.loads((paths.evaluation("gendrive_single") / "summary.json").read_text())
    keys = ("scenarios_given", "scenarios_scored", "score", "collision", "progress", "drivable_area_compliance", "ci")
    run = {
        "command": "python benchmarks/demo_base_model.py "
        f"--out {args.out} --perturb {args.perturb} --ema {args.ema} --workers {args.workers}",
        "settings": {"perturb": args.perturb, "ema": args.ema, "train_steps": config.train_steps},
        "machine_start": start,
        "machine_end": machine_facts(),
        "stages": timings,
        "train_seconds": sum(t["seconds"] for t in timings if t["stage"] == "train"),
        "gendrive_single": {k: summary[k] for k in keys if k in summary},
    }
    previous = json.loads(RESULT.read_text()) if RESULT.exists() else {"runs": {}}
    previous["runs"][args.out] = run
    RESULT.write_text(json.dumps(previous, indent=2) + "\n")
    print(json.dumps(run["gendrive_single"]))


if __name__ == "__main__":
    main()

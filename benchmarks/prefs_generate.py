"""Throughput of preference-data generation (`gendrive prefs`): scenes/s and pairs/s per core, demo-size model.

    python benchmarks/prefs_generate.py                                   # synthesise, cache, train 50 steps
    python benchmarks/prefs_generate.py --checkpoint runs/demo/train --cache runs/demo/cache --scenes 32

Without `--cache`, SUMO scenarios are synthesised (seed 31) and cached at the small feature sizes; without
`--checkpoint`, the small (demo-size) model is trained on that cache for `--train-steps` steps (50: enough to time
generation; a model that young ignores its input, its 32 samples are one plan and the discrepancy filter drops
every pair, so time the filters and judges with `--train-steps 400` or a trained checkpoint). Then, with
one worker process (one core): K-means anchors (k = 32) from the cache's train split; `generate` of `--scenes`
scenes of its val split (32 guided samples each: scale 1, 5 iterations, every noise level), the same scenes
unguided (scale 0) for reference; `pairs` (50 per scene); the `rules` and `pdm` judges; and `generate` again with
each of `--workers` > 1 processes. Every stage's wall time and the CPU time of this process and its children
are recorded, so that figures per core can be told from the load of a shared machine (load averages included).
Writes `benchmarks/results/prefs_generate.json`.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from gendrive.data.synth import SynthConfig, synthesize
from gendrive.features.cache import CacheOptions, build_cache
from gendrive.features.spec import SMALL
from gendrive.prefs.anchors import compute_anchors
from gendrive.prefs.generate import GenerateConfig, GuidanceConfig, run_generate
from gendrive.prefs.info import store_summary
from gendrive.prefs.judging import run_judge
from gendrive.prefs.pairs import PairConfig, run_pairs
from gendrive.train.args import TrainArgs
from gendrive.train.base import train
from gendrive.train.preference_store import PreferenceStore

RESULTS = Path(__file__).resolve().parent / "results"


def cpu_seconds() -> float:
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def timed(fn: Callable[[], Any]) -> tuple[Any, dict[str, float]]:
    """fn()'s result and its wall and CPU seconds, with the load averages before and after."""
    load, cpu, wall = os.getloadavg(), cpu_seconds(), time.perf_counter()
    result = fn()
    times = {"wall_s": time.perf_counter() - wall, "cpu_s": cpu_seconds() - cpu}
    return result, {**times, "load_before": load[0], "load_after": os.getloadavg()[0]}


def prepare(tmp: Path, args: argparse.Namespace) -> tuple[Path, Path, dict]:
    """The cache and checkpoint to measure with (synthesised, cached and trained when not given)."""
    made: dict[str, Any] = {}
    cache = args.cache
    if cache is None:
        report, made["synth"] = timed(
            lambda: synthesize(tmp / "data", args.synth, seed=31, workers=1, config=SynthConfig(scenarios_per_run=30))
        )
        options = CacheOptions(config=SMALL, config_name="small", stride=1.0, val_fraction=0.3)
        _, made["cache"] = timed(lambda: build_cache(tmp / "data", tmp / "cache", options))
        made["synth"]["scenarios"] = report.written
        cache = tmp / "cache"
    checkpoint = args.checkpoint
    if checkpoint is None:
        run = TrainArgs(data=str(cache), out=str(tmp / "train"), config="small", max_steps=args.train_steps,
                        val_every=0, val_batches=1, log_every=10, progress=False)  # fmt: skip
        _, made["train"] = timed(lambda: train(run))
        made["train"]["steps"] = args.train_steps
        checkpoint = tmp / "train"
    return Path(cache), Path(checkpoint), made


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, help="a generator run or checkpoint (default: train one)")
    parser.add_argument("--cache", type=Path, help="a sample cache at the model's sizes (default: synthesise one)")
    parser.add_argument("--scenes", type=int, default=16, help="scenes generated per measurement")
    parser.add_argument("--pairs", type=int, default=50, help="pairs drawn per scene")
    parser.add_argument("--synth", type=int, default=60, help="SUMO scenarios to synthesise without --cache")
    parser.add_argument("--train-steps", type=int, default=50, help="training steps without --checkpoint")
    parser.add_argument("--workers", type=int, nargs="*", default=[2], help="pool sizes measured besides 1")
    parser.add_argument("--out", type=Path, default=RESULTS / "prefs_generate.json")
    args = parser.parse_args()
    torch.set_num_threads(1)
    os.environ["GENDRIVE_BENCH_DIR"] = tempfile.mkdtemp()  # no benchmark ids on a measuring machine
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        cache, checkpoint, made = prepare(tmp, args)
        anchors, made["anchors"] = timed(lambda: compute_anchors(cache, "train", k=32, seed=0))
        guided = GenerateConfig(str(cache), "val", str(checkpoint), GuidanceConfig(1.0, 5), seed=0, scenes=args.scenes)
        unguided = GenerateConfig(
            str(cache), "val", str(checkpoint), GuidanceConfig(0.0, 1), seed=0, scenes=args.scenes
        )
        stages: dict[str, Any] = {}
        gen, stages["generate"] = timed(lambda: run_generate(guided, tmp / "store", anchors, workers=1))
        ref, stages["generate_unguided"] = timed(lambda: run_generate(unguided, tmp / "unguided", anchors, workers=1))
        with PreferenceStore.open(tmp / "store") as store:
            pairs, stages["pairs"] = timed(lambda: run_pairs(store, PairConfig(pairs=args.pairs), workers=1))
            rules, stages["judge_rules"] = timed(lambda: run_judge(store, "rules", {"tie_margin": 0.05}, workers=1))
            pdm, stages["judge_pdm"] = timed(lambda: run_judge(store, "pdm", {"tie_margin": 0.05}, workers=1))
            info = store_summary(store)
        pools = {}
        for w in args.workers:
            summary, pools[w] = timed(lambda w=w: run_generate(guided, tmp / f"store-j{w}", anchors, workers=w))
            pools[w]["scenes_per_s"] = summary["done"] / pools[w]["wall_s"]
    scenes, drawn, judged = gen["done"], info["pairs"], rules["pairs"]
    per_core = {
        "generate_scenes_per_s": scenes / stages["generate"]["wall_s"],
        "generate_scenes_per_cpu_s": scenes / stages["generate"]["cpu_s"],
        "generate_unguided_scenes_per_s": scenes / stages["generate_unguided"]["wall_s"],
        "pairs_drawn_and_filtered_per_s": drawn / stages["pairs"]["wall_s"],
        "judge_rules_pairs_per_s": judged / stages["judge_rules"]["wall_s"] if judged else None,
        "judge_pdm_pairs_per_s": judged / stages["judge_pdm"]["wall_s"] if judged else None,
        "end_to_end_pairs_per_s": drawn / sum(stages[s]["wall_s"] for s in ("generate", "pairs", "judge_rules")),
    }
    result = {
        "benchmark": "prefs_generate",
        "command": " ".join(["python", "benchmarks/prefs_generate.py", *sys.argv[1:]]),
        "arguments": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        "model": "small (the demo's size)" + ("" if args.checkpoint else f", trained {args.train_steps} steps here"),
        "checkpoint": str(args.checkpoint) if args.checkpoint else None,
        "cache": str(args.cache) if args.cache else f"{made['synth']['scenarios']} SUMO scenarios (seed 31), small",
        "scenes": scenes,
        "samples_per_scene": len(anchors),
        "pairs_per_scene": args.pairs,
        "per_core": per_core,
        "pools": pools,
        "stages": stages,
        "preparation": made,
        "generation_guided": gen["stats_mean"],
        "generation_unguided": ref["stats_mean"],
        "anchor_spread_m": gen["anchor_spread"],
        "pairs_by_step": info["pairs_by_step"],
        "stage_summaries": {"pairs": pairs, "judge_rules": rules, "judge_pdm": pdm},
        "labels": info["labels"],
        "agreement_rules_pdm": info["agreement"].get("rules/auto", {}).get("pdm/auto"),
        "machine": {
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "torch": torch.__version__,
            "torch_threads": torch.get_num_threads(),
        },
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({"per_core": per_core, "pools": pools}, indent=2))


if __name__ == "__main__":
    main()

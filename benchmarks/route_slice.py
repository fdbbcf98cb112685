"""How well a sample's R route polylines cover the ego's way ahead: the `driven` route order against the older
`lanes` order, at R = 8 (the small / demo config) and R = 30 (the paper's), on SUMO scenarios.

Usage:
    gendrive data synth --out /tmp/routecheck --scenarios 100 --seed 77 --per-run 25 -j 1
    python benchmarks/route_slice.py --data /tmp/routecheck [--repeats 3]

Each (R, order) is cached with `build_cache` as the demo caches (small sizes, 0.5 s stride, 10 % val, one worker
inline) and measured on every cached sample (both splits, decoded as training reads them):

* `behind_share`: the share of the valid route pieces lying wholly behind the ego (every point at x < 0 in the
  ego frame); `behind_near_share` counts only those within 30 m of the ego (pieces it has passed or its neighbour
  lanes' pieces beside and behind it, not the route winding back after two turns far ahead);
* `turning_miss_share`: among turning samples (the ego's logged 5 s end point valid and its heading 5 s on more
  than 30 degrees from now), the share whose end point is more than 3 m from every route point given;
  `miss_share` the same over every sample with a valid end point (misses of one lane width are lane changes:
  the `driven` sequence, like the planners' centreline, never changes lanes), `miss_over_10m_share` with 10 m;
* `route_pieces_mean`: valid route pieces per sample;
* `fallback_share` (driven only): samples where no route lane matches the ego, so the `lanes` order is used;
* `cache_cpu_s`: CPU seconds of the cache build, the median of `--repeats` builds, and per R the ratio driven / lanes.

Writes benchmarks/results/route_slice.json with machine facts and the load average.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from gendrive.data.shards import dataset_shards, read_shard
from gendrive.features import SMALL, FeatureConfig, FutureFeature, MapFeature, SampleBuilder, ego_frame
from gendrive.features.cache import CacheOptions, build_cache
from gendrive.features.dataset import CachedSamples
from machine_facts import machine

ROOT = Path(__file__).resolve().parents[1]
TURN = np.deg2rad(30.0)  # [rad] heading change over 5 s that makes a sample a turning one
MISS = 3.0  # [m]
NEAR = 30.0  # [m], a piece behind the ego this near is one it has passed, not the route winding back after turns
STRIDE = 0.5  # [s], the demo's cache stride


def cached(data: Path, out: Path, config: FeatureConfig) -> tuple[dict[str, np.ndarray], float]:
    """Every sample of a fresh cache of `data` (both splits, decoded) and the CPU seconds the build took."""
    options = CacheOptions(config=config, config_name="small", stride=STRIDE, val_fraction=0.1)
    start = time.process_time()
    build_cache(data, out, options, workers=1)
    seconds = time.process_time() - start
    parts = [CachedSamples(out, split) for split in ("train", "val")]
    batches = [p.read(np.arange(len(p))) for p in parts if len(p)]
    keys = ("route_points", "route_valid", "future", "future_valid")
    return {k: np.concatenate([np.asarray(b[k]) for b in batches]) for k in keys}, seconds


def coverage(samples: dict[str, np.ndarray]) -> dict:
    """The route figures of the module docstring over (B, ...) samples."""
    pts, valid = samples["route_points"], samples["route_valid"]  # (B, R, N_p, 3), (B, R, N_p)
    piece = valid.any(axis=-1)  # (B, R)
    behind = np.all(np.where(valid, pts[..., MapFeature.X] < 0, True), axis=-1) & piece
    reach = np.where(valid, np.linalg.norm(pts[..., :2], axis=-1), np.inf).min(axis=-1)  # (B, R) [m]
    end_valid = samples["future_valid"][:, 0, -1]
    end = samples["future"][:, 0, -1]  # the ego's state 5 s on
    gap = np.linalg.norm(pts[..., :2] - end[:, None, None, :2], axis=-1)
    nearest = np.where(valid, gap, np.inf).reshape(len(pts), -1).min(axis=1)
    turning = end_valid & (np.abs(end[:, FutureFeature.HEADING]) > TURN)
    return {
        "samples": len(pts),
        "turning_samples": int(turning.sum()),
        "route_pieces_mean": float(piece.sum(axis=1).mean()),
        "behind_share": float(behind.sum() / max(piece.sum(), 1)),
        "behind_near_share": float((behind & (reach < NEAR)).sum() / max(piece.sum(), 1)),
        "turning_miss_share": float((nearest[turning] > MISS).mean()),
        "miss_share": float((nearest[end_valid] > MISS).mean()),
        "miss_over_10m_share": float((nearest[end_valid] > 10.0).mean()),
    }


def fallback_share(data: Path, config: FeatureConfig) -> float:
    """The share of the cache's sample steps at which no route lane matches the ego."""
    starts = []
    for shard in dataset_shards(data):
        for scenario in read_shard(shard):
            builder = SampleBuilder(scenario, config)
            starts.append(builder.route.starting_lanes(ego_frame(scenario, builder.valid_steps(STRIDE))))
    return float((np.concatenate(starts) < 0).mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="a converted SUMO dataset (gendrive data synth)")
    parser.add_argument("--repeats", type=int, default=3, help="cache builds per setting (median CPU time)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "route_slice.json")
    args = parser.parse_args()
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for count in (8, 30):
            for order in ("lanes", "driven"):
                config = replace(SMALL, num_route_polylines=count, route_order=order)
                seconds = []
                for k in range(args.repeats):
                    samples, cpu = cached(args.data, Path(tmp) / f"{count}-{order}-{k}", config)
                    seconds.append(cpu)
                row = {**coverage(samples), "cache_cpu_s": float(np.median(seconds)), "cache_cpu_s_all": seconds}
                if order == "driven":
                    row["fallback_share"] = fallback_share(args.data, config)
                results[f"R{count}_{order}"] = row
                print(f"R = {count:2d} {order:6s}", json.dumps(row))
            results[f"R{count}_cache_cpu_ratio_driven_over_lanes"] = (
                results[f"R{count}_driven"]["cache_cpu_s"] / results[f"R{count}_lanes"]["cache_cpu_s"]
            )
    record = {
        "benchmark": "route_slice",
        "command": f"python benchmarks/route_slice.py --data {args.data} --repeats {args.repeats}",
        "data_command": "gendrive data synth --out /tmp/routecheck --scenarios 100 --seed 77 --per-run 25 -j 1",
        "settings": {
            "data": str(args.data),
            "config": "small, R varied",
            "stride_s": STRIDE,
            "turn_deg": float(np.rad2deg(TURN)),
            "miss_m": MISS,
            "near_m": NEAR,
        },
        "results": results,
        "machine": machine(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

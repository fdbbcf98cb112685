"""Benchmark: raw files -> converted shards -> cached samples, on the real data in ../shared/data.

Measures the wall and CPU time of `convert` and `build_cache` (one worker, inline, so the CPU time is all in this
process and the rate per CPU second is the rate per core; `--repeat` runs with the median reported, since the CPU
time still grows when other jobs share the cores' caches and hyper-threads), the time each reader takes per
scenario (`--repeat` passes, the best kept: the readers are the largest cost), the same pipeline run on each data
folder alone (one format each: its end-to-end rate per core), the stored bytes per sample at paper sizes
(computed and on disk), and the precision the cache's storage dtypes lose (every cached sample decoded and
compared with `SampleBuilder.build` of the same scenario and step).

    python benchmarks/convert_and_cache.py                      # writes benchmarks/results/convert_and_cache.json
    python benchmarks/convert_and_cache.py --data DIR --workers 2 --out /tmp/bench
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from gendrive.data import ReadError, discover
from gendrive.data.convert import convert
from gendrive.data.reader import read_item
from gendrive.data.shards import dataset_shards, read_shard, shard_row
from gendrive.features import AgentFeature, MapFeature, SampleBuilder
from gendrive.features.cache import CONFIGS, CacheOptions, build_cache
from gendrive.features.codec import polyline_unit
from gendrive.features.dataset import CachedSamples
from gendrive.geometry import wrap_angle
from machine_facts import machine

ROOT = Path(__file__).resolve().parents[1]


def cpu_seconds() -> float:
    """CPU time of this process and of its finished children (worker processes) [s]."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def timed(fn, *args, **kwargs):
    """(result, wall seconds, CPU seconds of this process and its workers)."""
    wall, cpu = time.perf_counter(), cpu_seconds()
    result = fn(*args, **kwargs)
    return result, time.perf_counter() - wall, cpu_seconds() - cpu


def precision(converted: Path, cache: Path, config) -> dict:
    """Largest decoding error per key / channel over every cached sample."""
    scenarios = {s.scenario_id: s for shard in dataset_shards(converted) for s in read_shard(shard)}
    errors: dict[str, float] = {}

    def track(name: str, value: np.ndarray) -> None:
        if value.size:
            errors[name] = max(errors.get(name, 0.0), float(np.max(value)))

    for split in ("train", "val"):
        ds = CachedSamples(cache, split)
        if not len(ds):
            continue
        batch = ds.read(np.arange(len(ds)))
        builders: dict[str, SampleBuilder] = {}
        for i in range(len(ds)):
            info = ds.sample_info(i)
            sid = info["scenario_id"]
            builder = builders.setdefault(sid, SampleBuilder(scenarios[sid], config))
            ref = builder.build(info["step"])
            got = {k: v[i] for k, v in batch.items()}
            for key in ("agents_valid", "agents_type", "map_valid", "map_type", "map_signal", "route_valid"):
                assert np.array_equal(got[key], ref[key]), key
            for key in ("future", "future_valid", "frame"):
                assert np.array_equal(got[key], ref[key]), key
            a, r = got["agents"], ref["agents"]
            xy = [AgentFeature.X, AgentFeature.Y]
            track("agents_xy_abs_m", np.abs(a[..., xy] - r[..., xy]))
            track("agents_xy_rel", np.abs(a[..., xy] - r[..., xy]) / np.maximum(np.abs(r[..., xy]), 1.0))
            track("agents_heading_rad", np.abs(wrap_angle(a[..., AgentFeature.HEADING] - r[..., AgentFeature.HEADING])))
            v = [AgentFeature.VX, AgentFeature.VY]
            track("agents_velocity_abs_mps", np.abs(a[..., v] - r[..., v]))
            track("agents_size_abs_m", np.abs(a[..., 5:] - r[..., 5:]))
            for key in ("map_points", "route_points"):
                d = got[key] - ref[key]
                track(f"{key}_xy_abs_m", np.abs(d[..., [MapFeature.X, MapFeature.Y]]))
                track(f"{key}_heading_rad", np.abs(wrap_angle(d[..., MapFeature.HEADING])))
            track("map_speed_limit_abs_mps", np.abs(got["map_speed_limit"] - ref["map_speed_limit"]))
    errors["exact"] = "agents_valid/type, map_valid/type/signal, route_valid, future, future_valid, frame"
    errors["polyline_unit_m"] = polyline_unit(config)
    return errors


def reader_rates(data: Path, passes: int) -> dict:
    """Per format: items, scenarios and CPU milliseconds per scenario to read (the reader alone) and to encode a
    shard row, the best of `passes` passes over the data (each format's total; the least disturbed by other jobs)."""
    best: dict[str, dict] = {}
    for _ in range(passes):
        rates: dict[str, dict] = {}
        for path, source in discover(data).items:
            rate = rates.setdefault(source.name, {"items": 0, "scenarios": 0, "read_s": 0.0, "encode_s": 0.0})
            start = time.process_time()
            scenarios = []
            with contextlib.suppress(ReadError):
                scenarios.extend(read_item(path, source))
            rate["read_s"] += time.process_time() - start
            start = time.process_time()
            for s in scenarios:
                shard_row(s)
            rate["encode_s"] += time.process_time() - start
            rate["items"] += 1
            rate["scenarios"] += len(scenarios)
        for name, rate in rates.items():
            if name not in best or rate["read_s"] + rate["encode_s"] < best[name]["read_s"] + best[name]["encode_s"]:
                best[name] = rate
    for rate in best.values():
        n = max(rate["scenarios"], 1)
        rate["read_ms_per_scenario"] = 1e3 * rate["read_s"] / n
        rate["encode_ms_per_scenario"] = 1e3 * rate["encode_s"] / n
    return best


def pipeline_by_folder(data: Path, work: Path, options: CacheOptions) -> dict:
    """Per top-level folder of `data` (one format each here): raw files -> cached samples on their own, one worker
    (one run each).

        The CPU time of `convert` plus `build_cache` of that folder alone, so each format's end-to-end rate per core
        (it includes the per-run costs: discovery, manifests, the first call of each library)."""
    out = {}
    for folder in sorted(p for p in data.iterdir() if p.is_dir()):
        converted, cache = work / f"converted-{folder.name}", work / f"cache-{folder.name}"
        summary, _, convert_cpu = timed(convert, [folder], converted, workers=1)
        cached, _, cache_cpu = timed(build_cache, converted, cache, options, workers=1)
        out[folder.name] = {
            "scenarios_read": summary.scenarios_read,
            "samples": sum(cached.samples.values()),
            "convert_cpu_ms_per_scenario": 1e3 * convert_cpu / max(summary.scenarios_read, 1),
            "cache_cpu_ms_per_scenario": 1e3 * cache_cpu / max(summary.scenarios_read, 1),
            "scenarios_per_cpu_s": summary.scenarios_read / (convert_cpu + cache_cpu),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    parser.add_argument("--out", type=Path, default=None, help="work folder (default: a temporary one)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--config", default="paper", choices=sorted(CONFIGS))
    parser.add_argument("--stride", type=float, default=1.0)
    parser.add_argument("--repeat", type=int, default=3, help="runs of the whole pipeline; the median is reported")
    parser.add_argument("--result", type=Path, default=ROOT / "benchmarks" / "results" / "convert_and_cache.json")
    args = parser.parse_args()
    work = args.out or Path(tempfile.mkdtemp(prefix="gendrive-bench-"))
    if work.exists() and any(work.iterdir()):
        raise SystemExit(f"{work} is not empty; give an empty --out")
    config = CONFIGS[args.config]
    options = CacheOptions(config=config, config_name=args.config, stride=args.stride)
    before = machine()

    runs = []  # the CPU time of other jobs on the shared cores varies from run to run: repeat, keep the median
    for k in range(args.repeat):
        converted, cache = work / f"run-{k}" / "converted", work / f"run-{k}" / "cache"
        summary, convert_wall, convert_cpu = timed(convert, [args.data], converted, workers=args.workers)
        cached, cache_wall, cache_cpu = timed(build_cache, converted, cache, options, workers=args.workers)
        rate = summary.scenarios_read / (convert_cpu + cache_cpu)
        runs.append((rate, converted, cache, summary, cached, convert_wall, convert_cpu, cache_wall, cache_cpu))
        print(f"run {k}: {rate:.1f} scenarios per CPU-second, load average {os.getloadavg()[0]:.2f}")
    rates = sorted(run[0] for run in runs)
    median = sorted(runs, key=lambda run: run[0])[(len(runs) - 1) // 2]
    _, converted, cache, summary, cached, convert_wall, convert_cpu, cache_wall, cache_cpu = median
    samples = sum(cached.samples.values())
    on_disk = sum(f.stat().st_size for split in ("train", "val") for f in (cache / split).glob("*.npy"))
    wall = convert_wall + cache_wall
    result = {
        "command": f"python benchmarks/convert_and_cache.py --workers {args.workers} --config {args.config} "
        f"--stride {args.stride} --repeat {args.repeat}",
        "data": str(args.data),
        "machine_before": before,
        "machine_after": machine(),
        "workers": args.workers,
        "config": args.config,
        "stride_s": args.stride,
        "convert": {
            "summary": summary.line(),
            "ignored_files": len(summary.ignored),
            "shards": summary.shards,
            "wall_s": convert_wall,
            "cpu_s": convert_cpu,
        },
        "cache": {"summary": cached.line(), "wall_s": cache_wall, "cpu_s": cache_cpu},
        "scenarios_read": summary.scenarios_read,
        "scenarios_per_cpu_s": summary.scenarios_read / (convert_cpu + cache_cpu),
        "scenarios_per_cpu_s_runs": rates,
        "scenarios_per_wall_s_per_worker": summary.scenarios_read / wall / args.workers,
        "samples": samples,
        "cache_cpu_ms_per_scenario": 1e3 * cache_cpu / max(summary.scenarios_written, 1),
        "cache_cpu_ms_per_sample": 1e3 * cache_cpu / max(samples, 1),
        "readers_by_format": reader_rates(args.data, args.repeat),
        "pipeline_by_folder": pipeline_by_folder(args.data, work, options),
        "bytes_per_sample_stored": cached.bytes_per_sample,
        "bytes_per_sample_on_disk": on_disk / max(samples, 1),
        "precision_max_abs_error": precision(converted, cache, config),
    }
    args.result.parent.mkdir(parents=True, exist_ok=True)
    args.result.write_text(json.dumps(result, indent=2) + "\n")
    keys = ("scenarios_per_cpu_s", "scenarios_per_wall_s_per_worker", "samples", "bytes_per_sample_stored")
    print(json.dumps({k: result[k] for k in keys}))
    print(f"{summary.line()}\n{cached.line()}\nwrote {args.result} (work folder {work})")


if __name__ == "__main__":
    main()

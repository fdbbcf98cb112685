"""Read speed of the nuPlan `.db` and OpenScene readers on a fixture of realistic size.

No real nuPlan file is available, so the script builds one with the schema-fixture builder of the tests
(tests/data/nuplan_fixtures.py): a 20 Hz log of 3 minutes with ~100 tracks in a 12 x 12 grid town (1.65 km x
1.65 km, ~18k map features, stored in WGS 84 like the real maps), its 2 Hz OpenScene pickle, and times each stage
(best of `--repeat` runs, one process, one core). Writes benchmarks/results/nuplan_read.json.

    python benchmarks/nuplan_read.py [--repeat 3] [--out benchmarks/results/nuplan_read.json]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from gendrive.data.sources.nuplan import NuPlanConfig, read_nuplan_log, read_openscene_log
from gendrive.data.sources.nuplan.db import read_log
from gendrive.data.sources.nuplan.map import _load_cached, load_city_map

ROOT = Path(__file__).resolve().parents[1]


def _builder():
    spec = importlib.util.spec_from_file_location("nuplan_fixtures", ROOT / "tests" / "data" / "nuplan_fixtures.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["nuplan_fixtures"] = module
    spec.loader.exec_module(module)
    return module


def best(fn, repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        _load_cached.cache_clear()
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return min(times), out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "nuplan_read.json")
    args = parser.parse_args()
    nf = _builder()
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        world = nf.build_world(nx=12, ny=12, block=150.0)
        spec = nf.LogSpec(
            duration_s=180.0,
            ego_block=(5, 5),
            agent_blocks=tuple((i, j) for i in range(4, 7) for j in range(4, 7)),
            num_vehicles=80,
            num_pedestrians=15,
            num_static=5,
            tags=tuple((float(t), "on_intersection") for t in range(5, 170, 10)),
            sensor_range=150.0,
            seed=0,
        )
        ds = nf.make_dataset(Path(tmp), world, spec)
        build_s = time.perf_counter() - start
        log = ds.log
        t_db, parsed = best(lambda: read_log(ds.db), args.repeat)
        t_map, city = best(lambda: load_city_map(ds.gpkg), args.repeat)
        # whole logs, map loading included (the cache is cleared before each run)
        t_tags, tagged = best(lambda: list(read_nuplan_log(ds.db)), args.repeat)
        t_stride, strided = best(lambda: list(read_nuplan_log(ds.db, NuPlanConfig(stride_s=1.0))), args.repeat)
        t_os, opens = best(lambda: list(read_openscene_log(ds.pkl)), args.repeat)
        sizes = {
            "db_mb": round(ds.db.stat().st_size / 1e6, 2),
            "gpkg_mb": round(ds.gpkg.stat().st_size / 1e6, 2),
            "pkl_mb": round(ds.pkl.stat().st_size / 1e6, 2),
        }
        per = lambda t, n: round(1000 * (t - t_db - t_map) / n, 1)  # noqa: E731
        result = {
            "fixture": {
                "log_duration_s": spec.duration_s,
                "lidar_pc_frames": len(log.times_us),
                "tracks": len(log.track_tokens),
                "boxes": len(log.box_frame),
                "boxes_per_frame": round(len(log.box_frame) / len(log.times_us), 1),
                "traffic_light_rows": len(log.light_frame),
                "map_extent_km": round(11 * 150.0 / 1000, 2),
                "map_features": int(sum(len(v) for v in world.features.values())),
                "city_lanes_and_connectors": len(city.lanes),
                **sizes,
                "build_s": round(build_s, 1),
            },
            "read_db_s": round(t_db, 3),
            "load_map_s": round(t_map, 3),
            "nuplan_at_tags": {
                "scenarios": len(tagged),
                "total_s": round(t_tags, 3),
                "ms_per_scenario_after_loading": per(t_tags, len(tagged)),
            },
            "nuplan_stride_1s": {
                "scenarios": len(strided),
                "total_s": round(t_stride, 3),
                "scenarios_per_s": round(len(strided) / t_stride, 1),
                "ms_per_scenario_after_loading": per(t_stride, len(strided)),
            },
            "openscene_stride_1s": {
                "scenarios": len(opens),
                "total_s": round(t_os, 3),
                "scenarios_per_s": round(len(opens) / t_os, 1),
            },
            "scenario_example": {
                "agents": int(strided[len(strided) // 2].num_agents),
                "steps": int(strided[0].num_steps),
                "map": strided[len(strided) // 2].map.counts(),
                "mean_agents": float(np.mean([s.num_agents for s in strided])),
            },
            "repeat": args.repeat,
            "platform": platform.platform(),
            "python": platform.python_version(),
            "cpu_count": os.cpu_count(),
            "torch": torch.__version__,
            "numpy": np.__version__,
            "command": "python benchmarks/nuplan_read.py",
        }
        assert len(parsed.tracks.times) == len(log.times_us)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

"""Read time of every reader that has real files under ../shared/data (all formats but nuPlan and OpenScene).

One process (one core). Each input item (a file, or an AV2 scenario folder) is read once to warm up, then
`--repeat` times; its wall time is the fastest of those reads and its CPU time (`time.process_time`) the least
CPU any of them took, both the least disturbed by other work on a shared machine. Per format (WOMD per flavour:
Scenario protos, tf.Examples): items, scenarios, median / mean / max ms per item (wall and CPU) and scenarios per
CPU second. Writes benchmarks/results/read_sources.json.

Usage:
    python benchmarks/read_sources.py [--data ../shared/data] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch

from gendrive.data import ReadError, discover
from gendrive.data.reader import read_item

# label: (reader, folder under --data, glob its items' names must match)
FORMATS = {
    "scenarionet": ("scenarionet", "nuscenes_scenarionet_pkl", "*"),
    "gpudrive": ("gpudrive", "womd_gpudrive_json", "*"),
    "av2": ("av2", "av2_motion_forecasting", "*"),
    "womd": ("womd", "womd_official_tfrecord", "*scenario*"),  # the Scenario-proto flavour
    "womd_tf_example": ("womd", "womd_official_tfrecord", "*example*"),  # WOMD's tf.Example flavour
    "av2_sensor": ("av2_sensor", "av2_sensor_logs", "*"),
    "commonroad": ("commonroad", "ngsim_commonroad_xml", "*"),
}
ROOT = Path(__file__).resolve().parents[1]


def measure(folder: Path, fmt: str, pattern: str, repeat: int) -> dict:
    items = [(path, source) for path, source in discover(folder).items if source.name == fmt and path.match(pattern)]
    wall, cpu, scenarios, failed = [], [], 0, {}
    for path, source in items:
        try:
            scenarios += sum(1 for _ in read_item(path, source))  # warm-up
        except ReadError as error:  # reported, not timed
            failed[path.name] = error.reason
            continue
        times = []
        for _ in range(repeat):
            start, cpu_start = time.perf_counter(), time.process_time()
            for _ in read_item(path, source):
                pass
            times.append((time.perf_counter() - start, time.process_time() - cpu_start))
        wall.append(min(t[0] for t in times))
        cpu.append(min(t[1] for t in times))
    out = {"folder": folder.name, "items": len(items), "items_failed": failed, "scenarios": scenarios}
    for name, seconds in (("wall", wall), ("cpu", cpu)):
        ms = 1e3 * np.asarray(seconds)
        out[f"{name}_ms_per_item_median"] = round(float(np.median(ms)), 1)
        out[f"{name}_ms_per_item_mean"] = round(float(ms.mean()), 1)
        out[f"{name}_ms_per_item_max"] = round(float(ms.max()), 1)
        out[f"{name}_items_over_50ms"] = int((ms > 50).sum())
    out["scenarios_per_cpu_s"] = round(scenarios / sum(cpu), 1)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    results = {
        label: measure(args.data / sub, fmt, pattern, args.repeat)
        for label, (fmt, sub, pattern) in FORMATS.items()
        if (args.data / sub).exists()
    }
    out = {
        "benchmark": "read_sources",
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "cores_used": 1,
        "load_average_1min": round(os.getloadavg()[0], 2),  # other work on the machine slows every figure
        "repeat": args.repeat,
        "results": results,
    }
    path = ROOT / "benchmarks" / "results" / "read_sources.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

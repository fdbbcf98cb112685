"""Seconds per frame of `gendrive.report.render_gif`, against re-rendering the whole figure for every frame.

Usage:
    python benchmarks/render_gif.py [--repeats 3]

Writes benchmarks/results/render_gif.json: per scene and mode, the best of `--repeats` runs in wall time and in
process CPU time (steadier on a shared machine), plus machine facts and the load average. Scenes: the two synthetic
README scenes, and, when ../shared/data exists, one real scene each from Waymo (GPUDrive JSON), nuScenes
(ScenarioNet) and Argoverse 2. Modes: `fixed` (the map rasterised once, moving artists blitted per frame: the
default), `follow` (the camera moves with the ego: artists reused, every frame rasterised in full), and `rerender`
(the naive way: a new figure with every artist re-created per frame, `render_figure` + an RGBA grab, no GIF
writing) for reference.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from importlib.metadata import version
from pathlib import Path

import matplotlib
import numpy as np

from gendrive.data import read_scenarios
from gendrive.report import figure_to_array, fixed_view, render_figure, render_gif
from gendrive.testing import highway_scene, intersection_scene

SIZE_PX, DPI, STRIDE = 640, 100, 2
RESULTS = Path(__file__).resolve().parent / "results" / "render_gif.json"
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
REAL = (
    "womd_gpudrive_json/tfrecord-00000-of-00150_2a173b334be3d32c.json.gz",
    "nuscenes_scenarionet_pkl/sd_nuscenes_v1.0-mini_scene-0061.pkl",
    "av2_motion_forecasting/0a1e6f0a-1817-4a98-b02e-db8c9327d151",
)


def _rerender(scenario, path: Path) -> int:
    """Every frame a new figure (the baseline that artist reuse avoids); returns the frame count."""
    view = fixed_view(scenario, 50.0)
    steps = range(0, scenario.num_steps, STRIDE)
    for step in steps:
        fig, _ = render_figure(scenario, step, view=view, size_px=SIZE_PX, dpi=DPI, clock=True)
        figure_to_array(fig)
    return len(steps)


def _scenes() -> list:
    scenes = [highway_scene(), intersection_scene()]
    if SHARED.exists():
        scenes += [next(iter(read_scenarios(SHARED / item))) for item in REAL]
    return scenes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for scenario in _scenes():
            for mode in ("fixed", "follow", "rerender"):
                wall, cpu, frames = [], [], 0
                for _ in range(args.repeats):
                    start, start_cpu = time.perf_counter(), time.process_time()
                    if mode == "rerender":
                        frames = _rerender(scenario, Path(tmp))
                    else:
                        follow = mode == "follow"
                        gif = Path(tmp) / "b.gif"
                        frames = render_gif(
                            scenario, gif, stride=STRIDE, follow=follow, size_px=SIZE_PX, dpi=DPI
                        ).frames
                    wall.append((time.perf_counter() - start) / frames)
                    cpu.append((time.process_time() - start_cpu) / frames)
                row = {
                    "scenario": f"{scenario.source}/{scenario.scenario_id}",
                    "agents": scenario.num_agents,
                    "steps": scenario.num_steps,
                    "lanes": len(scenario.map.lanes),
                    "mode": mode,
                    "frames": frames,
                    "wall_seconds_per_frame": float(np.min(wall)),
                    "cpu_seconds_per_frame": float(np.min(cpu)),
                    "wall_runs": wall,
                }
                results.append(row)
                print(
                    f"{row['scenario'][:40]:>40} {mode:>8}: {1000 * row['wall_seconds_per_frame']:.1f} ms wall, "
                    f"{1000 * row['cpu_seconds_per_frame']:.1f} ms CPU per frame"
                )
    out = {
        "benchmark": "render_gif",
        "command": "python benchmarks/render_gif.py",
        "settings": {"size_px": SIZE_PX, "dpi": DPI, "stride": STRIDE, "repeats": args.repeats},
        "results": results,
        "machine": {
            "platform": platform.platform(),
            "python": platform.python_version(),
            "cpu_count": os.cpu_count(),
            "load_average": os.getloadavg(),
            "torch": version("torch"),
            "matplotlib": matplotlib.__version__,
            "pillow": version("pillow"),
        },
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()

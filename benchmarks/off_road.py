"""CPU seconds of the off-road check per scenario on real Waymo maps: the road-edge rule against the buffered-lane
polygons it replaced, both measured in this run.

Usage:
    python benchmarks/off_road.py [--scenes 20] [--repeats 3]

Per GPUDrive scene of ../shared/data/womd_gpudrive_json (the first `--scenes` with a future), the best of
`--repeats` runs of:

* `metric`: what `drivable_area_compliance` costs for one simulated scenario: building the structure the check reads
  (today: the road-edge set, `gendrive.data.off_road.road_edge_set`; before: a `PolygonSet` of the drivable polygons
  and lanes, whose union is computed on the first query) plus the distance of the ego's 81 x 4 footprint corners;
* `pdm_plan`: one PDM scoring call's drivable-area lookup: 15 proposals x 41 steps x 5 points (4 corners and the
  centre) around the ego (today: `MapIndex.on_drivable` on all of them, since buffered Waymo lanes may overhang a
  road edge; before: lane containment, then the drivable polygons for the points outside every lane);
* `render`: the road surface of a 100 m x 100 m bird's-eye view (today: contoured from the signed-distance field;
  before: the drivable polygons' path).

Writes benchmarks/results/off_road.json with machine facts and the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from gendrive.data import read_scenarios
from gendrive.data.map_index import MapIndex
from gendrive.data.off_road import road_edge_set
from gendrive.geometry.boxes import box_corners
from gendrive.geometry.regions import PolygonSet
from gendrive.report.map_layer import road_edge_surface
from gendrive.report.packing import in_region, polygon_bounds, polygons_path

RESULTS = Path(__file__).resolve().parent / "results" / "off_road.json"
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "womd_gpudrive_json"


def _best(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.process_time()
        fn()
        times.append(time.process_time() - start)
    return float(min(times))


def _cases(scenario, index: MapIndex, rng: np.random.Generator):
    tracks, e, t = scenario.agents, scenario.ego_index, scenario.current_index
    corners = box_corners(tracks.x[e, t:], tracks.y[e, t:], tracks.heading[e, t:], 5.176, 2.297).reshape(-1, 2)
    plan_points = np.array([tracks.x[e, t], tracks.y[e, t]]) + rng.normal(0, 10, size=(15 * 41 * 5, 2))
    center = np.array([tracks.x[e, t], tracks.y[e, t]])
    region = np.r_[center - 50, center + 50]
    old_polys = list(scenario.map.drivable_areas.polygons.to_shapely()) + list(index.lanes.polygons)

    def metric_new():
        road_edge_set(scenario.map).signed_distance(corners)

    def metric_old():
        PolygonSet(old_polys).distance(corners)

    def pdm_new():
        index.on_drivable(plan_points)

    def pdm_old():
        point, _ = index.lanes.containing(plan_points)
        outside = np.setdiff1d(np.arange(len(plan_points)), point)
        index.drivable.containing(plan_points[outside])

    def render_new():
        road_edge_surface(scenario.map, region)

    def render_old():
        polygons = scenario.map.drivable_areas.polygons
        polygons_path(polygons, in_region(polygon_bounds(polygons), region))

    return {
        "metric": (metric_new, metric_old),
        "pdm_plan": (pdm_new, pdm_old),
        "render": (render_new, render_old),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    load_start = os.getloadavg()
    rows: dict[str, list[tuple[float, float]]] = {"metric": [], "pdm_plan": [], "render": []}
    scenes = 0
    for scenario in read_scenarios(SHARED):
        if scenario.num_steps <= scenario.current_index + 1:
            continue
        index = MapIndex.build(scenario.map)
        for name, (new, old) in _cases(scenario, index, rng).items():
            rows[name].append((_best(new, args.repeats), _best(old, args.repeats)))
        scenes += 1
        if scenes >= args.scenes:
            break
    results = {}
    for name, pairs in rows.items():
        new, old = np.array(pairs).T
        results[name] = {
            "road_edges_cpu_ms_median": 1000 * float(np.median(new)),
            "buffered_lanes_cpu_ms_median": 1000 * float(np.median(old)),
            "ratio_median": float(np.median(new / old)),
        }
        print(
            f"{name}: road edges {results[name]['road_edges_cpu_ms_median']:.2f} ms, buffered lanes "
            f"{results[name]['buffered_lanes_cpu_ms_median']:.2f} ms (x{results[name]['ratio_median']:.2f})"
        )
    out = {
        "benchmark": "off_road",
        "command": "python benchmarks/off_road.py",
        "settings": {"scenes": scenes, "repeats": args.repeats, "source": "womd_gpudrive_json"},
        "results": results,
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "python": platform.python_version(),
            "cpu_count": os.cpu_count(),
            "load_average_start": load_start,
            "load_average_end": os.getloadavg(),
        },
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()

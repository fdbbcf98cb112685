"""Check: two converted datasets of the same inputs (e.g. before and after a reader change) hold equal scenarios.

Scenarios are paired by source file and scenario id and compared array by array (`scenario_to_arrays`): every array
must be equal (NaN equal to NaN) except the drivable areas, which are compared as regions, within
`gendrive.data.drivable.AREA_TOLERANCE` of symmetric difference over area. The header (ids, steps, tags, metadata)
must be equal too, except `metadata["ego_rule"]` when `--ego-rules` maps the old names to the new ones.

    python benchmarks/compare_converted.py BEFORE AFTER               # writes benchmarks/results/compare_converted.json
    python benchmarks/compare_converted.py BEFORE AFTER --ego-rules   # old ego-rule texts map to the new vocabulary

Exits with status 1 when any scenario differs (or is missing on one side).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import shapely

from gendrive.data.drivable import AREA_TOLERANCE
from gendrive.data.serialize import scenario_from_arrays, scenario_to_arrays
from gendrive.data.shards import dataset_shards, read_shard
from gendrive.data.sources.assemble import EgoRule

ROOT = Path(__file__).resolve().parents[1]
DRIVABLE = "map/drivable_areas/"

#: ego-rule texts written before the vocabulary of `gendrive.data.sources.assemble.EgoRule`
OLD_EGO_RULES = {
    "metadata.sdc_track_index": EgoRule.LOGGED,
    "sdc_track_index": EgoRule.LOGGED,
    "metadata.sdc_id": EgoRule.LOGGED,
    "track AV": EgoRule.LOGGED,
    "the recording vehicle (city_SE3_egovehicle poses)": EgoRule.LOGGED,
    "last_object": EgoRule.LAST_OBJECT,
    "longest_moving_vehicle": EgoRule.LONGEST_MOVING_VEHICLE,
    "longest moving vehicle": EgoRule.LONGEST_MOVING_VEHICLE,
    "longest vehicle": EgoRule.LONGEST_VEHICLE,
    "longest agent": EgoRule.LONGEST_AGENT,
    "tag-balanced choice among cars seen for the whole window": EgoRule.TAG_BALANCED,
}


def scenarios(dataset: Path) -> dict[tuple[str, str], dict[str, np.ndarray]]:
    out = {}
    for shard in dataset_shards(dataset):
        for s in read_shard(shard):
            out[(str(s.metadata.get("source_file", "")), s.scenario_id)] = scenario_to_arrays(s)
    return out


def drivable_difference(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> float:
    """Symmetric difference of the two drivable regions over the first one's area (0 when both are empty)."""
    regions = [shapely.union_all(scenario_from_arrays(x).map.drivable_areas.polygons.to_shapely()) for x in (a, b)]
    if regions[0].is_empty and regions[1].is_empty:
        return 0.0
    return regions[0].symmetric_difference(regions[1]).area / max(regions[0].area, 1e-12)


def header(arrays: dict[str, np.ndarray], map_ego_rules: bool) -> dict:
    h = json.loads(str(arrays["scenario/header"]))
    rule = h["metadata"].get("ego_rule")
    if map_ego_rules and rule in OLD_EGO_RULES:
        h["metadata"]["ego_rule"] = OLD_EGO_RULES[rule]
    return h


def compare(a: dict[str, np.ndarray], b: dict[str, np.ndarray], map_ego_rules: bool) -> list[str]:
    """What differs between two flattened scenarios (empty when they are equal)."""
    problems = []
    if set(a) != set(b):
        problems.append(f"keys differ: {sorted(set(a) ^ set(b))}")
    for key in sorted(set(a) & set(b) - {"scenario/header"}):
        if key.startswith(DRIVABLE):
            continue
        x, y = a[key], b[key]
        same = x.shape == y.shape and x.dtype == y.dtype
        if same and x.dtype.kind == "f":
            same = np.array_equal(x, y, equal_nan=True)
        elif same:
            same = np.array_equal(x, y)
        if not same:
            problems.append(f"{key} differs")
    if header(a, map_ego_rules) != header(b, map_ego_rules):
        problems.append("header (ids, steps, tags or metadata) differs")
    return problems


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument("--ego-rules", action="store_true", help="map old ego-rule texts to the new vocabulary")
    parser.add_argument("--result", type=Path, default=ROOT / "benchmarks" / "results" / "compare_converted.json")
    args = parser.parse_args()
    before, after = scenarios(args.before), scenarios(args.after)
    differences = {f"{k[0]}::{k[1]}": ["missing after"] for k in before.keys() - after.keys()}
    differences |= {f"{k[0]}::{k[1]}": ["missing before"] for k in after.keys() - before.keys()}
    drivable, by_source = [], {}
    for key in sorted(before.keys() & after.keys()):
        problems = compare(before[key], after[key], args.ego_rules)
        diff = drivable_difference(before[key], after[key])
        drivable.append(diff)
        source = json.loads(str(before[key]["scenario/header"]))["source"]
        by_source[source] = max(by_source.get(source, 0.0), diff)
        if diff > AREA_TOLERANCE:
            problems.append(f"drivable area differs by {diff:.4f} of its area (tolerance {AREA_TOLERANCE})")
        if problems:
            differences[f"{key[0]}::{key[1]}"] = problems
    result = {
        "command": "python benchmarks/compare_converted.py BEFORE AFTER" + (" --ego-rules" if args.ego_rules else ""),
        "before": str(args.before),
        "after": str(args.after),
        "scenarios_before": len(before),
        "scenarios_after": len(after),
        # arrays and header identical, drivable areas within tolerance
        "equal": len(before.keys() & after.keys()) - sum(1 for k in differences if "missing" not in differences[k][0]),
        "drivable_symmetric_difference_max": max(drivable, default=0.0),
        "drivable_symmetric_difference_mean": float(np.mean(drivable)) if drivable else 0.0,
        "drivable_symmetric_difference_max_by_source": by_source,
        "drivable_tolerance": AREA_TOLERANCE,
        "differences": differences,
    }
    args.result.parent.mkdir(parents=True, exist_ok=True)
    args.result.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "differences"}))
    for key, problems in list(differences.items())[:20]:
        print(f"{key}: {'; '.join(problems)}")
    sys.exit(1 if differences else 0)


if __name__ == "__main__":
    main()

"""The named, versioned benchmarks: what each one is (seeds, towns, counts, version), not how it is built.

Seeds. `gendrive demo` synthesises its training towns from `--seed` (0 by default) and its held-out towns from
`--seed` + 10,000 (`gendrive.demo.config.EVAL_SEED_OFFSET`); `gendrive data synth` defaults to seed 0; the tests
use small seeds. Synthesis draws run k of seed s from `SeedSequence([s, k])`, so two seeds never share a town.
Benchmarks take their seeds from `BENCH_SEED_MIN` = 1,000,000 up, a range no training or demo run uses (keep
training seeds below it).

`sumo-300` is balanced over the nine scenario types of `gendrive.data.synth.tags` in the manner of nuPlan's Val14
split (a fixed number of scenarios of each scenario type). Synthesis cannot ask for a type, so the benchmark
synthesises a pool of `towns` x `scenarios_per_town` scenarios and selects `per_type` of each type from it
(`select.balanced`). In its 1,500-scenario pool `near_multiple_vehicles` is the rare type (61 scenarios, 4 %;
`waiting_for_pedestrian_to_cross` 175, `stopping_at_traffic_light` 201, the others 275-423; a scenario may carry
several tags), which sets the pool's size: 30 towns for 34 per type (the first 16 towns hold only 26).
A change to any field, to the selection rule or to the synthesis that changes the scenarios must bump `version`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from gendrive.data.synth import SCENARIO_TYPES

BENCH_SEED_MIN = 1_000_000


@dataclass(frozen=True)
class SumoBenchmark:
    """A benchmark of SUMO scenarios, balanced over scenario types.

    Attributes:
        name: what `gendrive bench build NAME` and `gendrive eval --bench NAME` call it.
        version: bumped whenever the scenarios it defines change.
        seed: master seed of the pool's synthesis (>= `BENCH_SEED_MIN`).
        towns: SUMO runs (towns) of the pool.
        scenarios_per_town: scenarios cut from each town.
        per_type: scenarios selected per scenario type.
        types: the scenario types it is balanced over.
    """

    name: str
    version: int
    seed: int
    towns: int
    scenarios_per_town: int
    per_type: int
    types: tuple[str, ...] = SCENARIO_TYPES

    def __post_init__(self) -> None:
        if self.seed < BENCH_SEED_MIN:
            raise ValueError(f"benchmark seeds start at {BENCH_SEED_MIN} (below it: training seeds), got {self.seed}")

    @property
    def size(self) -> int:
        """Scenarios in the full benchmark."""
        return self.per_type * len(self.types)

    def reduced(self, scenarios: int) -> tuple[int, int]:
        """(towns, per_type) of a smaller build of about `scenarios` scenarios (tests, quick checks): the pool
        shrinks in proportion, keeping its first towns, so it is the same definition at a smaller size."""
        if scenarios < 1:
            raise ValueError(f"scenarios must be >= 1, got {scenarios}")
        if scenarios >= self.size:
            return self.towns, self.per_type
        per_type = math.ceil(scenarios / len(self.types))
        return math.ceil(self.towns * per_type / self.per_type), per_type

    def to_dict(self) -> dict:
        return {"kind": "sumo", **asdict(self)}


@dataclass(frozen=True)
class RealSuite:
    """Every real scene the project reads under a data folder, grouped per source (`Scenario.source`).

    Attributes:
        name: its name (`real`).
        version: bumped when what is listed changes.
    """

    name: str = "real"
    version: int = 1

    def to_dict(self) -> dict:
        return {"kind": "real", **asdict(self)}


BENCHMARKS: dict[str, SumoBenchmark | RealSuite] = {
    "sumo-300": SumoBenchmark(
        name="sumo-300", version=1, seed=BENCH_SEED_MIN, towns=30, scenarios_per_town=50, per_type=34
    ),
    "real": RealSuite(),
}


def get_benchmark(name: str) -> SumoBenchmark | RealSuite:
    """The benchmark called `name`; `ValueError` listing the known ones otherwise."""
    if name not in BENCHMARKS:
        raise ValueError(f"unknown benchmark {name!r}; known: {', '.join(BENCHMARKS)}")
    return BENCHMARKS[name]

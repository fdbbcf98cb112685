"""Named, versioned benchmarks: `sumo-300` (SUMO scenarios balanced over scenario types) and `real` (every real
scene under a data folder, per source). `definitions` says what each is, `build` builds one into a folder,
`manifest` reads, verifies and locates a built one (`gendrive bench build`, `gendrive eval --bench`)."""

from gendrive.sim.bench.build import build_real, build_sumo
from gendrive.sim.bench.definitions import BENCH_SEED_MIN, BENCHMARKS, RealSuite, SumoBenchmark, get_benchmark
from gendrive.sim.bench.manifest import Benchmark, default_root, load_benchmark, locate, read_benchmark

__all__ = [
    "BENCHMARKS",
    "BENCH_SEED_MIN",
    "Benchmark",
    "RealSuite",
    "SumoBenchmark",
    "build_real",
    "build_sumo",
    "default_root",
    "get_benchmark",
    "load_benchmark",
    "locate",
    "read_benchmark",
]

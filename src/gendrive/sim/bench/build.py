"""Building benchmarks: `gendrive bench build NAME`.

A SUMO benchmark (`build_sumo`) synthesises its pool into `OUT/pool` (resumable: an interrupted build goes on
where it stopped), selects its balanced set (`gendrive.sim.bench.select.balanced`), copies the selected
scenarios' shard rows byte for byte into `OUT/scenarios/shard-00000.arrow` with the SUMO files of the towns they
come from (`OUT/scenarios/networks/run-*`, which their `metadata["sumo"]` paths name), writes `OUT/bench.json`
and removes the pool. The real suite (`build_real`) reads every item under a data folder once and lists the
scenes that read (`OUT/bench.json` only; the scenes stay where they are).
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

from gendrive import __version__
from gendrive.data.errors import ReadError
from gendrive.data.outdir import claim_output_dir
from gendrive.data.reader import discover, read_item
from gendrive.data.shards import dataset_shards, read_shard_index, read_shard_rows, write_shard_rows
from gendrive.data.synth import SynthConfig, SynthReport, synthesize
from gendrive.data.synth.job import NETWORKS, RunResult
from gendrive.data.synth.sumo import sumo_version
from gendrive.sim.bench.definitions import RealSuite, SumoBenchmark
from gendrive.sim.bench.manifest import (
    KIND,
    MANIFEST_FILE,
    BenchItem,
    Benchmark,
    content_hash,
    load_benchmark,
    path_digest,
    read_benchmark,
)
from gendrive.sim.bench.select import balanced

POOL = "pool"
SCENARIOS = "scenarios"


def _claim(out: Path, name: str, build: dict) -> Benchmark | None:
    """Claim `out` for a build of `name` with these `build` facts; the verified benchmark when it is already
    built there, None when it is to be built. Refuses a folder holding another benchmark or other output."""
    claim_output_dir(out, KIND, markers=(MANIFEST_FILE, POOL))
    if not (out / MANIFEST_FILE).exists():
        return None
    found = read_benchmark(out)
    if found.name != name or found.details.get("build") != build:
        raise ReadError(
            out, f"holds benchmark {found.name} ({found.num_scenarios} scenarios) built otherwise; choose another --out"
        )
    return load_benchmark(out)


def build_sumo(
    bench: SumoBenchmark,
    out: str | Path,
    scenarios: int | None = None,
    workers: int = 1,
    on_town: Callable[[RunResult], None] | None = None,
) -> Benchmark:
    """Build a SUMO benchmark into `out` (module docstring); a finished build there is verified and returned.

    Args:
        bench: the definition.
        out: the benchmark folder (new, empty, or this benchmark's, which resumes).
        scenarios: build a reduced version of about this many scenarios (`SumoBenchmark.reduced`); None: all.
        workers: SUMO runs in parallel.
        on_town: called after each town of the pool is synthesised (or found done).

    Returns:
        The benchmark, as written to `out/bench.json`.

    Raises:
        RuntimeError: SUMO runs of the pool failed (rerun to retry them; finished towns are kept).
    """
    out = Path(out)
    towns, per_type = bench.reduced(scenarios) if scenarios is not None else (bench.towns, bench.per_type)
    build = {"towns": towns, "per_type": per_type, "reduced": (towns, per_type) != (bench.towns, bench.per_type)}
    done = _claim(out, bench.name, build)
    if done is not None:
        return done
    pool = out / POOL
    config = SynthConfig(scenarios_per_run=bench.scenarios_per_town)
    report = synthesize(pool, towns * bench.scenarios_per_town, bench.seed, workers, config, on_run=on_town)
    _check_pool(report)
    shards = dataset_shards(pool)
    tags = {row["scenario_id"]: tuple(row["tags"]) for shard in shards for row in read_shard_index(shard)}
    selection = balanced(tags, bench.types, per_type, salt=f"{bench.name}/v{bench.version}")
    chosen = {i for ids in selection.groups.values() for i in ids}
    folder = out / SCENARIOS
    if folder.exists():  # a build interrupted after the pool was done
        shutil.rmtree(folder)
    (folder / NETWORKS).mkdir(parents=True)
    rows = []
    for shard in shards:
        taken = read_shard_rows(shard, chosen)
        if taken:
            run = shard.stem.split("-")[1]  # shard-<k>.arrow holds the scenarios of networks/run-<k>
            shutil.copytree(pool / NETWORKS / f"run-{run}", folder / NETWORKS / f"run-{run}")
        rows += taken
    write_shard_rows(folder / "shard-00000.arrow", sorted(rows, key=lambda r: r[0]))
    items = [BenchItem(SCENARIOS, "gendrive", path_digest(folder), tuple(sorted(chosen)))]
    benchmark = Benchmark(
        folder=out,
        name=bench.name,
        version=bench.version,
        definition=json.loads(json.dumps(bench.to_dict())),
        group_by="scenario_type",
        groups=selection.groups,
        items=items,
        data_root=None,
        content_hash=content_hash(bench.name, bench.version, selection.groups, items),
        details={
            "build": build,
            "selection": {
                "pool_scenarios": report.written,
                "available": selection.available,
                "selected": {t: len(ids) for t, ids in selection.groups.items()},
                "short": selection.short,
                "rule": "types filled rarest first, candidates in a salted SHA-256 order of their ids",
            },
            "sumo_version": sumo_version(),
            "gendrive_version": __version__,
        },
    )
    benchmark.write()
    shutil.rmtree(pool)
    return benchmark


def _check_pool(report: SynthReport) -> None:
    if report.failures or report.written < report.requested:
        failed = "; ".join(f"run {run}: {error.splitlines()[0]}" for run, error in report.failures)
        raise RuntimeError(
            f"the benchmark's pool is incomplete ({report.written} of {report.requested} scenarios; "
            f"{failed or 'runs short'}): rerun the same command to retry (finished towns are kept)"
        )


def build_real(
    data: str | Path,
    out: str | Path,
    progress: Callable[[int, int], None] | None = None,
    suite: RealSuite = RealSuite(),
) -> Benchmark:
    """List every real scene readable under `data`, grouped per source, as the benchmark `suite` in `out`.

    Args:
        data: a folder of recorded data (any format a reader claims; `../shared/data`).
        out: the benchmark folder (new, empty, or a real suite's, which is rebuilt).
        progress: called with (items done, items) after each input item.
        suite: the definition.

    Returns:
        The benchmark; items that fail to read are listed in `details["failures"]` and left out.
    """
    data, out = Path(data).resolve(), Path(out)
    claim_output_dir(out, KIND, markers=(MANIFEST_FILE,))
    if (out / MANIFEST_FILE).exists() and read_benchmark(out).name != suite.name:
        raise ReadError(out, f"holds benchmark {read_benchmark(out).name}; choose another --out")
    found = discover(data)
    items, groups, failures = [], {}, [{"path": _relative(e.path, data), "reason": e.reason} for e in found.rejected]
    for done, (path, source) in enumerate(found.items, start=1):
        ids = []
        try:
            for scenario in read_item(path, source):
                ids.append(scenario.scenario_id)
                groups.setdefault(scenario.source, []).append(scenario.scenario_id)
        except ReadError as exc:
            failures.append({"path": _relative(exc.path, data), "reason": exc.reason})
        if ids:
            items.append(BenchItem(_relative(path, data), source.name, path_digest(path), tuple(sorted(ids))))
        if progress is not None:
            progress(done, len(found.items))
    groups = {source: sorted(ids) for source, ids in sorted(groups.items())}
    benchmark = Benchmark(
        folder=out,
        name=suite.name,
        version=suite.version,
        definition=suite.to_dict(),
        group_by="source",
        groups=groups,
        items=items,
        data_root=str(data),
        content_hash=content_hash(suite.name, suite.version, groups, items),
        details={"failures": failures, "unclaimed_files": len(found.unclaimed), "gendrive_version": __version__},
    )
    benchmark.write()
    return benchmark


def _relative(path: str | Path, root: Path) -> str:
    """`path` relative to `root` (POSIX separators) when it lies under it, else as given."""
    path = Path(path)
    return path.relative_to(root).as_posix() if path.is_relative_to(root) else str(path)

"""`gendrive data cache`: a dataset -> training samples in memory-mappable arrays, one `.npy` per stored array
per split, plus `manifest.json`.

Layout of a finished cache:

- `train/<stem>.npy`, `val/<stem>.npy`: the samples of each split stacked along axis 0, one file per stored
  array (`gendrive.features.codec`: `agents.npy`, `map_points.steps.npy`, ...), readable with
  `numpy.load(..., mmap_mode="r")`; `gendrive.features.dataset` decodes them to the spec's arrays.
- `manifest.json`: the feature config, the options (the readers' options of raw inputs included), counts, stored
  and decoded dtypes, the source dataset and, per split, the scenario id, step and frame of every sample (in array
  order).
- `failures.jsonl`: inputs that could not be read and scenarios without a sample, with the reason; every input
  scenario is either sampled or listed (`scenarios: read = sampled + failed`).

The split of a scenario is decided by a hash of its id (`split_of`), so it is stable across runs, machines and
subsets. Work is cut into units (a range of rows of a shard, or one raw input item) run in a spawn process pool.
Each unit writes its samples in chunks (`.parts/<unit>-<k>/`, each renamed into place when complete) and then
an atomic done marker; a rerun skips units with a marker, deletes chunks of units without one and finishes the
rest; once every unit is done the chunks are concatenated into the final arrays (idempotent) and removed.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gendrive import __version__
from gendrive.data.errors import ReadError
from gendrive.data.outdir import claim_output_dir
from gendrive.data.parallel import ordered_map
from gendrive.data.reader import check_source_options, discover, read_item
from gendrive.data.scenario import Scenario
from gendrive.data.shards import dataset_shards, is_dataset_dir, read_manifest, read_shard, read_shard_index
from gendrive.data.sources import get_source
from gendrive.features.codec import (
    ANGLE_SCALE,
    encode_batch,
    polyline_unit,
    sample_codecs,
    stored_arrays,
    stored_bytes_per_sample,
)
from gendrive.features.sample import SampleBuilder
from gendrive.features.spec import SMALL, FeatureConfig

CACHE_FORMAT_VERSION = 1
MANIFEST = "manifest.json"
FAILURES = "failures.jsonl"
SPLITS = ("train", "val")
PARTS = ".parts"
KIND = "gendrive sample cache"
#: named feature configs for `--config`
CONFIGS = {"paper": FeatureConfig(), "small": SMALL}


def split_of(scenario_id: str, val_fraction: float) -> str:
    """`val` for a stable pseudo-random `val_fraction` of scenario ids (BLAKE2b of the id), else `train`."""
    digest = hashlib.blake2b(scenario_id.encode(), digest_size=8).digest()
    return "val" if int.from_bytes(digest, "big") / 2**64 < val_fraction else "train"


@dataclass(frozen=True)
class CacheOptions:
    """What a cache is built from and how (saved in `.parts/options.json` and the manifest).

    Attributes:
        config: sample sizes.
        config_name: its name (`paper`, `small`, or `custom`).
        stride: sample times every `stride` seconds around each scenario's current step; 0 for the current step
            only; None for every valid step (`gendrive.features.sample.sample_steps`).
        val_fraction: share of scenario ids in the `val` split.
        unit_size: scenarios per work unit (rows of a shard).
        chunk_samples: samples a unit holds in memory before writing a chunk.
        source_options: reader options for raw inputs, {format: {key: value}} (`Source.with_options`, e.g. how
            AV2 sensor logs are cut into scenarios); none for a converted dataset.
    """

    config: FeatureConfig = field(default_factory=FeatureConfig)
    config_name: str = "paper"
    stride: float | None = 1.0
    val_fraction: float = 0.05
    unit_size: int = 16
    chunk_samples: int = 1024
    source_options: dict[str, dict[str, Any]] = field(default_factory=dict)

    def to_json(self) -> dict:
        d = asdict(self)
        d["config"] = asdict(self.config)
        d["source_options"] = json.loads(json.dumps(self.source_options))  # as saved: tuples become lists
        return d

    @classmethod
    def from_json(cls, d: dict) -> CacheOptions:
        return cls(**{**d, "config": FeatureConfig.from_dict(d["config"])})


@dataclass(frozen=True)
class Unit:
    """A work unit: rows [start, stop) of a shard (`format` gendrive), or a whole raw input item (stop None)."""

    path: str
    format: str
    start: int = 0
    stop: int | None = None

    @property
    def key(self) -> str:
        return hashlib.sha1(f"{self.path}:{self.start}:{self.stop}".encode()).hexdigest()[:16]

    def scenarios(self, source_options: dict[str, dict[str, Any]]) -> Iterator[Scenario]:
        """The unit's scenarios, a raw item read with the options of its format in `source_options`."""
        if self.stop is not None:
            return read_shard(self.path, self.start, self.stop)
        return read_item(Path(self.path), get_source(self.format, source_options.get(self.format)))


def cache_units(
    source: str | Path, unit_size: int, source_options: dict[str, dict[str, Any]] | None = None
) -> tuple[list[Unit], list[str]]:
    """Work units of a source (a converted dataset: row ranges of its shards; else its raw input items, found
    with `source_options`), and the files no format claims inside it; a `ReadError` when the source is a file no
    format claims."""
    source = Path(source)
    if is_dataset_dir(source):
        units = []
        for shard in dataset_shards(source):
            rows = len(read_shard_index(shard))
            units += [Unit(str(shard.resolve()), "gendrive", a, a + unit_size) for a in range(0, rows, unit_size)]
        return units, []
    found = discover(source, source_options=source_options)
    if found.rejected:  # the one input is a file no reader claims
        raise found.rejected[0]
    units = [Unit(str(p.resolve()), s.name) for p, s in found.items]
    return units, [str(p) for p in found.unclaimed]


class _Chunks:
    """A unit's samples, per split, written to disk every `chunk_samples` samples."""

    def __init__(self, parts: Path, unit: Unit, options: CacheOptions):
        self.parts, self.unit, self.options = parts, unit, options
        self.codecs = sample_codecs(options.config)
        self.buffers = {split: [] for split in SPLITS}  # lists of (stored arrays, scenario id, steps)
        self.buffered = 0  # samples in the buffers
        self.names: list[str] = []

    def add(self, split: str, samples: list[dict[str, np.ndarray]], scenario_id: str, steps: np.ndarray) -> None:
        batch = {key: np.stack([s[key] for s in samples]) for key in samples[0]}
        self.buffers[split].append((encode_batch(self.codecs, batch), scenario_id, steps))
        self.buffered += len(steps)
        if self.buffered >= self.options.chunk_samples:
            self.flush()

    def flush(self) -> None:
        if not self.buffered:
            return
        name = f"{self.unit.key}-{len(self.names):04d}"
        tmp = self.parts / (name + ".tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        index = {}
        for split, buf in self.buffers.items():
            (tmp / split).mkdir(parents=True)
            for stem, (shape, dtype) in stored_arrays(self.options.config).items():
                arrays = [b[0][stem] for b in buf]
                arr = np.concatenate(arrays) if arrays else np.zeros((0, *shape), dtype)
                np.save(tmp / split / f"{stem}.npy", arr)
            index[split] = {
                "scenario_id": [sid for _, sid, steps in buf for _ in steps],
                "step": [int(t) for _, _, steps in buf for t in steps],
            }
        (tmp / "index.json").write_text(json.dumps(index))
        os.replace(tmp, self.parts / name)
        self.names.append(name)
        self.buffers = {split: [] for split in SPLITS}
        self.buffered = 0


def build_unit(unit: Unit, parts: str, options: CacheOptions) -> dict:
    """Build, encode and write the samples of one unit; write its done marker. Never raises for bad input.

    Returns:
        The done record: chunks, scenarios read / sampled, samples per split, failures.
    """
    chunks = _Chunks(Path(parts), unit, options)
    record = {"unit": asdict(unit), "scenarios": 0, "sampled": 0, "samples": dict.fromkeys(SPLITS, 0)}
    failures: list[dict] = []
    scenarios = unit.scenarios(options.source_options)
    while True:
        try:
            scenario = next(scenarios)
        except StopIteration:
            break
        except ReadError as exc:
            failures.append({"path": unit.path, "reason": exc.reason, "records": exc.records})
            break
        except Exception as exc:  # a reader bug: report it, keep the batch going
            failures.append({"path": unit.path, "reason": _unexpected(exc), "records": 1})
            break
        record["scenarios"] += 1
        try:
            builder = SampleBuilder(scenario, options.config)
            steps = builder.valid_steps(options.stride)
            if len(steps) == 0:
                raise ValueError(_no_step_reason(scenario, options.config))
            samples = builder.build_steps(steps)
        except Exception as exc:
            reason = str(exc) if isinstance(exc, ValueError) else _unexpected(exc)
            failures.append({"path": unit.path, "scenario_id": scenario.scenario_id, "reason": reason, "records": 1})
            continue
        split = split_of(scenario.scenario_id, options.val_fraction)
        chunks.add(split, samples, scenario.scenario_id, steps)
        record["sampled"] += 1
        record["samples"][split] += len(steps)
    chunks.flush()
    record["scenarios"] += sum(f["records"] for f in failures if "scenario_id" not in f)
    record["chunks"] = chunks.names
    record["failures"] = failures
    marker = Path(parts) / f"{unit.key}.done.json"
    marker.with_suffix(".tmp").write_text(json.dumps(record))
    os.replace(marker.with_suffix(".tmp"), marker)
    return record


def _no_step_reason(scenario: Scenario, config: FeatureConfig) -> str:
    """Why a scenario gives no sample (see `sample_steps`)."""
    return (
        f"no valid sample step: the log is {scenario.duration:.1f} s long; a sample needs "
        f"{(config.history_steps - 1) * config.history_interval:.1f} s of history and {config.future_interval} s "
        "of future, with the ego tracked at the step and at a future sample"
    )


def _unexpected(exc: Exception) -> str:
    where = traceback.extract_tb(exc.__traceback__)[-1]
    return f"unexpected {type(exc).__name__} in {Path(where.filename).name}:{where.lineno}: {exc}"


@dataclass
class CacheSummary:
    """Counts of a cache build."""

    units: int = 0
    units_skipped: int = 0
    scenarios_read: int = 0
    scenarios_sampled: int = 0
    scenarios_failed: int = 0
    samples: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SPLITS, 0))
    bytes_per_sample: int = 0
    ignored: list[str] = field(default_factory=list)

    def line(self) -> str:
        samples = ", ".join(f"{split} {n}" for split, n in self.samples.items())
        return (
            f"scenarios: read {self.scenarios_read} = sampled {self.scenarios_sampled} + "
            f"failed {self.scenarios_failed}; samples: {samples} ({self.bytes_per_sample} bytes each)"
        )


def _prepare(out: Path, source: Path, options: CacheOptions) -> Path:
    """Create `.parts`, check a resumed cache was started with the same options, clear unfinished chunks."""
    parts = out / PARTS
    wanted = {"source": str(source.resolve()), "options": options.to_json()}
    saved = parts / "options.json"
    if saved.exists():
        previous = json.loads(saved.read_text())
        if previous != wanted:
            raise ValueError(
                f"{out}: a cache build with other options is in progress there ({previous}); "
                "rerun it with the same options or use another --out"
            )
    else:
        parts.mkdir(parents=True, exist_ok=True)
        saved.write_text(json.dumps(wanted))
    done_units = {p.name.split(".")[0] for p in parts.glob("*.done.json")}
    for path in parts.iterdir():
        unfinished = path.is_dir() and path.name.split("-")[0] not in done_units
        if unfinished or path.suffix == ".tmp":
            shutil.rmtree(path) if path.is_dir() else path.unlink()
    return parts


def build_cache(
    source: str | Path,
    out: str | Path,
    options: CacheOptions | None = None,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> CacheSummary:
    """Build (or resume) a sample cache from a converted dataset or raw inputs.

    Args:
        source: a converted dataset directory (`gendrive data convert`) or files / folders any reader claims.
        out: the cache directory.
        options: config, stride, validation share, reader options (defaults: paper sizes, 1 s stride, 5 % val).
        workers: processes; 1 runs inline.
        progress: called as progress(units done, units to do) at the start and after every unit.

    Returns:
        The counts.

    Raises:
        ValueError: bad reader options (checked before anything is written), `out` holds a cache (finished or not)
            built with other options, or (`ReadError`) anything other than a sample cache.
    """
    options = options or CacheOptions()
    check_source_options(source, options.source_options)
    source, out = Path(source), claim_output_dir(out, KIND, markers=(PARTS,))
    if (out / MANIFEST).exists() and not (out / PARTS).exists():
        manifest = json.loads((out / MANIFEST).read_text())
        if manifest["options"] != options.to_json() or manifest["source"]["path"] != str(source.resolve()):
            raise ValueError(f"{out} holds a finished cache built with other options; use another --out")
        return CacheSummary(**manifest["counts"])
    parts = _prepare(out, source, options)
    units, ignored = cache_units(source, options.unit_size, options.source_options)
    todo = [u for u in units if not (parts / f"{u.key}.done.json").exists()]
    if progress:
        progress(0, len(todo))
    tasks = [(u, str(parts), options) for u in todo]
    for count, _ in enumerate(ordered_map(build_unit, tasks, workers), start=1):
        if progress:
            progress(count, len(todo))
    records = [json.loads((parts / f"{u.key}.done.json").read_text()) for u in units]
    summary = CacheSummary(
        units=len(units),
        units_skipped=len(units) - len(todo),
        scenarios_read=sum(r["scenarios"] for r in records),
        scenarios_sampled=sum(r["sampled"] for r in records),
        scenarios_failed=sum(f["records"] for r in records for f in r["failures"]),
        samples={split: sum(r["samples"][split] for r in records) for split in SPLITS},
        bytes_per_sample=stored_bytes_per_sample(options.config),
        ignored=ignored,
    )
    index = _consolidate(out, parts, [name for r in records for name in r["chunks"]], options.config)
    failures = [f for r in records for f in r["failures"]]
    _write_text_atomic(out / FAILURES, "".join(json.dumps(f) + "\n" for f in failures))
    _write_text_atomic(out / MANIFEST, json.dumps(_manifest(source, options, summary, index), indent=1) + "\n")
    shutil.rmtree(parts)
    return summary


def _consolidate(out: Path, parts: Path, chunks: list[str], config: FeatureConfig) -> dict:
    """Concatenate the chunks (in order) into `out/<split>/<stem>.npy`; return the per-split sample index."""
    index = {}
    for split in SPLITS:
        (out / split).mkdir(parents=True, exist_ok=True)
        ids = [json.loads((parts / c / "index.json").read_text())[split] for c in chunks]
        for stem, (shape, dtype) in stored_arrays(config).items():
            pieces = [np.load(parts / c / split / f"{stem}.npy", mmap_mode="r") for c in chunks]
            header = {
                "descr": np.lib.format.dtype_to_descr(np.dtype(dtype)),
                "fortran_order": False,
                "shape": (sum(len(p) for p in pieces), *shape),
            }
            tmp = out / split / f"{stem}.tmp.npy"
            with open(tmp, "wb") as f:  # plain writes: no page faults or msync of a memory map
                np.lib.format.write_array_header_1_0(f, header)
                for p in pieces:
                    f.write(np.ascontiguousarray(p, dtype=dtype).data)
            if stem == "frame":
                frames = np.concatenate([np.zeros((0, *shape), dtype), *pieces]).tolist()
            os.replace(tmp, out / split / f"{stem}.npy")
        index[split] = {
            "scenario_id": [s for i in ids for s in i["scenario_id"]],
            "step": [t for i in ids for t in i["step"]],
            "frame": frames,
        }
    return index


def _write_text_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _manifest(source: Path, options: CacheOptions, summary: CacheSummary, index: dict) -> dict:
    config = options.config
    codecs = sample_codecs(config)
    src = read_manifest(source) if is_dataset_dir(source) else {}
    counts = asdict(summary)
    counts.pop("ignored")
    return {
        "kind": KIND,
        "cache_format_version": CACHE_FORMAT_VERSION,
        "gendrive_version": __version__,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "config_name": options.config_name,
        "config": asdict(config),
        "options": options.to_json(),
        "source": {
            "path": str(source.resolve()),
            "dataset_summary": src.get("summary", ""),
            "dataset_counts": src.get("counts", {}),
            "ignored": summary.ignored,
        },
        "counts": counts,
        "summary": summary.line(),
        "keys": {key: {"shape": list(c.shape), "dtype": c.dtype.name} for key, c in codecs.items()},
        "arrays": {stem: {"shape": list(s), "dtype": d.name} for stem, (s, d) in stored_arrays(config).items()},
        "codec": {"polyline_unit_m": polyline_unit(config), "angle_scale": ANGLE_SCALE},
        "bytes_per_sample": stored_bytes_per_sample(config),
        "samples": index,
    }

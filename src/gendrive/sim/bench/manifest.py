"""A built benchmark on disk: its `bench.json` manifest, content hashes, verification, and where it lives.

`bench.json` names the benchmark and its version, the definition it was built from, the input items its
scenarios are read from (a path, the reader that reads it, its SHA-256 and the scenario ids it holds), the
scenario ids per group (per scenario type for SUMO benchmarks, per source for the real suite) and a content hash.

The content hash is the SHA-256 of the canonical JSON of the name, version, groups and items (paths relative to
their root, readers, file hashes, ids): two builds with the same hash evaluate the same scenario files. A file's
hash is that of its bytes, a folder's that of its files' relative paths and hashes. It covers no absolute path,
so the real suite built over a copy of the same files elsewhere has the same hash; and no timestamp, so a
rebuild writes the same `bench.json`. `load_benchmark` recomputes every hash before an evaluation and refuses a
folder whose files or manifest were changed.

Location: `--bench` takes a folder holding `bench.json`, or a name, found in `default_root()`:
`$GENDRIVE_BENCH_DIR` if set, else `$XDG_CACHE_HOME/gendrive/bench` (`~/.cache/gendrive/bench`), one folder per
name.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gendrive.data.errors import ReadError
from gendrive.data.reader import read_item
from gendrive.data.scenario import Scenario
from gendrive.data.sources import get_source
from gendrive.sim.bench.definitions import BENCHMARKS

MANIFEST_FILE = "bench.json"
KIND = "gendrive benchmark"
ROOT_ENV = "GENDRIVE_BENCH_DIR"


def default_root() -> Path:
    """The folder holding benchmarks built by name (module docstring)."""
    if os.environ.get(ROOT_ENV):
        return Path(os.environ[ROOT_ENV]).expanduser()
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache").expanduser()
    return cache / "gendrive" / "bench"


def locate(bench: str | Path) -> Path:
    """The folder of a benchmark given by folder or by name: an existing folder, or anything that is not a known
    name, is taken as a folder; a known name is looked up in `default_root()`."""
    path = Path(bench).expanduser()
    if path.is_dir() or str(bench) not in BENCHMARKS:
        return path
    return default_root() / str(bench)


def _file_digest(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def path_digest(path: Path) -> str:
    """SHA-256 of a file's bytes, or of a folder's files (sorted relative paths and their hashes)."""
    if path.is_file():
        return _file_digest(path)
    digest = hashlib.sha256()
    for file in sorted(p for p in path.rglob("*") if p.is_file()):
        digest.update(f"{file.relative_to(path).as_posix()}\0{_file_digest(file)}\n".encode())
    return digest.hexdigest()


@dataclass(frozen=True)
class BenchItem:
    """One input item of a benchmark.

    Attributes:
        path: relative to the benchmark's data root (POSIX separators).
        format: the reader (`gendrive.data.sources.get_source` name).
        sha256: `path_digest` of the item.
        scenario_ids: the ids of its scenarios in the benchmark (sorted).
    """

    path: str
    format: str
    sha256: str
    scenario_ids: tuple[str, ...]

    def to_dict(self) -> dict:
        return {
            "path": self.path,
            "format": self.format,
            "sha256": self.sha256,
            "scenario_ids": list(self.scenario_ids),
        }


def content_hash(name: str, version: int, groups: dict[str, list[str]], items: list[BenchItem]) -> str:
    """The benchmark's content hash (module docstring)."""
    canonical = {"name": name, "version": version, "groups": groups, "items": [i.to_dict() for i in items]}
    return hashlib.sha256(json.dumps(canonical, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


@dataclass(frozen=True)
class Benchmark:
    """A built benchmark (the contents of `bench.json`).

    Attributes:
        folder: where `bench.json` is.
        name, version: the benchmark.
        definition: the definition it was built from (`SumoBenchmark.to_dict`, `RealSuite.to_dict`).
        group_by: `scenario_type` (SUMO benchmarks) or `source` (the real suite).
        groups: group -> scenario ids.
        items: where the scenarios are read from.
        data_root: the folder item paths are relative to (absolute), or None for the benchmark's own folder.
        content_hash: as in the module docstring.
        details: build facts that are not part of the content (selection counts, reader failures, versions).
    """

    folder: Path
    name: str
    version: int
    definition: dict[str, Any]
    group_by: str
    groups: dict[str, list[str]]
    items: list[BenchItem]
    data_root: str | None
    content_hash: str
    details: dict[str, Any]

    @property
    def num_scenarios(self) -> int:
        return sum(len(ids) for ids in self.groups.values())

    @property
    def root(self) -> Path:
        return Path(self.data_root) if self.data_root is not None else self.folder

    def scenario_types(self) -> dict[str, str]:
        """Scenario id -> its benchmark type (empty unless `group_by` is `scenario_type`)."""
        if self.group_by != "scenario_type":
            return {}
        return {i: group for group, ids in self.groups.items() for i in ids}

    def to_json(self) -> dict:
        return {
            "kind": KIND,
            "name": self.name,
            "version": self.version,
            "scenarios": self.num_scenarios,
            "content_hash": self.content_hash,
            "definition": self.definition,
            "group_by": self.group_by,
            "groups": self.groups,
            "data_root": self.data_root,
            "items": [i.to_dict() for i in self.items],
            "details": self.details,
        }

    def provenance(self) -> dict[str, Any]:
        """What a result records of the benchmark it ran on."""
        return {
            "name": self.name,
            "version": self.version,
            "scenarios": self.num_scenarios,
            "content_hash": self.content_hash,
            "folder": str(self.folder),
        }

    def write(self) -> None:
        tmp = self.folder / (MANIFEST_FILE + ".tmp")
        tmp.write_text(json.dumps(self.to_json(), indent=1) + "\n")
        tmp.replace(self.folder / MANIFEST_FILE)

    def scenarios(self, on_error: Callable[[ReadError], None]) -> Iterator[Scenario]:
        """The benchmark's scenarios, item by item; a listed scenario that is not read is reported to `on_error`
        (with the item's own read failures), so that every listed scenario is accounted for."""
        for item in self.items:
            wanted, path = set(item.scenario_ids), self.root / item.path
            try:
                for scenario in read_item(path, get_source(item.format)):
                    if scenario.scenario_id in wanted:
                        wanted.discard(scenario.scenario_id)
                        yield scenario
            except ReadError as exc:
                on_error(exc)
            if wanted:
                on_error(ReadError(path, f"benchmark scenarios not read: {', '.join(sorted(wanted))}", len(wanted)))


def read_benchmark(folder: str | Path) -> Benchmark:
    """Read `bench.json` without checking any hash (`load_benchmark` checks them).

    Raises:
        ReadError: no readable benchmark manifest in `folder`.
    """
    folder = Path(folder)
    path = folder / MANIFEST_FILE
    try:
        data = json.loads(path.read_text())
        if data.get("kind") != KIND:
            raise ValueError(f"its kind is {data.get('kind')!r}")
        return Benchmark(
            folder=folder,
            name=data["name"],
            version=int(data["version"]),
            definition=data["definition"],
            group_by=data["group_by"],
            groups={k: list(v) for k, v in data["groups"].items()},
            items=[BenchItem(i["path"], i["format"], i["sha256"], tuple(i["scenario_ids"])) for i in data["items"]],
            data_root=data["data_root"],
            content_hash=data["content_hash"],
            details=data.get("details", {}),
        )
    except FileNotFoundError as exc:
        raise ReadError(
            path,
            f"no benchmark here; build one with `gendrive bench build NAME --out {folder}` ({', '.join(BENCHMARKS)})",
        ) from exc
    except (ValueError, KeyError, TypeError, AttributeError) as exc:  # JSONDecodeError is a ValueError
        raise ReadError(path, f"not a gendrive benchmark manifest ({type(exc).__name__}: {exc})") from exc


def load_benchmark(folder: str | Path) -> Benchmark:
    """Read a benchmark and verify it: a known name at the version this gendrive defines, every item present with
    its recorded hash, the ids consistent with the groups, and the recorded content hash.

    Raises:
        ReadError: naming what differs, with the command that rebuilds the benchmark.
    """
    bench = read_benchmark(folder)
    rebuild = f"rebuild it with `gendrive bench build {bench.name} --out {bench.folder}`"
    known = BENCHMARKS.get(bench.name)
    if known is None:
        raise ReadError(bench.folder, f"benchmark {bench.name!r} is not defined by this gendrive")
    if known.version != bench.version:
        raise ReadError(
            bench.folder, f"built as {bench.name} v{bench.version}, this gendrive defines v{known.version}: {rebuild}"
        )
    if bench.definition != json.loads(json.dumps(known.to_dict())):
        raise ReadError(bench.folder, f"its definition differs from {bench.name} v{bench.version}'s: {rebuild}")
    listed = sorted(i for item in bench.items for i in item.scenario_ids)
    grouped = sorted(i for ids in bench.groups.values() for i in ids)
    if listed != grouped:
        raise ReadError(
            bench.folder, f"{MANIFEST_FILE} was edited: its items and groups list other scenarios; {rebuild}"
        )
    for item in bench.items:
        path = bench.root / item.path
        if not path.exists():
            raise ReadError(path, f"a file of benchmark {bench.name} is missing; {rebuild}")
        if path_digest(path) != item.sha256:
            raise ReadError(path, f"changed since benchmark {bench.name} was built (SHA-256 differs); {rebuild}")
    if content_hash(bench.name, bench.version, bench.groups, bench.items) != bench.content_hash:
        raise ReadError(bench.folder, f"{MANIFEST_FILE} was edited: its content hash does not match; {rebuild}")
    return bench

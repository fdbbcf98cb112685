"""`gendrive data convert`: raw dataset files -> a converted dataset (shards + manifest + failure list).

Input items are found by `gendrive.data.reader.discover` and read in a process pool (spawn start method; one
worker runs inline). Workers encode their scenarios into shard rows; the parent writes them in input order into
`shard-NNNNN.arrow` files of about `shard_size` scenarios (an item's scenarios never straddle two shards) with
`gendrive.data.shards.write_shard_rows`, which is atomic.

Layout of the output directory:

- `shard-*.arrow`: the scenarios.
- `done.jsonl`: the resume log, one JSON line per written shard (or per batch of items that yielded nothing),
  appended after the shard is in place: the shard name and, for each input item it completes, the path, format,
  scenarios written and the failures. An item is done exactly when its line is complete, so a rerun skips it; a
  shard no complete line names (the run died between the two writes) is deleted on resume and its items redone:
  no duplicates, no loss.
- `failures.jsonl`: one line per input that could not be read (or per bad record group of a container):
  `path`, `format`, `reason`, `records` (how many scenarios it stands for).
- `source_options.json`: the readers' options (`-s FORMAT.KEY=VALUE`) the dataset is read with; a resume must give
  the same.
- `manifest.json`: inputs, counts, format versions, gendrive version and the options of the last run.

Counting: every input record is either written or failed (`read = written + failed`, for items and scenarios).
An item is written when at least one of its scenarios is; a container (a TFRecord with some bad records) counts
its good scenarios as written and its bad records (`ReadError.records`) as failed; scenarios with an empty
map are failures too (`gendrive.data.reader.read_item` rejects them). Files no format claims (`README.md`) are
listed as ignored, not as failures.
"""

from __future__ import annotations

import json
import os
import re
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from gendrive import __version__
from gendrive.data.errors import ReadError
from gendrive.data.outdir import claim_output_dir
from gendrive.data.parallel import ordered_map
from gendrive.data.reader import discover, read_item
from gendrive.data.serialize import FORMAT_VERSION
from gendrive.data.shards import MANIFEST, SCHEMA, dataset_shards, read_shard_index, shard_row, write_shard_rows
from gendrive.data.sources import get_source

DONE = "done.jsonl"
SOURCE_OPTIONS = "source_options.json"
KIND = "gendrive converted dataset"
FAILURES = "failures.jsonl"
_SHARD_NAME = re.compile(r"shard-(\d+)\.arrow$")


@dataclass
class ItemResult:
    """What one input item gave: encoded shard rows and failures (each a dict path, format, reason, records)."""

    path: str
    format: str
    rows: list[tuple] = field(default_factory=list)
    failures: list[dict] = field(default_factory=list)

    @property
    def failed_records(self) -> int:
        return sum(f["records"] for f in self.failures)


def read_item_rows(path: str, format: str, options: dict[str, Any] | None = None) -> ItemResult:
    """Read one input item into shard rows (runs in a worker process; never raises for bad input).

    Args:
        path: the item (a file, or a directory its format claims as a whole).
        format: the registered source name.
        options: the source's options (`Source.with_options`), already checked.
    """
    result = ItemResult(path=path, format=format)

    def fail(reason: str, records: int = 1) -> None:
        result.failures.append({"path": path, "format": format, "reason": reason, "records": int(records)})

    try:
        for scenario in read_item(Path(path), get_source(format, options)):
            result.rows.append(shard_row(scenario))
    except ReadError as exc:
        fail(exc.reason, exc.records)
    except Exception as exc:  # a reader bug must not stop the batch: report it with where it happened
        where = traceback.extract_tb(exc.__traceback__)[-1]
        fail(f"unexpected {type(exc).__name__} in {Path(where.filename).name}:{where.lineno}: {exc}")
    if not result.rows and not result.failures:
        fail("no scenarios in this input")
    return result


@dataclass
class ConvertSummary:
    """Counts of a converted dataset (over every run that wrote to it)."""

    items_read: int = 0
    items_written: int = 0
    items_failed: int = 0
    scenarios_read: int = 0
    scenarios_written: int = 0
    scenarios_failed: int = 0
    shards: int = 0
    ignored: list[str] = field(default_factory=list)
    skipped_done: int = 0
    duplicate_ids: int = 0

    def line(self) -> str:
        """`read = written + failed` for items and scenarios."""
        return (
            f"items: read {self.items_read} = written {self.items_written} + failed {self.items_failed}; "
            f"scenarios: read {self.scenarios_read} = written {self.scenarios_written} + "
            f"failed {self.scenarios_failed}"
        )

    def add(self, item: dict) -> None:
        """Count one completed item record (`path`, `format`, `scenarios`, `failed`)."""
        self.items_read += 1
        self.items_written += item["scenarios"] > 0
        self.items_failed += item["scenarios"] == 0
        self.scenarios_written += item["scenarios"]
        self.scenarios_failed += item["failed"]
        self.scenarios_read += item["scenarios"] + item["failed"]


@dataclass
class _State:
    """The resume log of an output directory."""

    lines: list[dict]
    next_shard: int

    @property
    def done_paths(self) -> set[str]:
        return {item["path"] for line in self.lines for item in line["items"]}


def _load_state(out: Path) -> _State:
    """Read `done.jsonl`, drop an incomplete last line, delete shards and temporary files no line names."""
    lines: list[dict] = []
    log = out / DONE
    if log.exists():
        for raw in log.read_text().splitlines():
            try:
                lines.append(json.loads(raw))
            except json.JSONDecodeError:
                continue  # a line cut by an interrupted run: its shard is an orphan, its items are redone
        log.write_text("".join(json.dumps(line) + "\n" for line in lines))
    named = {line["shard"] for line in lines if line["shard"]}
    for tmp in out.glob("shard-*.tmp"):
        tmp.unlink()
    for shard in dataset_shards(out):
        if shard.name not in named:
            shard.unlink()
    numbers = [int(m.group(1)) for name in named if (m := _SHARD_NAME.search(name))]
    return _State(lines=lines, next_shard=max(numbers, default=-1) + 1)


def _check_source_options(out: Path, source_options: dict[str, dict[str, Any]]) -> None:
    """Record the source options of a new dataset in `SOURCE_OPTIONS`; a resumed one must be read with the
    options its finished items were read with."""
    path, given = out / SOURCE_OPTIONS, json.loads(json.dumps(source_options))
    if not path.exists():
        _write_json_atomic(path, given)
        return
    before = json.loads(path.read_text())
    if before != given:
        raise ReadError(out, f"converted with source options {before}, now {given}: use the same, or another --out")


def _append_line(out: Path, line: dict) -> None:
    with open(out / DONE, "a") as f:
        f.write(json.dumps(line) + "\n")
        f.flush()
        os.fsync(f.fileno())


def _write_json_atomic(path: Path, obj, lines: bool = False) -> None:
    tmp = path.with_name(path.name + ".tmp")
    text = "".join(json.dumps(o) + "\n" for o in obj) if lines else json.dumps(obj, indent=2) + "\n"
    tmp.write_text(text)
    os.replace(tmp, path)


def _discover_all(
    sources: Iterable[str | Path], out: Path, format: str | None, source_options: dict[str, dict[str, Any]]
) -> tuple[list[tuple], list[str], list[ItemResult]]:
    """(item path, format name) pairs of every source, without the output directory; the ignored files (inside
    folders); the failed results of sources that are files no format claims."""
    items, ignored, rejected, seen = [], [], [], set()
    out = out.resolve()
    for src in sources:
        found = discover(src, format, source_options)
        for path, source in found.items:
            # a converted dataset is re-read shard by shard, so that no worker holds all of it
            paths = dataset_shards(path) if source.name == "gendrive" and path.is_dir() else [path]
            for resolved in (p.resolve() for p in paths):
                if resolved == out or resolved.is_relative_to(out) or str(resolved) in seen:
                    continue
                seen.add(str(resolved))
                items.append((str(resolved), source.name))
        ignored.extend(str(p.resolve()) for p in found.unclaimed if not p.resolve().is_relative_to(out))
        for error in found.rejected:
            path = str(Path(error.path).resolve())
            failure = {"path": path, "format": "unrecognised", "reason": error.reason, "records": 1}
            rejected.append(ItemResult(path=path, format="unrecognised", failures=[failure]))
    return items, ignored, rejected


def convert(
    sources: list[str | Path],
    out: str | Path,
    workers: int = 1,
    format: str | None = None,
    shard_size: int = 256,
    progress: Callable[[int, int], None] | None = None,
    source_options: dict[str, dict[str, Any]] | None = None,
) -> ConvertSummary:
    """Convert raw inputs into a dataset directory of shards; resumable (see the module docstring).

    Args:
        sources: files or directories to read.
        out: the output directory (created; a previous run's output there is resumed; a folder holding anything
            else is refused with a `ReadError`).
        workers: reader processes; 1 reads inline.
        format: force one format for every input (`gendrive.data.sources` names); None detects per item.
        shard_size: target scenarios per shard.
        progress: called as progress(items done, items to do) at the start and after every item.
        source_options: per-format reader options, {format: {key: value}} (`Source.with_options`: how logs are
            cut into scenarios); saved in the manifest, and a resume must give the same.

    Returns:
        The counts over the whole dataset (this run and the runs it resumed).
    """
    if shard_size < 1:
        raise ValueError(f"shard_size must be >= 1, got {shard_size}")
    source_options = source_options or {}
    items, ignored, rejected = _discover_all(sources, Path(out), format, source_options)  # checks the options
    out = claim_output_dir(out, KIND, markers=(DONE,))
    _check_source_options(out, source_options)
    state = _load_state(out)
    done = state.done_paths
    todo = [(path, fmt, source_options.get(fmt)) for path, fmt in items if path not in done]
    if progress:
        progress(0, len(todo))
    rows: list[tuple] = []
    pending = [result for result in rejected if result.path not in done]
    skipped = len(items) - len(todo) + len(rejected) - len(pending)

    def flush() -> None:
        name = None
        if rows:
            name = f"shard-{state.next_shard:05d}.arrow"
            write_shard_rows(out / name, rows)
            state.next_shard += 1
        line = {
            "shard": name,
            "scenarios": len(rows),
            "items": [
                {"path": r.path, "format": r.format, "scenarios": len(r.rows), "failed": r.failed_records}
                for r in pending
            ],
            "failures": [f for r in pending for f in r.failures],
        }
        _append_line(out, line)
        state.lines.append(line)
        rows.clear()
        pending.clear()

    for count, result in enumerate(ordered_map(read_item_rows, todo, workers), start=1):
        pending.append(result)
        rows.extend(result.rows)
        if len(rows) >= shard_size:
            flush()
        if progress:
            progress(count, len(todo))
    if pending:
        flush()

    summary = _summarise(out, state, ignored, skipped=skipped)
    _write_json_atomic(out / FAILURES, [f for line in state.lines for f in line["failures"]], lines=True)
    _write_manifest(out, summary, sources, state, workers, format, shard_size, source_options)
    return summary


def _summarise(out: Path, state: _State, ignored: list[str], skipped: int) -> ConvertSummary:
    summary = ConvertSummary(ignored=ignored, skipped_done=skipped)
    for line in state.lines:
        for item in line["items"]:
            summary.add(item)
    ids: set[tuple[str, str]] = set()
    for shard in dataset_shards(out):
        summary.shards += 1
        for row in read_shard_index(shard):
            key = (row["source"], row["scenario_id"])
            summary.duplicate_ids += key in ids
            ids.add(key)
    return summary


def _write_manifest(
    out: Path,
    summary: ConvertSummary,
    sources: list,
    state: _State,
    workers: int,
    format: str | None,
    shard_size: int,
    source_options: dict[str, dict[str, Any]],
) -> None:
    """The manifest of the whole dataset: the inputs and sources of every run that wrote to it, not only this one."""
    previous = json.loads((out / MANIFEST).read_text()) if (out / MANIFEST).exists() else {}

    def union(before: list[str], now: list[str]) -> list[str]:
        return list(dict.fromkeys([*before, *now]))

    by_format: dict[str, int] = {}
    for item in (item for line in state.lines for item in line["items"]):
        by_format[item["format"]] = by_format.get(item["format"], 0) + 1
    counts = asdict(summary)
    ignored = union(previous.get("inputs", {}).get("ignored", []), counts.pop("ignored"))
    counts.pop("skipped_done")
    manifest = {
        "kind": KIND,
        "gendrive_version": __version__,
        "format_versions": {"scenario_payload": FORMAT_VERSION, "shard_columns": SCHEMA.names},
        "updated": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "options": {
            "sources": union(previous.get("options", {}).get("sources", []), [str(Path(x).resolve()) for x in sources]),
            "out": str(out.resolve()),
            "workers": workers,
            "format": format,
            "shard_size": shard_size,
            "source_options": source_options,
        },
        "inputs": {"items": sum(by_format.values()), "by_format": by_format, "ignored": ignored},
        "counts": counts,
        "summary": summary.line(),
        "shards": [p.name for p in dataset_shards(out)],
        "files": {"failures": FAILURES, "resume_log": DONE},
    }
    _write_json_atomic(out / MANIFEST, manifest)

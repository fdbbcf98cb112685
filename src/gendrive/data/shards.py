"""Dataset shards: many scenarios per file, as Arrow IPC (Feather v2) tables with one row per scenario.

Columns: `scenario_id`, `source`, `map_name`, `tags` (list<string>), `num_agents`, `num_steps`, `payload`
(`encode_scenario` bytes). The small columns can be read without decoding any payload (`data info`), and a row is
decoded on its own. A converted dataset is a directory of `shard-*.arrow` files plus `manifest.json`.
"""

from __future__ import annotations

import json
import os
from collections.abc import Collection, Iterable, Iterator
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.ipc as ipc

from gendrive.data.errors import ReadError
from gendrive.data.scenario import Scenario
from gendrive.data.serialize import decode_scenario, encode_scenario

SHARD_GLOB = "shard-*.arrow"
MANIFEST = "manifest.json"

SCHEMA = pa.schema(
    [
        ("scenario_id", pa.string()),
        ("source", pa.string()),
        ("map_name", pa.string()),
        ("tags", pa.list_(pa.string())),
        ("num_agents", pa.int32()),
        ("num_steps", pa.int32()),
        ("payload", pa.large_binary()),
    ]
)


def shard_row(scenario: Scenario) -> tuple:
    """One shard row (the values of `SCHEMA`'s columns, payload encoded), e.g. made in a worker process."""
    s = scenario
    return (s.scenario_id, s.source, s.map_name, list(s.tags), s.num_agents, s.num_steps, encode_scenario(s))


def write_shard(path: str | Path, scenarios: Iterable[Scenario]) -> int:
    """Write scenarios to one shard atomically (a temporary file renamed into place). Returns the row count."""
    return write_shard_rows(path, [shard_row(s) for s in scenarios])


def write_shard_rows(path: str | Path, rows: list[tuple]) -> int:
    """Write rows made by `shard_row` to one shard atomically. Returns the row count."""
    path = Path(path)
    table = pa.Table.from_arrays(
        [pa.array([r[i] for r in rows], type=SCHEMA.field(i).type) for i in range(len(SCHEMA))], schema=SCHEMA
    )
    tmp = path.with_name(path.name + ".tmp")
    with pa.OSFile(str(tmp), "wb") as sink, ipc.new_file(sink, SCHEMA) as writer:
        writer.write_table(table)
    os.replace(tmp, path)
    return len(rows)


def _open(path: Path) -> pa.Table:
    try:
        with pa.memory_map(str(path), "r") as source:
            table = ipc.open_file(source).read_all()
    except (pa.ArrowInvalid, OSError) as exc:
        raise ReadError(path, f"not a readable gendrive shard ({exc})") from exc
    if not table.schema.equals(SCHEMA):
        raise ReadError(path, "shard columns differ from the gendrive shard schema")
    return table


def read_shard_index(path: str | Path) -> list[dict]:
    """The small columns of every row, without decoding payloads."""
    table = _open(Path(path)).drop_columns(["payload"])
    return table.to_pylist()


def read_shard_rows(path: str | Path, ids: Collection[str]) -> list[tuple]:
    """The rows whose scenario id is in `ids`, in the file's order, as `shard_row` makes them (payload still
    encoded): copying scenarios between shards this way keeps their bytes."""
    table = _open(Path(path))
    table = table.filter(pc.is_in(table.column("scenario_id"), value_set=pa.array(sorted(ids), pa.string())))
    return [tuple(row[name] for name in SCHEMA.names) for row in table.to_pylist()]


def read_shard(path: str | Path, start: int = 0, stop: int | None = None) -> Iterator[Scenario]:
    """Decode the scenarios of a shard (rows [start, stop), all by default).

    A row that does not decode is skipped and reading goes on; after the last row a `ReadError` lists the bad
    rows (the container contract of `gendrive.data.sources.base.Source`).
    """
    path = Path(path)
    payloads = _open(path).column("payload")
    bad = []
    for i in range(start, len(payloads) if stop is None else min(stop, len(payloads))):
        try:
            scenario = decode_scenario(payloads[i].as_py())
        except ValueError as exc:
            bad.append(f"row {i}: {exc}")
            continue
        yield scenario
    if bad:
        raise ReadError(path, f"{len(bad)} bad row(s): " + "; ".join(bad), records=len(bad))


def is_dataset_dir(path: str | Path) -> bool:
    """A converted dataset: a directory holding shards (with or without a manifest)."""
    path = Path(path)
    return path.is_dir() and ((path / MANIFEST).exists() or any(path.glob(SHARD_GLOB)))


def dataset_shards(path: str | Path) -> list[Path]:
    return sorted(Path(path).glob(SHARD_GLOB))


def read_manifest(path: str | Path) -> dict:
    manifest = Path(path) / MANIFEST
    return json.loads(manifest.read_text()) if manifest.exists() else {}

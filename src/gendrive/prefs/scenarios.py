"""The source scenarios of cache samples, found again from what a sample cache records.

A cache's manifest keeps, per sample, the scenario id and step, and the source it was built from (`source.path`: a
converted dataset or raw files, with the reader options in `options.source_options`). The checks and judges need
the scenario itself (its map, route and the logged ego), so `gendrive prefs generate` copies each scenario it
generates from into the preference store once:

* from a converted dataset, the rows of the wanted ids are copied from their shards as stored (no decoding:
  `read_shard_rows`);
* from raw files, every input item is read with the cache's reader options and the wanted scenarios are encoded.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

from gendrive.data.errors import ReadError
from gendrive.data.reader import discover, read_item
from gendrive.data.serialize import encode_scenario
from gendrive.data.shards import SCHEMA, dataset_shards, is_dataset_dir, read_shard_index, read_shard_rows


def cache_source(manifest: dict) -> tuple[Path, dict]:
    """The source a cache was built from, and its reader options.

    Raises:
        ReadError: the source is gone.
    """
    source = Path(manifest["source"]["path"])
    if not source.exists():
        raise ReadError(
            source,
            "the sample cache was built from here and it is gone: the scenarios (maps, routes) of its samples are "
            "needed; restore it or rebuild the cache",
        )
    return source, manifest["options"].get("source_options", {})


def scenario_payloads(
    manifest: dict, wanted: set[str], on_error: Callable[[ReadError], None]
) -> Iterator[tuple[str, str, bytes]]:
    """(scenario id, the file it came from, `encode_scenario` bytes) of each wanted scenario of a cache's source.

    Items that cannot be read go to `on_error`, as does a final `ReadError` listing the wanted ids not found.
    """
    source, options = cache_source(manifest)
    left = set(wanted)
    if is_dataset_dir(source):
        payload = SCHEMA.names.index("payload")
        for shard in dataset_shards(source):
            here = {row["scenario_id"] for row in read_shard_index(shard)} & left
            if here:
                for row in read_shard_rows(shard, here):
                    left.discard(row[0])
                    yield row[0], str(shard), row[payload]
    else:
        for path, src in discover(source, source_options=options).items:
            if not left:
                break
            try:
                for scenario in read_item(path, src):
                    if scenario.scenario_id in left:
                        left.discard(scenario.scenario_id)
                        yield scenario.scenario_id, str(path), encode_scenario(scenario)
            except ReadError as exc:
                on_error(exc)
    if left:
        on_error(
            ReadError(
                source, f"{len(left)} scenario(s) of the cache not found: {', '.join(sorted(left)[:5])}", len(left)
            )
        )

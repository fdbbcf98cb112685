"""The `womd` source: Waymo Open Motion Dataset TFRecord files, read without TensorFlow.

WOMD comes in two flavours of the same scenes: `Scenario` protos (`convert`) and `tf.Example`s (`example`). A file
holds one flavour; its first good record says which, and every record of the file is converted as that flavour.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import NamedTuple

from google.protobuf.message import DecodeError

from gendrive.data.errors import ReadError, ScenarioError
from gendrive.data.scenario import Scenario
from gendrive.data.sources.base import Source, register
from gendrive.data.sources.waymo.convert import scenario_from_record
from gendrive.data.sources.waymo.example import scenario_from_example
from gendrive.data.sources.waymo.schema import Example
from gendrive.data.sources.waymo.tfrecord import HEADER_BYTES, BadRecord, Record, is_tfrecord_header, iter_records

# WOMD shard names: training.tfrecord-00000-of-01000, *.tfrecord
_NAME = re.compile(r"\.tfrecord(-\d+-of-\d+)?$")
# key prefixes of the tf.Example flavour (waymo-open-dataset tutorial/tutorial_motion.ipynb; `example` module)
_EXAMPLE_KEY_PREFIXES = ("state/", "roadgraph_samples/", "traffic_light_state/", "scenario/")


def is_tf_example(data: bytes) -> bool:
    """True when a record holds a WOMD `tf.Example` rather than a `Scenario`."""
    try:
        keys = list(Example.FromString(data).features.feature)
    except DecodeError:
        return False
    return any(k.startswith(_EXAMPLE_KEY_PREFIXES) for k in keys)


class _Flavour(NamedTuple):
    """One WOMD record flavour: what to call it in messages and its converter (data, path, record index)."""

    label: str
    convert: Callable[[bytes, Path, int], Scenario]


_SCENARIO = _Flavour("Waymo Scenario proto", scenario_from_record)
_EXAMPLE = _Flavour("WOMD tf.Example", scenario_from_example)


class WaymoScenarioRecords(Source):
    name = "womd"
    description = "Waymo Open Motion Dataset TFRecord files, Scenario protos or tf.Examples (no TensorFlow needed)"

    def claims(self, path: Path) -> bool:
        if not path.is_file():
            return False
        if _NAME.search(path.name):
            return True
        with path.open("rb") as f:
            return is_tfrecord_header(f.read(HEADER_BYTES))

    def read(self, path: Path) -> Iterator[Scenario]:
        """Yield the scenario of every good record; then, if some records were bad, raise one `ReadError` that
        lists them all (framing, checksum, decoding or content), so none is dropped silently."""
        bad: list[BadRecord] = []
        seen = 0
        flavour: _Flavour | None = None
        for item in iter_records(path):
            seen += 1
            if isinstance(item, BadRecord):
                bad.append(item)
                continue
            flavour = flavour or (_EXAMPLE if is_tf_example(item.data) else _SCENARIO)
            scenario = self._convert(path, item, bad, flavour)
            if scenario is not None:
                yield scenario
        if bad:
            listed = "; ".join(b.describe() for b in bad[:10]) + ("; ..." if len(bad) > 10 else "")
            raise ReadError(path, f"{len(bad)} of {seen} records unreadable: {listed}", records=len(bad))
        if seen == 0:
            raise ReadError(path, "empty file: no TFRecord records")

    @staticmethod
    def _convert(path: Path, record: Record, bad: list[BadRecord], flavour: _Flavour) -> Scenario | None:
        try:
            return flavour.convert(record.data, path, record.index)
        except DecodeError as exc:
            bad.append(BadRecord(record.index, record.offset, f"not a {flavour.label} ({exc})"))
        except ScenarioError as exc:
            bad.append(BadRecord(record.index, record.offset, f"invalid scenario: {exc}"))
        except (ValueError, IndexError, KeyError) as exc:  # as `read_item` does for a whole file
            bad.append(BadRecord(record.index, record.offset, f"cannot convert: {type(exc).__name__}: {exc}"))
        return None


register(WaymoScenarioRecords())

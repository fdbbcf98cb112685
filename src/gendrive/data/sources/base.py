"""The interface every data source implements, and the registry `read_scenarios` looks formats up in."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from gendrive.data.scenario import Scenario


class Source(ABC):
    """One on-disk format. Stateless: `claims` decides whether a path is an input item of this format (a file, or
    a directory for formats that span several files), `read` turns an item into scenarios.

    A reader raises `gendrive.data.errors.ReadError(path, reason)` for input it cannot read. A container of many
    scenarios (a TFRecord file, a nuPlan log) that holds some bad records yields the good ones and then raises a
    `ReadError` listing the bad records, so the caller reports them and nothing is dropped silently.
    """

    #: short format name, used by `format=` and in failure reports
    name: str = ""
    #: one line for `--help` and the docs
    description: str = ""

    @abstractmethod
    def claims(self, path: Path) -> bool:
        """True when `path` (a file or a directory) is an input item of this format. Must be cheap: look at the
        name and, at most, the first bytes; only a file those admit may be loaded to tell (ScenarioNet pickles of
        another name)."""

    @abstractmethod
    def read(self, path: Path) -> Iterator[Scenario]:
        """Yield the scenarios of one input item."""

    def with_options(self, **options: Any) -> Source:
        """This source reading with `options` (e.g. how a long log is cut into scenarios): a new instance for a
        source that has options, `ValueError` for a key it does not take. This base takes none."""
        if options:
            raise ValueError(f"format {self.name!r} takes no options (given {', '.join(sorted(options))})")
        return self


_REGISTRY: dict[str, Source] = {}


def register(source: Source) -> Source:
    """Add a source to the registry (rejects duplicate names)."""
    if not source.name:
        raise ValueError("a source needs a name")
    if source.name in _REGISTRY:
        raise ValueError(f"source {source.name!r} is already registered")
    _REGISTRY[source.name] = source
    return source


def get_source(name: str, options: dict[str, Any] | None = None) -> Source:
    """The registered source `name`, configured with `options` (`Source.with_options`) when given."""
    try:
        source = _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown format {name!r}; known formats: {', '.join(sorted(_REGISTRY))}") from None
    return source.with_options(**options) if options else source


def all_sources() -> list[Source]:
    return list(_REGISTRY.values())

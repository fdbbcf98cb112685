"""`read_scenarios`: the one entry point from files on disk to `Scenario` objects."""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gendrive.data.errors import ReadError, ScenarioError
from gendrive.data.scenario import Scenario
from gendrive.data.shards import is_dataset_dir
from gendrive.data.sources import Source, all_sources, get_source

log = logging.getLogger(__name__)
UNRECOGNISED = "unrecognised format (no reader claims this file); pass format= (--format) to force one"


def detect_source(path: Path) -> Source | None:
    """The first registered source that claims `path`, or None."""
    for source in all_sources():
        if source.claims(path):
            return source
    return None


def configure_sources(source_options: dict[str, dict[str, Any]] | None) -> dict[str, Source]:
    """The formats `source_options` ({format: {key: value}}) name, each configured with its options.

    Raises:
        ValueError: an unknown format, or an option its format does not take (`Source.with_options`).
    """
    return {name: get_source(name, options) for name, options in (source_options or {}).items()}


def check_source_options(path: str | Path, source_options: dict[str, dict[str, Any]] | None) -> None:
    """Check reader options before a job reads `path` with them (`configure_sources`); a converted dataset takes
    none: its scenarios were read when it was converted (with the options its manifest records).

    Raises:
        ValueError: a bad format or option, or options given for a converted dataset.
    """
    configure_sources(source_options)
    if source_options and is_dataset_dir(Path(path)):
        raise ValueError(
            f"{path} is a converted dataset: reader options apply to raw files (give them to `gendrive data "
            "convert`, or read the raw files instead)"
        )


@dataclass
class Discovery:
    """The input items found under a path: (item, source) pairs, the files inside a folder that no format claims
    (not data: `README.md`), and the error for the path itself when it is a file no format claims."""

    items: list[tuple[Path, Source]] = field(default_factory=list)
    unclaimed: list[Path] = field(default_factory=list)
    rejected: list[ReadError] = field(default_factory=list)


def discover(
    path: str | Path, format: str | None = None, source_options: dict[str, dict[str, Any]] | None = None
) -> Discovery:
    """Walk `path` (a file or directory, sorted, depth first) into input items.

    A directory that a format claims as a whole (an Argoverse 2 scenario folder, a converted dataset) is one item.
    With `format`, that format alone is asked; a file it does not claim is still an item of that format, so that
    a forced format reports a wrong file as a failure instead of skipping it. `source_options` ({format: {key:
    value}}, `Source.with_options`) configure the sources of the items; they are checked first (`ValueError`).
    """
    path = Path(path)
    configured = configure_sources(source_options)
    if not path.exists():
        raise ReadError(path, "no such file or directory")
    found = Discovery()
    forced = (configured.get(format) or get_source(format)) if format else None

    def visit(p: Path, top: bool) -> None:
        source = forced if forced and forced.claims(p) else (None if forced else detect_source(p))
        source = configured.get(source.name, source) if source is not None else None
        if source is not None:
            found.items.append((p, source))
        elif p.is_dir():
            for child in sorted(p.iterdir()):
                if not child.name.startswith("."):
                    visit(child, False)
        elif forced is not None and top:
            found.items.append((p, forced))
        elif top:
            found.rejected.append(ReadError(p, UNRECOGNISED))
        else:
            found.unclaimed.append(p)

    visit(path, True)
    return found


def read_item(path: Path, source: Source) -> Iterator[Scenario]:
    """Read one item, turning any failure into a `ReadError` that names the file and the reason.

    Scenarios whose map is empty (no lanes, lines or areas: nothing to drive on) are rejected here, for every
    source: the item's other scenarios are still yielded, then a `ReadError` lists the rejected ones.
    """
    empty: list[str] = []
    failure: ReadError | None = None
    try:
        for scenario in source.read(path):
            if scenario.map.is_empty():
                empty.append(scenario.scenario_id)
            else:
                yield scenario
    except ReadError as exc:
        failure = exc
    except ScenarioError as exc:
        failure = ReadError(path, f"invalid scenario: {exc}")
    except (OSError, ValueError, KeyError, IndexError, TypeError, EOFError) as exc:
        failure = ReadError(path, f"cannot read as {source.name}: {type(exc).__name__}: {exc}")
    if empty:
        # reported together with the source's own failure, if any, so that neither is lost
        shown = ", ".join(repr(s) for s in empty[:5]) + (f" and {len(empty) - 5} more" if len(empty) > 5 else "")
        reason = f"empty map (no lanes, road lines, road edges, crosswalks or drivable areas) in {shown}"
        if failure is None:
            failure = ReadError(path, reason, records=len(empty))
        else:
            failure = ReadError(failure.path, f"{failure.reason}; {reason}", records=failure.records + len(empty))
    if failure is not None:
        raise failure


def read_scenarios(
    path: str | Path,
    format: str | None = None,
    on_error: Callable[[ReadError], None] | None = None,
    progress: Callable[[int, int], None] | None = None,
    source_options: dict[str, dict[str, Any]] | None = None,
) -> Iterator[Scenario]:
    """Yield the scenarios in a file or a directory, the format detected automatically.

    Args:
        path: a file, a multi-file item (e.g. an Argoverse 2 scenario folder) or a directory to walk.
        format: force one format (`gendrive.data.sources.get_source` names); None detects per item.
        on_error: called with the `ReadError` of each item that fails (a file no format claims included). When
            None, a failure raises if `path` is a single item and is logged as a warning (then reading goes on)
            if `path` is a directory of items.
        progress: called as `progress(done, total)` after each input item (read or failed), e.g. to drive a
            progress bar.
        source_options: per-format reader options, {format: {key: value}} (`Source.with_options`), e.g.
            `{"av2_sensor": {"future": 15.0}}` to cut sensor logs into 2 s + 15 s scenarios.

    Example:
        >>> from gendrive.data import read_scenarios
        >>> for scenario in read_scenarios("../shared/data/womd_gpudrive_json"):  # doctest: +SKIP
        ...     print(scenario.scenario_id, scenario.num_agents)
    """
    found = discover(path, format, source_options)
    single = len(found.items) == 1 and Path(path) == found.items[0][0]
    for rejected in found.rejected:
        if on_error is None:
            raise rejected
        on_error(rejected)
    for done, (item, source) in enumerate(found.items, start=1):
        try:
            yield from read_item(item, source)
        except ReadError as exc:
            if on_error is not None:
                on_error(exc)
            elif single:
                raise
            else:
                log.warning("skipping %s", exc)
        if progress is not None:
            progress(done, len(found.items))

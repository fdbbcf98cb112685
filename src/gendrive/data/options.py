"""Options given as `key=value` strings on command lines (readers' and planners' options), and options applied to
a frozen config dataclass."""

from __future__ import annotations

import dataclasses
import json
from typing import Any, TypeVar

C = TypeVar("C")


def parse_key_values(items: tuple[str, ...] | list[str]) -> dict[str, Any]:
    """`key=value` strings -> options; a value is parsed as JSON (numbers, true/false, null, lists) when it can
    be, else kept as a string (`select=pdm`); lists become tuples (hashable, like the configs' fields)."""
    options: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"options are key=value, got {item!r}")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        options[key.strip()] = tuple(value) if isinstance(value, list) else value
    return options


def replace_fields(config: C, options: dict[str, Any], owner: str) -> C:
    """`dataclasses.replace(config, **options)`, with a `ValueError` naming `owner` and its fields for an unknown
    key."""
    known = [f.name for f in dataclasses.fields(config)]
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise ValueError(f"{owner} takes no option {', '.join(unknown)}; its options: {', '.join(known)}")
    return dataclasses.replace(config, **options)


def parse_source_options(items: tuple[str, ...] | list[str]) -> dict[str, dict[str, Any]]:
    """`FORMAT.KEY=VALUE` strings (`av2_sensor.future=15`) -> {format: {key: value}}, values as in
    `parse_key_values`."""
    options: dict[str, dict[str, Any]] = {}
    for key, value in parse_key_values(items).items():
        fmt, dot, name = key.partition(".")
        if not dot or not fmt or not name:
            raise ValueError(f"source options are FORMAT.KEY=VALUE (e.g. av2_sensor.future=15), got {key!r}")
        options.setdefault(fmt, {})[name] = value
    return options

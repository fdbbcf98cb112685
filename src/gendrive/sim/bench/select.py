"""Deterministic, balanced selection of benchmark scenarios from a tagged pool.

Types are filled rarest first (fewest pool scenarios carrying the tag; ties in the benchmark's type order), so a
scenario that carries a rare and a common tag goes to the rare type. Within a type the candidates not taken yet
are ordered by a salted SHA-256 of their id, a fixed pseudo-random order that spreads the choice over all towns
(the pool's own order would take the first towns' scenarios), and the first `per_type` are taken. A type with
fewer candidates gets all of them and its shortfall is reported.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Selection:
    """The chosen scenarios.

    Attributes:
        groups: type -> selected scenario ids (sorted), in the benchmark's type order.
        available: type -> pool scenarios carrying the tag.
        short: type -> scenarios missing to reach `per_type` (types that reached it are absent).
    """

    groups: dict[str, list[str]]
    available: dict[str, int]
    short: dict[str, int]


def hash_order(scenario_id: str, salt: str) -> str:
    """The sort key of `scenario_id` in the selection's pseudo-random order."""
    return hashlib.sha256(f"{salt}/{scenario_id}".encode()).hexdigest()


def balanced(tags: Mapping[str, Sequence[str]], types: Sequence[str], per_type: int, salt: str) -> Selection:
    """Select up to `per_type` scenarios of each type, each scenario at most once (module docstring).

    Args:
        tags: pool scenario id -> its tags.
        types: the types to balance over.
        per_type: scenarios wanted per type.
        salt: mixed into the order (the benchmark's name and version), so benchmarks do not share an order.

    Returns:
        The selection.
    """
    available = {t: sum(t in tagged for tagged in tags.values()) for t in types}
    taken: set[str] = set()
    chosen: dict[str, list[str]] = {}
    for t in sorted(types, key=lambda t: (available[t], list(types).index(t))):
        candidates = sorted(
            (i for i, tagged in tags.items() if t in tagged and i not in taken), key=lambda i: hash_order(i, salt)
        )
        chosen[t] = sorted(candidates[:per_type])
        taken.update(chosen[t])
    short = {t: per_type - len(chosen[t]) for t in types if len(chosen[t]) < per_type}
    return Selection(groups={t: chosen[t] for t in types}, available=available, short=short)

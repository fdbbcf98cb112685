"""Evaluations that are not redone: `evaluate_once` reuses a finished `gendrive eval` result folder made with the
same settings (Table I rows, Table III sweeps: a rerun carries on with the rows that are not finished).

An evaluation has finished when its `summary.json` is there (`gendrive.sim.evaluate.evaluate` writes it last);
it was made with the same settings when the `eval` settings the summary records equal the asked ones, leaving out
how the work was spread (`workers`, `ray_address`: the results do not depend on them); a setting added to
`EvalConfig` after the summary was written counts as its default there (`horizon_s`: the whole scenario).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import MISSING, asdict, fields
from pathlib import Path
from typing import Any

from gendrive.sim.evaluate import EvalConfig, evaluate

#: `EvalConfig` fields that do not change an evaluation's results
NOT_COMPARED = ("workers", "ray_address")
SUMMARY_FILE = "summary.json"


def _settings(config: dict[str, Any]) -> dict[str, Any]:
    """The compared settings of an `EvalConfig` as summary.json stores them (JSON types)."""
    return {k: v for k, v in config.items() if k not in NOT_COMPARED}


def finished_summary(config: EvalConfig, out: str | Path) -> dict[str, Any] | None:
    """The summary of an evaluation of `config` that finished in `out`; None when there is none, or it was made
    with other settings (or its summary does not read)."""
    path = Path(out) / SUMMARY_FILE
    try:
        summary = json.loads(path.read_text())
        stored = summary["config"]["eval"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    asked = json.loads(json.dumps(asdict(config), default=str))
    defaults = {f.name: f.default for f in fields(EvalConfig) if f.default is not MISSING}
    return summary if _settings({**defaults, **stored}) == _settings(asked) else None


def evaluate_once(
    config: EvalConfig, out: str | Path, progress: Callable[[int, int | None], None] | None = None
) -> tuple[dict[str, Any], bool]:
    """`evaluate(config, out, progress)` unless it finished there before with the same settings.

    Returns:
        (the summary, True when it was reused).
    """
    summary = finished_summary(config, out)
    if summary is not None:
        return summary, True
    return evaluate(config, out, progress), False

"""Per-scenario result rows of an evaluation: `scenarios.csv` written and read back, and the figures summarised
over them with bootstrap intervals, overall, per scenario type and per source.

Scenario types of a row: under a SUMO benchmark, the one type the benchmark selected the scenario for
(`scenario_type`, so the per-type counts add up to the scenarios scored); otherwise every tag of the scenario
(`tags`: a scenario counts under each of its tags, real-data tags included).
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gendrive.data.errors import ReadError
from gendrive.sim.metrics import CLS_METRICS, TABLE_COLUMNS
from gendrive.sim.stats import BootstrapConfig, bootstrap_interval

#: summary figure -> the row column it is the mean of (the paper's Table I columns)
FIGURES = {"score": "score", **TABLE_COLUMNS}
TAG_SEPARATOR = ";"
CSV_COLUMNS = (
    "scenario_id",
    "source",
    "path",
    "scenario_type",
    "tags",
    "score",
    *CLS_METRICS,
    "simulation_s",
    "metrics_s",
    "planning_s_mean",
    "sumo_backend",
    "error",
    "skipped",
)
_NUMERIC = ("score", *CLS_METRICS, "simulation_s", "metrics_s", "planning_s_mean")


def write_rows(path: str | Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Write result rows as `scenarios.csv` (`CSV_COLUMNS`, missing values empty)."""
    with Path(path).open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_COLUMNS, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: row.get(k, "") for k in CSV_COLUMNS})


def read_rows(path: str | Path) -> list[dict[str, Any]]:
    """Read a `scenarios.csv` back: numbers as floats for scored rows (files of earlier versions, without the
    type columns, read with those columns empty).

    Raises:
        ReadError: the file is missing or lacks the columns every version wrote.
    """
    path = Path(path)
    if not path.is_file():
        raise ReadError(path, "no scenarios.csv here: give the output folder of a `gendrive eval` run")
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        missing = {"scenario_id", "source", "score", "error", *CLS_METRICS} - set(reader.fieldnames or ())
        if missing:
            raise ReadError(path, f"not a gendrive eval scenarios.csv: columns {sorted(missing)} are missing")
        rows = [dict(row) for row in reader]
    for row in rows:
        row.setdefault("scenario_type", "")
        row.setdefault("tags", "")
        row.setdefault("skipped", "")
        if is_scored(row):
            for key in _NUMERIC:
                if row.get(key, "") != "":
                    row[key] = float(row[key])
    return rows


def is_scored(row: Mapping[str, Any]) -> bool:
    """A row with scores: neither failed (`error`) nor left out as a class (`skipped`, e.g. no future to simulate)."""
    return not row.get("error") and not row.get("skipped")


def scenario_types(row: Mapping[str, Any]) -> tuple[str, ...]:
    """The types a row counts under (module docstring)."""
    if row.get("scenario_type"):
        return (str(row["scenario_type"]),)
    return tuple(t for t in str(row.get("tags", "")).split(TAG_SEPARATOR) if t)


def figures(rows: Sequence[Mapping[str, Any]], config: BootstrapConfig) -> dict[str, Any]:
    """`count`, the mean of each of `FIGURES` and their bootstrap intervals (`ci`) over scored rows."""
    if not rows:
        return {"count": 0, **dict.fromkeys(FIGURES), "ci": dict.fromkeys(FIGURES)}
    values = np.array([[float(r[column]) for column in FIGURES.values()] for r in rows])  # (n, F)
    interval = bootstrap_interval(values, config)  # (2, F)
    means = values.mean(axis=0)
    return {
        "count": len(rows),
        **{name: float(means[k]) for k, name in enumerate(FIGURES)},
        "ci": {name: [float(interval[0, k]), float(interval[1, k])] for k, name in enumerate(FIGURES)},
    }


def grouped(rows: Sequence[Mapping[str, Any]], by: str) -> dict[str, list[Mapping[str, Any]]]:
    """Rows per scenario type (`by="type"`, `scenario_types`) or per `source` (`by="source"`), groups sorted."""
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for row in rows:
        for key in scenario_types(row) if by == "type" else (str(row["source"]),):
            groups.setdefault(key, []).append(row)
    return dict(sorted(groups.items()))


def type_rule(rows: Sequence[Mapping[str, Any]]) -> str:
    """How `by_type` groups these rows, in words (module docstring)."""
    if any(row.get("scenario_type") for row in rows):
        return "benchmark: each scenario counts under the one type the benchmark selected it for"
    return "tags: a scenario counts under each of its tags"


def uncertainty_summary(rows: Sequence[Mapping[str, Any]], config: BootstrapConfig) -> dict[str, Any]:
    """The summary entries added to the means: intervals (`ci`), the bootstrap settings, and the figures per
    scenario type and per source, each with its count and intervals.

    Args:
        rows: the scored rows.
        config: bootstrap settings.
    """
    return {
        "ci": figures(rows, config)["ci"],
        "bootstrap": config.to_dict(),
        "by_type_rule": type_rule(rows),
        "by_type": {key: figures(group, config) for key, group in grouped(rows, "type").items()},
        "by_source": {key: figures(group, config) for key, group in grouped(rows, "source").items()},
    }

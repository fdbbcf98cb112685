"""Two evaluation runs compared scenario by scenario (`gendrive compare RUN_A RUN_B`).

Rows of the two `scenarios.csv` files are paired by (scenario id, source). Only scenarios scored in both runs are
compared; those in one run only and those scored in one run but failed in the other are counted and reported.
For the score, collision and progress, the mean difference B - A gets a paired bootstrap interval and a paired
sign-flip test (`gendrive.sim.stats.paired_comparison`): the difference is significant at 95 % when p < 0.05.
The same is done per scenario type (types as run A's rows give them, `gendrive.sim.results.scenario_types`).
Runs of either aggregation compare (CLS-NR: log-replay agents, CLS-R: reactive agents, `summary.json`'s
`aggregation`); a CLS-R run against a CLS-NR run measures what reactive agents change, which is said in a warning.
With nine types, one of nine tests at 5 % is expected to come out significant by chance in about a third of
comparisons of equal planners: read a single significant type with that in mind.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gendrive.data.errors import ReadError
from gendrive.sim.metrics import AGGREGATIONS
from gendrive.sim.results import FIGURES, is_scored, read_rows, scenario_types
from gendrive.sim.stats import BootstrapConfig, PairedComparison, paired_comparison

Key = tuple[str, str]  # (scenario id, source)


@dataclass(frozen=True)
class RunComparison:
    """B against A.

    Attributes:
        run_a, run_b: the result folders.
        planners: (planner of A, planner of B), from their summaries ("" when absent).
        aggregations: (aggregation of A, of B): CLS-NR or CLS-R (`summary_aggregation`).
        paired: scenarios scored in both runs.
        only_a, only_b: scenario ids in one run only.
        errored_a, errored_b: scenarios of both runs that failed in A (resp. B) and are not compared.
        overall: figure -> the comparison over all paired scenarios.
        by_type: scenario type -> figure -> the comparison over its paired scenarios.
        bootstrap: how intervals and tests were computed.
        warnings: what a reader should know (runs on different benchmark versions, types that disagree, ...).
    """

    run_a: str
    run_b: str
    planners: tuple[str, str]
    aggregations: tuple[str, str]
    paired: int
    only_a: list[str]
    only_b: list[str]
    errored_a: int
    errored_b: int
    overall: dict[str, PairedComparison]
    by_type: dict[str, dict[str, PairedComparison]]
    bootstrap: BootstrapConfig
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "run_a": self.run_a,
            "run_b": self.run_b,
            "planners": list(self.planners),
            "aggregations": list(self.aggregations),
            "paired": self.paired,
            "only_a": self.only_a,
            "only_b": self.only_b,
            "errored_a": self.errored_a,
            "errored_b": self.errored_b,
            "overall": {k: c.to_dict() for k, c in self.overall.items()},
            "by_type": {t: {k: c.to_dict() for k, c in group.items()} for t, group in self.by_type.items()},
            "bootstrap": self.bootstrap.to_dict(),
            "warnings": self.warnings,
        }


def _keyed(rows: list[dict[str, Any]], run: Path) -> dict[Key, dict[str, Any]]:
    """Rows by (scenario id, source); rows of unread items (no id) are left out."""
    keyed = {(r["scenario_id"], r["source"]): r for r in rows if r["scenario_id"]}
    repeated = [
        k for k, n in Counter((r["scenario_id"], r["source"]) for r in rows if r["scenario_id"]).items() if n > 1
    ]
    if repeated:
        shown = ", ".join(f"{i} ({s})" for i, s in repeated[:5])
        raise ReadError(run, f"scenario ids occur more than once, so rows cannot be paired: {shown}")
    return keyed


def _summary(run: Path) -> dict[str, Any]:
    path = run / "summary.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def summary_aggregation(summary: dict[str, Any]) -> str:
    """The aggregation a `summary.json` reports: CLS-NR or CLS-R (CLS-NR for runs older than the choice)."""
    return str(summary.get("aggregation", AGGREGATIONS["log"]))


def _figures(a: list[dict], b: list[dict], config: BootstrapConfig) -> dict[str, PairedComparison]:
    return {
        name: paired_comparison(np.array([float(r[col]) for r in a]), np.array([float(r[col]) for r in b]), config)
        for name, col in FIGURES.items()
    }


def compare_runs(run_a: str | Path, run_b: str | Path, config: BootstrapConfig = BootstrapConfig()) -> RunComparison:
    """Compare the evaluation in `run_b` against the one in `run_a` (module docstring).

    Args:
        run_a, run_b: `gendrive eval` output folders.
        config: resamples, level and seed of the intervals and tests.

    Returns:
        The comparison.

    Raises:
        ReadError: a folder holds no readable `scenarios.csv`, or repeats a scenario.
        ValueError: the runs have no scenario in common, or none scored in both.
    """
    run_a, run_b = Path(run_a), Path(run_b)
    a = _keyed(read_rows(run_a / "scenarios.csv"), run_a)
    b = _keyed(read_rows(run_b / "scenarios.csv"), run_b)
    common = sorted(set(a) & set(b))
    if not common:
        raise ValueError(
            f"{run_a} ({len(a)} scenarios) and {run_b} ({len(b)} scenarios) have no scenario in common: "
            "compare runs on the same data or benchmark"
        )
    paired = [k for k in common if is_scored(a[k]) and is_scored(b[k])]
    if not paired:
        raise ValueError(f"{run_a} and {run_b} share {len(common)} scenarios but none was scored in both")
    summary_a, summary_b = _summary(run_a), _summary(run_b)
    warnings = []
    bench_a, bench_b = (s.get("config", {}).get("bench", {}) for s in (summary_a, summary_b))
    if bench_a.get("content_hash") != bench_b.get("content_hash"):
        warnings.append(
            f"the runs were made on different scenario sets (benchmark {bench_a.get('name', 'none')} "
            f"{bench_a.get('content_hash', '')[:12]} against {bench_b.get('name', 'none')} "
            f"{bench_b.get('content_hash', '')[:12]}); only their common scenarios are compared"
        )
    aggregations = (summary_aggregation(summary_a), summary_aggregation(summary_b))
    if aggregations[0] != aggregations[1]:
        warnings.append(
            f"run A is scored {aggregations[0]} and run B {aggregations[1]}: the differences include what reactive "
            "agents change, not only the planners"
        )
    horizons = [s.get("config", {}).get("eval", {}).get("horizon_s") for s in (summary_a, summary_b)]
    if horizons[0] != horizons[1]:
        spans = [f"{h:g} s" if h is not None else "to the scenario's end" for h in horizons]
        warnings.append(f"run A is simulated {spans[0]} and run B {spans[1]}: the differences include the horizon's")
    disagree = sum(scenario_types(a[k]) != scenario_types(b[k]) for k in paired)
    if disagree:
        warnings.append(f"{disagree} paired scenarios have other types in run B; types are taken from run A")
    groups: dict[str, list[Key]] = {}
    for k in paired:
        for t in scenario_types(a[k]):
            groups.setdefault(t, []).append(k)
    return RunComparison(
        run_a=str(run_a),
        run_b=str(run_b),
        planners=(summary_a.get("planner", ""), summary_b.get("planner", "")),
        aggregations=aggregations,
        paired=len(paired),
        only_a=sorted(k[0] for k in set(a) - set(b)),
        only_b=sorted(k[0] for k in set(b) - set(a)),
        errored_a=sum(bool(a[k]["error"]) for k in common),
        errored_b=sum(bool(b[k]["error"]) for k in common),
        overall=_figures([a[k] for k in paired], [b[k] for k in paired], config),
        by_type={t: _figures([a[k] for k in ks], [b[k] for k in ks], config) for t, ks in sorted(groups.items())},
        bootstrap=config,
        warnings=warnings,
    )

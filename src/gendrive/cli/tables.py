"""Rich tables of evaluation summaries and run comparisons, with their intervals (`gendrive eval`, `compare`)."""

from __future__ import annotations

from typing import Any

from rich import box
from rich.console import Console
from rich.table import Table

from gendrive.sim.compare import RunComparison, summary_aggregation
from gendrive.sim.results import FIGURES
from gendrive.sim.stats import PairedComparison

TABLE_WIDTH = 144  # the tables with intervals need about this many columns; narrower consoles are widened


def print_table(console: Console, table: Table) -> None:
    """Print `table` at least `TABLE_WIDTH` wide (an 80-column pipe would otherwise cut columns)."""
    width = console.width
    console.width = max(width, TABLE_WIDTH)
    try:
        console.print(table)
    finally:
        console.width = width


def _with_interval(value: float | None, interval: list[float] | None, signed: bool = False) -> str:
    """`0.795 [0.77, 0.82]`: the value to 3 decimals, its interval to 2 (or 3 when it is narrower than 0.02)."""
    if value is None:
        return "-"
    sign = "+" if signed else ""
    if interval is None or interval[0] is None:
        return f"{value:{sign}.3f}"
    digits = 3 if 0 < interval[1] - interval[0] < 0.02 else 2
    return f"{value:{sign}.3f} [{interval[0]:{sign}.{digits}f}, {interval[1]:{sign}.{digits}f}]"


def summary_table(summary: dict[str, Any]) -> Table:
    """One row for all scored scenarios, then one per scenario type and (with several sources) per source:
    count, then score, collision and progress with their bootstrap intervals; the title names the aggregation
    (CLS-NR, or CLS-R with reactive agents; CLS-NR for summaries written before there was a choice)."""
    bench = summary.get("config", {}).get("bench")
    level = round(100 * summary.get("bootstrap", {}).get("confidence", 0.95))
    on = f" on {bench['name']} v{bench['version']}" if bench else ""
    title = (
        f"{summary['planner']}{on}, {summary_aggregation(summary)}: "
        f"{summary['scenarios_scored']} of {summary['scenarios_given']} scenarios scored, "
        f"{summary['scenarios_errored']} errored"
        + "".join(f", {n} skipped ({why})" for why, n in summary.get("scenarios_skipped", {}).items())
    )
    table = Table(
        title=title,
        caption=f"mean [{level} % bootstrap interval]; types by {summary.get('by_type_rule', '')}",
        box=box.SIMPLE_HEAD,
    )
    table.add_column("scenarios", no_wrap=True, overflow="ellipsis")
    table.add_column("n", justify="right", no_wrap=True, min_width=3)
    for name in FIGURES:
        table.add_column(name, justify="right", no_wrap=True, min_width=18)

    def add(label: str, entry: dict[str, Any], style: str | None = None) -> None:
        cells = [_with_interval(entry.get(name), (entry.get("ci") or {}).get(name)) for name in FIGURES]
        table.add_row(label, str(entry["count"]), *cells, style=style)

    add("all", {"count": summary["scenarios_scored"], **summary}, style="bold")
    sections = [("per scenario type", summary.get("by_type", {}))]
    if len(summary.get("by_source", {})) > 1:
        sections.append(("per source", summary["by_source"]))
    for heading, groups in sections:
        if groups:
            table.add_row(heading, style="italic")
        for name, entry in groups.items():
            add(name, entry)
    return table


def _difference(c: PairedComparison) -> str:
    mark = " *" if c.significant else ""
    return f"{_with_interval(c.difference, list(c.interval), signed=True)}{mark}"


def comparison_table(comparison: RunComparison) -> Table:
    """Per row (all paired scenarios, then each type): count, score of A and B, and the differences B - A of
    score (with its sign-flip p-value), collision and progress with their paired intervals (* marks p < 1 - level;
    every p-value is in the JSON)."""
    level = round(100 * comparison.bootstrap.confidence)
    a, b = (f"{p or '?'} {g}" for p, g in zip(comparison.planners, comparison.aggregations, strict=True))
    table = Table(
        title=f"B ({b}, {comparison.run_b}) - A ({a}, {comparison.run_a}): {comparison.paired} paired scenarios",
        caption=f"difference [{level} % paired bootstrap interval], p: paired sign-flip test, * significant at "
        f"{level} %",
        box=box.SIMPLE_HEAD,
    )
    table.add_column("scenarios", no_wrap=True, overflow="ellipsis")
    table.add_column("n", justify="right", no_wrap=True, min_width=3)
    table.add_column("score A -> B", justify="right", no_wrap=True, min_width=14)
    for name in FIGURES:
        table.add_column(f"B - A {name}", justify="right", no_wrap=True, min_width=23)
        if name == "score":
            table.add_column("p", justify="right", no_wrap=True, min_width=5)

    def add(label: str, figures: dict[str, PairedComparison], style: str | None = None) -> None:
        score = figures["score"]
        cells = []
        for name in FIGURES:
            cells += [_difference(figures[name])] + ([f"{figures[name].p_value:.3f}"] if name == "score" else [])
        table.add_row(label, str(score.count), f"{score.mean_a:.3f} -> {score.mean_b:.3f}", *cells, style=style)

    add("all", comparison.overall, style="bold")
    if comparison.by_type:
        table.add_row("per scenario type", style="italic")
    for name, figures in comparison.by_type.items():
        add(name, figures)
    return table

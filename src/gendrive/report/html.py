"""report.html: one self-contained page (inline CSS, images as base64 PNG) from saved results.

Everything here is a pure function of results already on disk or in memory (evaluation summaries, training
logs, case records, timings, configs): no model is loaded and nothing is simulated.
"""

from __future__ import annotations

import base64
import html
import io
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from gendrive.sim.compare import summary_aggregation
from gendrive.sim.metrics import CLS_METRICS

#: the paper's Table I columns (first in the score table, then every CLS-NR metric)
TABLE1_COLUMNS = ("score", "collision", "progress")
#: the columns of a planner's run with reactive agents (`PlannerResult.reactive`), after its Table I columns
REACTIVE_COLUMNS = ("score", "collision")


@dataclass(frozen=True)
class PlannerResult:
    """One row of the score table.

    Attributes:
        label: the row's name.
        description: what the planner is (shown under the table).
        summary: its `summary.json` (`gendrive.sim.evaluate.evaluate`).
        reactive: the `summary.json` of the same planner run with reactive agents (CLS-R), None where it has none.
    """

    label: str
    description: str
    summary: dict[str, Any]
    reactive: dict[str, Any] | None = None


@dataclass(frozen=True)
class Figure64:
    """An embedded picture: its caption and PNG bytes."""

    caption: str
    png: bytes


@dataclass(frozen=True)
class ReportInputs:
    """What report.html shows.

    Attributes:
        title: page title.
        command: the command that produced the results.
        planners: score-table rows, in display order.
        validation: the final validation metrics (`val.json`).
        figures: training curves, BEV cases, ... in display order, each under a section name.
        timings: one dict per stage (`stage`, `description`, `seconds`, `cpu_seconds`, `reused`, `skipped`,
            `detail`).
        config: the resolved configuration, shown as JSON.
        machine: platform facts (CPU count, load average, torch version, ...).
        notes: sentences under the score table (e.g. comparisons), in order.
        tables: more HTML tables after the notes, each under a heading (e.g. intervals, paired comparisons).
    """

    title: str
    command: str
    planners: Sequence[PlannerResult]
    validation: dict[str, Any] = field(default_factory=dict)
    figures: Sequence[tuple[str, Figure64]] = ()
    timings: Sequence[dict[str, Any]] = ()
    config: dict[str, Any] = field(default_factory=dict)
    machine: dict[str, Any] = field(default_factory=dict)
    notes: Sequence[str] = ()
    tables: Sequence[tuple[str, str]] = ()


def figure_png(fig: Figure, dpi: int | None = None) -> bytes:
    """PNG bytes of a matplotlib figure (Agg canvas)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi or fig.dpi, facecolor=fig.get_facecolor())
    return buffer.getvalue()


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return html.escape(str(value))


def scenarios_cell(summary: dict[str, Any]) -> str:
    """Scenarios scored / given."""
    return f"{summary.get('scenarios_scored', 0)} / {summary.get('scenarios_given', 0)}"


def aggregation_cell(p: PlannerResult) -> str:
    """Which aggregations a row's numbers are: "CLS-NR", "CLS-NR, CLS-R", with the reactive run's scenarios scored /
    given where they differ from the row's ("CLS-NR, CLS-R (48 / 50)")."""
    own = summary_aggregation(p.summary)
    if p.reactive is None:
        return own
    counts = scenarios_cell(p.reactive)
    return f"{own}, {summary_aggregation(p.reactive)}" + (f" ({counts})" if counts != scenarios_cell(p.summary) else "")


def reactive_headers(planners: Sequence[PlannerResult]) -> list[str]:
    """The headers of the reactive columns, named by the reactive runs' aggregation ("CLS-R score", ...), then
    "aggregation"; none when no planner has a reactive run."""
    names = sorted({summary_aggregation(p.reactive) for p in planners if p.reactive is not None})
    return [f"{' / '.join(names)} {c}" for c in REACTIVE_COLUMNS] + ["aggregation"] if names else []


def score_table(planners: Sequence[PlannerResult]) -> str:
    """The score table: per planner, scenarios scored / given, the paper's columns, where any planner has a run with
    reactive agents its score and collision (named by its aggregation, "–" for the rows without one) and which
    aggregation each row is, then every metric and the plan time."""
    reactive = reactive_headers(planners)
    head = ["planner", "scenarios", *TABLE1_COLUMNS, *reactive, *CLS_METRICS, "s / scenario"]
    rows = []
    for p in planners:
        s = p.summary
        cells = [html.escape(p.label), scenarios_cell(s), *(_fmt(s.get(c)) for c in TABLE1_COLUMNS)]
        if reactive:
            cells += [_fmt((p.reactive or {}).get(c)) for c in REACTIVE_COLUMNS] + [html.escape(aggregation_cell(p))]
        cells += [_fmt(s.get(c)) for c in CLS_METRICS]
        cells.append(_fmt(s.get("seconds_per_scenario_mean"), 2))
        rows.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    header = "".join(f"<th>{html.escape(h).replace('_', '_<wbr>')}</th>" for h in head)
    return f'<table class="scores"><thead><tr>{header}</tr></thead><tbody>{"".join(rows)}</tbody></table>'


def timings_table(timings: Sequence[dict[str, Any]]) -> str:
    """The stage list: what each stage did, its wall-clock and CPU seconds, whether it was reused, and the machine's
    1-minute load average when it started and ended."""
    rows = []
    for t in timings:
        state = "reused (finished earlier)" if t.get("reused") else "ran"
        if t.get("skipped"):
            state = "skipped (in an earlier run)" if t.get("reused") else "skipped"
        cells = [
            html.escape(str(t.get("stage", ""))),
            html.escape(str(t.get("description", ""))),
            _fmt(t.get("seconds"), 1),
            _fmt(t.get("cpu_seconds"), 1),
            state,
            " → ".join(f"{x:.1f}" for x in t.get("load_average") or ()),
            html.escape(str(t.get("detail", ""))),
        ]
        rows.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    total = sum(float(t.get("seconds") or 0.0) for t in timings if not t.get("reused"))
    names = ("stage", "what", "wall s", "CPU s", "this run", "load average", "detail")
    header = "".join(f"<th>{h}</th>" for h in names)
    foot = f'<tr><td colspan="2"><b>total of the stages run now</b></td><td><b>{total:.1f}</b></td></tr>'
    return f"<table><thead><tr>{header}</tr></thead><tbody>{''.join(rows)}{foot}</tbody></table>"


def _image(fig: Figure64) -> str:
    data = base64.b64encode(fig.png).decode("ascii")
    caption = html.escape(fig.caption)
    return (
        f'<figure><img src="data:image/png;base64,{data}" alt="{caption}"><figcaption>{caption}</figcaption></figure>'
    )


_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222; padding: 0 1em; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.5em; text-align: right; vertical-align: top; }
th { background: #f3f3f3; font-weight: 600; font-size: 0.85em; }
td:first-child, th:first-child { text-align: left; }
table.scores td:nth-child(3), table.scores td:nth-child(4), table.scores td:nth-child(5) { font-weight: 600; }
figure { display: inline-block; margin: 0.5em; vertical-align: top; max-width: 100%; }
figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.85em; max-width: 640px; }
pre { background: #f7f7f7; padding: 1em; overflow-x: auto; font-size: 0.8em; }
code { background: #f3f3f3; padding: 0 0.2em; }
"""


def report_html(inputs: ReportInputs) -> str:
    """The whole page as a string."""
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(inputs.title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{html.escape(inputs.title)}</h1>",
        f"<p>Produced by <code>{html.escape(inputs.command)}</code>.</p>",
        "<h2>Closed-loop scores</h2>",
        "<p>nuPlan's closed-loop metrics with non-reactive agents (CLS-NR), 1 Hz replanning, iLQR tracker, on "
        "held-out scenarios (towns never seen in training). <b>score</b>: mean scenario score; <b>collision</b> and "
        "<b>progress</b>: means of <code>no_ego_at_fault_collisions</code> and "
        "<code>ego_progress_along_expert_route</code> (the paper's Table I columns); then the mean of every metric "
        "and the mean wall-clock seconds per scenario (simulation and metrics)."
        + (
            " The CLS-R columns: score and collision of the same planner with nuPlan's reactive IDM agents "
            "(<code>--agents idm</code>); <b>aggregation</b>: which runs a row's numbers come from."
            if any(p.reactive is not None for p in inputs.planners)
            else ""
        )
        + "</p>",
        score_table(inputs.planners),
        "<ul>"
        + "".join(f"<li><b>{html.escape(p.label)}</b>: {html.escape(p.description)}</li>" for p in inputs.planners)
        + "</ul>",
    ]
    if inputs.notes:
        parts.append("<ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in inputs.notes) + "</ul>")
    for heading, table in inputs.tables:
        parts += [f"<h2>{html.escape(heading)}</h2>", table]
    sections: dict[str, list[Figure64]] = {}
    for section, fig in inputs.figures:
        sections.setdefault(section, []).append(fig)
    for section, figs in sections.items():
        parts.append(f"<h2>{html.escape(section)}</h2>")
        if section.lower().startswith("training") and inputs.validation:
            final = ", ".join(
                f"{k} {_fmt(v)}" for k, v in inputs.validation.items() if isinstance(v, float) and not k.endswith("_gt")
            )
            parts.append(f"<p>Final validation (step {inputs.validation.get('step')}): {html.escape(final)}.</p>")
        parts.append("".join(_image(f) for f in figs))
    parts += [
        "<h2>Stages and timings</h2>",
        timings_table(inputs.timings),
        "<h2>Machine</h2>",
        f"<pre>{html.escape(json.dumps(inputs.machine, indent=2))}</pre>",
        "<h2>Configuration</h2>",
        f"<pre>{html.escape(json.dumps(inputs.config, indent=2, default=str))}</pre>",
        "</body></html>",
    ]
    return "\n".join(parts)


def write_report(inputs: ReportInputs, path: str | Path) -> Path:
    """Write report.html (self-contained); returns its path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(report_html(inputs), encoding="utf-8")
    tmp.replace(path)
    return path

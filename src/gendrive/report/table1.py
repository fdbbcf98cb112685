"""report.html of `gendrive table1`, from its `table1.json` alone (`gendrive.sim.table1`): the score table of the
report layer (every metric), then the intervals and spread over scenarios, each Gen-Drive row against the base
single, and the paper's orderings checked on our figures."""

from __future__ import annotations

import html
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gendrive.report.html import PlannerResult, ReportInputs, write_report
from gendrive.sim.results import FIGURES

#: the report of a Table I folder
REPORT_FILE = "report.html"


def _number(value: float | None, signed: bool = False) -> str:
    return "–" if value is None else f"{value:{'+' if signed else ''}.3f}"


def _interval(value: float | None, interval: Sequence[float] | None, signed: bool = False) -> str:
    """`0.795 [0.770, 0.820]` (the interval in small type), or the value alone."""
    if value is None or not interval or interval[0] is None:
        return _number(value, signed)
    low, high = (_number(x, signed) for x in interval)
    return f"{_number(value, signed)} <small>[{low}, {high}]</small>"


def _table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """An HTML table; cells are HTML already, headers are escaped."""
    header = "".join(f"<th>{html.escape(h)}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{header}</tr></thead><tbody>{body}</tbody></table>"


def intervals_table(rows: Sequence[dict[str, Any]]) -> str:
    """Per row: status, scenarios scored, score / collision / progress with their bootstrap intervals, the score's
    spread over scenarios (10 %, median, 90 %, share at 0) and the paper's score."""
    cells = []
    for r in rows:
        ran = r["status"] != "not run"
        status = html.escape(r["status"] if ran else f"not run ({r['reason']})")
        figures = [_interval(r.get(f), r.get("ci", {}).get(f)) if ran else "–" for f in FIGURES]
        s = r.get("spread", {}).get("score")
        spread = (
            f"{s['q10']:.3f} / {s['median']:.3f} / {s['q90']:.3f} ({100 * s['share_zero']:.0f} % at 0)" if s else "–"
        )
        paper = _number(r["paper"]["score"]) if r.get("paper") else "–"
        count = f"{r['scenarios_scored']} / {r['scenarios_given']}" if ran else "–"
        cells.append([html.escape(r["name"]), status, count, *figures, spread, paper])
    head = ["row", "status", "scored / given", *FIGURES, "score 10 % / median / 90 %", "paper score"]
    return _table(head, cells)


def comparisons_table(rows: Sequence[dict[str, Any]]) -> str:
    """Each Gen-Drive row against the base single on their paired scenarios: B - A with the paired bootstrap
    interval, and the score's sign-flip p-value (* significant at the interval's level)."""
    cells = []
    for r in rows:
        comparison = r.get("vs_base_single")
        if comparison is None:
            continue
        if "error" in comparison:
            cells.append([html.escape(r["name"]), html.escape(comparison["error"]), *["–"] * (len(FIGURES) + 1)])
            continue
        overall = comparison["overall"]
        score = overall["score"]
        diffs = [_interval(overall[f]["difference"], overall[f]["interval"], signed=True) for f in FIGURES]
        p = f"{score['p_value']:.3f}" + (" *" if score["significant"] else "")
        cells.append([html.escape(r["name"]), str(comparison["paired"]), *diffs, p])
    head = ["row (B) against Gen-Drive (Single) (A)", "paired scenarios", *(f"B - A {f}" for f in FIGURES), "p"]
    return _table(head, cells)


def orderings_table(orderings: Sequence[dict[str, Any]]) -> str:
    """The paper's claims on the score and whether they hold here (– : a row did not run)."""
    verdict = {True: "holds", False: "does not hold", None: "–"}
    cells = [
        [html.escape(o["claim"]), _number(o["score_a"]), _number(o["score_b"]), verdict[o["holds"]]] for o in orderings
    ]
    return _table(["the paper's claim", "score A", "score B", "here"], cells)


def table1_inputs(table: dict[str, Any], command: str) -> ReportInputs:
    """The report's content: the rows that ran in the score table, the others named under it."""
    bench = table["bench"]
    planners = [
        PlannerResult(r["name"], r["description"], {**r, **r.get("metrics", {})})
        for r in table["rows"]
        if r["status"] != "not run"
    ]
    notes = [f"{r['name']}: not run ({r['reason']})." for r in table["rows"] if r["status"] == "not run"]
    level = round(100 * table["config"]["bootstrap"]["confidence"])
    return ReportInputs(
        title=f"Table I on {bench['name']} v{bench['version']} ({bench['scenarios']} scenarios)",
        command=command,
        planners=planners,
        notes=notes,
        tables=(
            (f"Intervals ({level} % bootstrap) and spread over scenarios", intervals_table(table["rows"])),
            ("Against the base policy (paired by scenario)", comparisons_table(table["rows"])),
            ("The paper's orderings", orderings_table(table["orderings"])),
        ),
        config=table["config"],
        machine={"bench": bench},
    )


def write_table1_report(table: dict[str, Any], folder: str | Path, command: str = "gendrive table1") -> Path:
    """Write `folder/report.html` for `table` (the content of its `table1.json`); returns its path."""
    return write_report(table1_inputs(table, command), Path(folder) / REPORT_FILE)

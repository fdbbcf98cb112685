"""The demo's Gen-Drive rows in the layout of the paper's Table I (`gendrive.sim.table1`, `gendrive.report.table1`).

The demo evaluates on its own held-out towns, not on a built benchmark, so it does not call `run_table1`; its rows
name their Table I row in `config.json` (`table1_rows`) and it builds the same entries from its `eval/<label>/` folders
(`row_figures`: intervals, spread over scenarios), the paired comparison of each Gen-Drive row with the base single
(`compare_runs`) and the paper's orderings checked on its scores (`check_orderings`), for the report's tables
(`intervals_table`, `comparisons_table`, `orderings_table`). Only saved results are read.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from gendrive.demo.config import DemoPaths
from gendrive.report.table1 import comparisons_table, intervals_table, orderings_table
from gendrive.sim.compare import compare_runs
from gendrive.sim.results import FIGURES
from gendrive.sim.table1 import BASE_SINGLE, PAPER, check_orderings, row_figures

#: Table I row label -> the paper's name of the row
TABLE1_NAMES = {
    BASE_SINGLE: "Gen-Drive (Single)",
    "base_multi_pdm": "Gen-Drive (Multiple + PDM)",
    "base_multi_learned": "Gen-Drive (Multiple + Learned)",
    "finetuned_single": "Gen-Drive (Fine-tuned, Single)",
    "finetuned_multi": "Gen-Drive (Fine-tuned, Multiple)",
    "pdm_closed": "PDM-Closed",
    "idm": "IDM",
    "constant_velocity": "Constant velocity",
    "log_replay": "Log replay",
}


def is_gendrive_row(row: str) -> bool:
    """A Gen-Drive row of Table I (a base or fine-tuned generator), not a baseline's."""
    return row.startswith(("base_", "finetuned_"))


def table1_rows(planners: list[dict[str, Any]]) -> dict[str, str]:
    """Table I row label -> demo row label, in Table I's order, from `config.json`'s planner rows (`table1`, set
    by `gendrive.demo.pipeline.planner_runs`: the base rows are those of the generator the evaluator and the
    fine-tune start from)."""
    by_row = {p["table1"]: p["label"] for p in planners if p.get("table1")}
    return {row: by_row[row] for row in TABLE1_NAMES if row in by_row}


def table1_entries(paths: DemoPaths, planners: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Table I entries (as `table1.json`'s rows) of the demo rows that finished, by Table I label, in Table I's
    order; each Gen-Drive row but the base single with its paired comparison against the base single."""
    entries: dict[str, dict[str, Any]] = {}
    for row, label in table1_rows(planners).items():
        folder = paths.evaluation(label)
        summary_file = folder / "summary.json"
        if not summary_file.exists():
            continue
        paper = PAPER.get(row)
        entries[row] = {
            "label": label,
            "name": TABLE1_NAMES[row],
            "status": "ran",
            "folder": str(folder),
            "paper": dict(zip(FIGURES, paper, strict=True)) if paper else None,
            **row_figures(json.loads(summary_file.read_text()), folder),
        }
    base = entries.get(BASE_SINGLE)
    for row, entry in entries.items():
        if base is None or row == BASE_SINGLE or not is_gendrive_row(row):
            continue
        try:
            entry["vs_base_single"] = compare_runs(Path(base["folder"]), Path(entry["folder"])).to_dict()
        except ValueError as exc:  # no scenario scored in both
            entry["vs_base_single"] = {"error": str(exc)}
    return entries


def table1_tables(paths: DemoPaths, planners: list[dict[str, Any]]) -> list[tuple[str, str]]:
    """The report's Table I tables (heading, HTML) of the demo's rows; none when the base single did not finish."""
    entries = table1_entries(paths, planners)
    if BASE_SINGLE not in entries:
        return []
    rows = list(entries.values())
    checked = [o for o in check_orderings(entries) if o["a"] in entries and o["b"] in entries]
    return [
        ("Table I layout: intervals (95 % bootstrap) and spread over scenarios", intervals_table(rows)),
        ("Table I layout: against the base single (paired by scenario)", comparisons_table(rows)),
        ("Table I layout: the paper's orderings on the demo's scores", orderings_table(checked)),
    ]

"""`write_demo_report`: report.html from a demo folder's saved results only (no model is loaded).

It reads `config.json`, `eval/<planner>/summary.json` (and `eval/<planner>_reactive/`'s, the CLS-R columns) and
`scenarios.csv`, the training run's `metrics.jsonl` and `val.json`, `cases/*.npz` (drawn over their scenarios, read
from the held-out dataset), the judged pairs' pictures and `views.json`, the scene evaluator's `val.json`, the DDPO
run's `metrics.jsonl` and `timings.json`, so that it can be rerun on any finished or partial demo folder: missing
pieces are left out of the page. The paper's figures come from `gendrive.sim.table1.PAPER`; the Table I tables
from `gendrive.demo.table1`. The score table also goes to `scores.json` (`score_record`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from gendrive.data import read_scenarios
from gendrive.demo.config import DemoPaths
from gendrive.demo.finetune import PAPER_DDPO_STEPS
from gendrive.demo.preferences import VIEWS_FILE
from gendrive.demo.table1 import TABLE1_NAMES, is_gendrive_row, table1_rows, table1_tables
from gendrive.report.cases import CaseRecord, render_case
from gendrive.report.curves import read_metrics, training_curves
from gendrive.report.html import Figure64, PlannerResult, ReportInputs, figure_png, write_report
from gendrive.sim.compare import summary_aggregation
from gendrive.sim.table1 import PAPER

#: the DDPO step time measured by `benchmarks/ddpo_step.py` (in a source checkout), for the paper's schedule
DDPO_BENCHMARK = Path(__file__).resolve().parents[3] / "benchmarks" / "results" / "ddpo_step.json"


def _json(path: Path) -> dict[str, Any] | None:
    return json.loads(path.read_text()) if path.exists() else None


#: the figures of each aggregation of a row in `scores.json`
SCORE_FIGURES = ("scenarios_scored", "scenarios_given", "score", "collision", "progress")


def planner_results(paths: DemoPaths) -> list[PlannerResult]:
    """The score table's rows: every planner row of `config.json` whose evaluation finished, in order, with the
    summary of its run with reactive agents where `config.json` names one (`reactive`) and it finished."""
    results = []
    for row in (_json(paths.config) or {}).get("planners", []):
        summary = _json(paths.evaluation(row["label"]) / "summary.json")
        if summary is not None:
            reactive = _json(paths.evaluation(row["reactive"]) / "summary.json") if row.get("reactive") else None
            results.append(PlannerResult(row["label"], row["description"], summary, reactive))
    return results


def score_record(results: list[PlannerResult]) -> dict[str, Any]:
    """What `scores.json` holds: per row its label, description and, for each of its runs (CLS-NR, then CLS-R where
    it has one), the aggregation, the agents and `SCORE_FIGURES`."""
    rows = []
    for p in results:
        runs = [s for s in (p.summary, p.reactive) if s is not None]
        scores = [
            {"aggregation": summary_aggregation(s), "agents": s.get("agents", "log")}
            | {k: s.get(k) for k in SCORE_FIGURES}
            for s in runs
        ]
        rows.append({"label": p.label, "description": p.description, "scores": scores})
    return {"rows": rows}


def comparison_notes(summaries: dict[str, dict[str, Any]], planners: list[dict[str, Any]]) -> list[str]:
    """Plain sentences comparing the Gen-Drive rows of Table I with PDM-Closed here and in the paper."""
    notes = []
    rows = table1_rows(planners)
    pdm = summaries.get("pdm_closed")
    for row, label in rows.items():
        ours, paper = summaries.get(label), PAPER.get(row)
        if not is_gendrive_row(row) or not ours or ours.get("score") is None:
            continue
        if not pdm or pdm.get("score") is None or paper is None:
            continue
        verdict = "below" if ours["score"] < pdm["score"] else "at or above"
        notes.append(
            f"{TABLE1_NAMES[row]} ({label}) scores {ours['score']:.3f}, {verdict} PDM-Closed's {pdm['score']:.3f} on "
            f"these {ours['scenarios_scored']} held-out scenarios; in the paper (nuPlan Val14, a model trained on "
            f"450k segments) it scored {paper[0]:.3f} against {PAPER['pdm_closed'][0]:.3f}."
        )
    if notes:
        notes.append(
            "The small models here are trained on synthetic scenes on a CPU (the demo's own for minutes): the point "
            "of the demo is the whole pipeline running end to end, not the paper's numbers."
        )
    return notes


def case_figures(paths: DemoPaths) -> list[Figure64]:
    """The recorded cases drawn over their scenarios, best first."""
    files = sorted(paths.cases.glob("*.npz")) if paths.cases.is_dir() else []
    records = [CaseRecord.load(f) for f in files]
    wanted = {r.scenario_id for r in records}
    scenarios = {s.scenario_id: s for s in read_scenarios(paths.eval_data) if s.scenario_id in wanted} if wanted else {}
    figures = []
    for record in records:
        if record.scenario_id not in scenarios:
            continue
        scenario = scenarios[record.scenario_id]
        fig = render_case(scenario, record)
        failed = [k for k, v in record.metrics.items() if v < 1.0]
        plans = len(record.plans_xy)
        caption = (
            f"{record.kind.upper()}: {record.scenario_id}, {record.planner}, score {record.score:.3f}"
            f" (below 1: {', '.join(failed) or 'none'}). At t = {record.step * scenario.dt:.1f} s of the scenario "
            f"(the simulation starts at {scenario.current_index * scenario.dt:.1f} s), {record.moment}: "
            f"{plans} generated scenes (thin lines, one colour per scene, boxes at 5 s) and their ego plans "
            + ("coloured by PDM score (yellow best), the chosen one widest; " if plans > 1 else "; ")
            + "the simulated ego so far, the logged ego outlined."
        )
        figures.append(Figure64(caption, figure_png(fig)))
    return figures


def pair_figures(paths: DemoPaths) -> list[Figure64]:
    """The pictured judged pairs, side A then side B, each captioned with the judge's verdict."""
    record = _json(paths.pair_views / VIEWS_FILE)
    figures = []
    for i, view in enumerate(record["views"] if record else [], start=1):
        pair, label = view["pair"], view["label"]
        verdict = {"A": "A is better", "B": "B is better", "tie": "A and B are equally good"}.get(label, label)
        scores = (
            f" (score A {view['score_a']:.3f}, score B {view['score_b']:.3f})"
            if view.get("score_a") is not None
            else ""
        )
        for side, file in zip("AB", view["files"], strict=True):
            caption = (
                f"Pair {i}, side {side}: scene {view['scene']}, samples {pair['a']} (A) and {pair['b']} (B), plans "
                f"{pair['discrepancy']:.1f} m apart; judge {view['judge']}: {verdict}{scores}. Ego orange, its plan "
                "green, other agents blue with their generated futures orange, 100 m x 100 m, ego frame."
            )
            figures.append(Figure64(caption, (paths.pair_views / file).read_bytes()))
    return figures


def evaluator_notes(paths: DemoPaths) -> list[str]:
    """Sentences on the preference data, the scene evaluator's held-out accuracy and the DDPO fine-tuning."""
    notes = []
    record = _json(paths.pair_views / VIEWS_FILE)
    if record:
        store = record["store"]
        steps = ", ".join(f"{k} {v}" for k, v in store["pairs_by_step"].items())
        labels = "; ".join(f"{k}: " + ", ".join(f"{a} {n}" for a, n in c.items()) for k, c in store["labels"].items())
        notes.append(
            f"Preference data: {store['scenes']} guided scenes ({store['samples']} samples), {store['pairs']} pairs "
            f"decided by {steps}; judge labels {labels or 'none'}."
        )
    val = _json(paths.reward / "val.json")
    if val:
        shown = [
            f"{name} {row['evaluator']:.3f} on {row['pairs']} decided pairs"
            + (f" (ranking by PDM score: {row['pdm']:.3f})" if row.get("pdm") is not None else "")
            for name, row in val["accuracy"].items()
            if row["evaluator"] is not None
        ]
        notes.append(
            f"Scene evaluator: {val['step']} steps on {val['pairs']['train_pairs']} {val['judge']}-judged and "
            f"filter-decided pairs; held-out pair accuracy {', '.join(shown) or 'not measured (no held-out pair)'}."
        )
    notes += ddpo_notes(paths)
    return notes


def ddpo_notes(paths: DemoPaths) -> list[str]:
    """How many DDPO steps ran against the paper's, and what the paper's schedule would cost."""
    metrics = paths.ddpo / "metrics.jsonl"
    config = _json(paths.ddpo / "config.json")
    if not metrics.exists() or not config:
        return []
    rows = [r for r in read_metrics(metrics) if "charts/step_s" in r]
    if not rows:
        return []
    ddpo = config["ddpo"]
    step_s = sorted(r["charts/step_s"] for r in rows)[len(rows) // 2]
    hours = PAPER_DDPO_STEPS * step_s / 3600
    rewards = f"{rows[0]['reward/mean']:.3f} at step {rows[0]['step']}, {rows[-1]['reward/mean']:.3f} at step "
    note = (
        f"DDPO: {ddpo['steps']} steps of m = {ddpo['scenes_per_step']} scenes and I = {ddpo['inner_iterations']} "
        f"updates (lr {ddpo['lr']:g}, reward {ddpo['reward']}), against the paper's {PAPER_DDPO_STEPS}; median "
        f"{step_s:.2f} s per step here, so the paper's {PAPER_DDPO_STEPS} steps would take {hours:.1f} h with this "
        f"model. Mean reward {rewards}{rows[-1]['step']}."
    )
    bench = _json(DDPO_BENCHMARK)
    if bench and "paper_schedule" in bench:
        schedule = bench["paper_schedule"]
        note += (
            f" benchmarks/results/ddpo_step.json measured the paper's schedule ({schedule['steps']} x "
            f"{schedule['inner_iterations']} x {schedule['scenes_per_step']}) at {schedule['small_model_hours']:.1f} h "
            f"for the small model and {schedule['paper_model_hours']:.0f} h at paper size on one CPU thread."
        )
    return [note]


def write_demo_report(out: str | Path) -> Path:
    """Write `OUT/report.html` and `OUT/scores.json` from what the demo saved in `out`; returns the page's path."""
    paths = DemoPaths(Path(out))
    config = _json(paths.config) or {}
    planners = planner_results(paths)
    summaries = {p.label: p.summary for p in planners}
    paths.scores.write_text(json.dumps(score_record(planners), indent=2) + "\n")
    figures: list[tuple[str, Figure64]] = []
    metrics = paths.run / "metrics.jsonl"
    if metrics.exists():
        curves = training_curves(read_metrics(metrics))
        caption = "Training loss (every 10 steps) and validation errors of the generated scenes (every validation)"
        figures.append(("Training", Figure64(caption, figure_png(curves))))
    figures += [("Good and bad cases", f) for f in case_figures(paths)]
    figures += [("Judged pairs", f) for f in pair_figures(paths)]
    timings = _json(paths.timings) or {}
    rows = config.get("planners", [])
    inputs = ReportInputs(
        title="Gen-Drive demo: synthetic SUMO towns, small model, closed-loop evaluation",
        command=config.get("command", "gendrive demo"),
        planners=planners,
        validation=_json(paths.run / "val.json") or {},
        figures=figures,
        timings=timings.get("stages", []),
        config=config,
        machine={
            "this_run_started_on": timings.get("machine_start", {}),
            "load_average_end": timings.get("load_average_end"),
            "seconds_wall": timings.get("seconds_wall"),
        },
        notes=comparison_notes(summaries, rows) + evaluator_notes(paths),
        tables=table1_tables(paths, rows),
    )
    return write_report(inputs, paths.report)

"""The paper's Table I on one of our benchmarks (`gendrive table1`): every row evaluated closed loop, as `gendrive
eval` does, in one folder, with intervals, per-scenario spread and each learned row compared with the base policy.

Rows (`table1_rows`), in the paper's order, then the baselines:

* Gen-Drive rows: the base generator with one scene per plan ("Single"), with S scenes and the PDM score's choice
  ("Multiple + PDM") or the learned scene evaluator's ("Multiple + Learned"); the DDPO fine-tuned generator
  (learned reward) single and multiple (learned evaluator); the PDM fine-tuned generator (`--reward pdm`) single;
* baselines: PDM-Closed, IDM, constant velocity and log replay (the expert, an oracle).

A row whose inputs are not given (no evaluator, no fine-tuned run) is listed as not run, with the reason. Each row
is evaluated by `gendrive.sim.evaluate.evaluate` (the Gen-Drive rows through `checkpoint_eval.ClosedLoopValidator`,
as fine-tuning validates its checkpoints) into `OUT/<label>/`; a row that finished before with the same settings is
reused (`gendrive.sim.resume`). Run folders are resolved to their newest checkpoint first, so a run trained further
is evaluated again.

`table1.json` holds per row: its settings and status, scenarios given / scored / errored, score, collision,
progress and the mean of every metric, their bootstrap intervals, the figures per scenario type, the spread over
scenarios (`spread`), the paper's figures for the row, and for every Gen-Drive row but the base single the paired
comparison with the base single (`gendrive.sim.compare.compare_runs`: bootstrap interval and sign-flip test of the
per-scenario differences); then the paper's orderings checked on our figures (`ORDERINGS`).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gendrive.models.hub import DEFAULT_PRETRAINED, PREFIX
from gendrive.sim.bench import load_benchmark
from gendrive.sim.checkpoint_eval import ClosedLoopValidator
from gendrive.sim.compare import compare_runs
from gendrive.sim.evaluate import EvalConfig
from gendrive.sim.metrics import CLS_METRICS
from gendrive.sim.results import FIGURES, is_scored, read_rows
from gendrive.sim.resume import evaluate_once
from gendrive.sim.stats import BootstrapConfig
from gendrive.train.checkpoint import resolve_checkpoint

TABLE_FILE = "table1.json"
BASE_SINGLE = "base_single"

#: the paper's Table I on nuPlan's reduced Val14 (score, collision, progress), by our row label
PAPER = {
    "base_single": (0.8260, 0.9160, 0.8435),
    "base_multi_pdm": (0.8087, 0.9253, 0.8587),
    "base_multi_learned": (0.8512, 0.9365, 0.8664),
    "finetuned_single": (0.8633, 0.9414, 0.9012),
    "finetuned_multi": (0.8753, 0.9572, 0.8994),
    "pdm_finetuned_single": (0.8550, 0.9455, 0.8655),
    "pdm_closed": (0.9121, 0.9701, 0.9268),
}

#: the paper's claims on the score: (row A, row B, margin): A's score > B's + margin
ORDERINGS = (
    ("finetuned_multi", "finetuned_single", 0.0),
    ("finetuned_single", "base_multi_learned", 0.0),
    ("base_multi_learned", "base_single", 0.0),
    ("base_multi_learned", "base_multi_pdm", 0.0),
    ("finetuned_single", "pdm_finetuned_single", 0.0),
    ("finetuned_single", "base_single", 0.10),  # the target: fine-tuning adds at least 0.10
)


@dataclass(frozen=True)
class Table1Config:
    """Settings of `gendrive table1`.

    Attributes:
        bench: a built benchmark's folder (`gendrive.sim.bench`).
        base: the base generator (a run, checkpoint or `pretrained:NAME`).
        evaluator: the scene evaluator of the "Multiple + Learned" rows (a `gendrive train reward` run; None: those
            rows are not run).
        finetuned: the generator fine-tuned with the learned reward (a `gendrive train ddpo` run).
        pdm_finetuned: the generator fine-tuned with `--reward pdm`.
        samples: S, scenes per plan of the "Multiple" rows (16 in the paper).
        limit: evaluate only the first `limit` scenarios of the benchmark.
        workers: evaluation processes per row.
        seed: the Gen-Drive planner's noise seed.
        bootstrap: intervals and paired tests.
    """

    bench: str
    base: str = f"{PREFIX}{DEFAULT_PRETRAINED}"
    evaluator: str | None = None
    finetuned: str | None = None
    pdm_finetuned: str | None = None
    samples: int = 16
    limit: int | None = None
    workers: int = 1
    seed: int = 0
    bootstrap: BootstrapConfig = field(default_factory=BootstrapConfig)


@dataclass(frozen=True)
class Row:
    """One row of Table I.

    Attributes:
        label: short name, the row's folder.
        name: the paper's name of the row.
        description: what it is.
        planner: the registered planner.
        checkpoint: the generator of a Gen-Drive row (resolved), None for the baselines.
        samples: scenes per plan of a Gen-Drive row.
        select: the plan selection rule of a Gen-Drive row with samples > 1.
        evaluator: the scene evaluator of `select=learned` (resolved).
        missing: why the row cannot be run ("" when it can).
    """

    label: str
    name: str
    description: str
    planner: str
    checkpoint: str | None = None
    samples: int = 1
    select: str = "pdm"
    evaluator: str | None = None
    missing: str = ""

    @property
    def learned(self) -> bool:
        return self.planner == "gendrive"


BASELINES = (
    Row(
        "pdm_closed", "PDM-Closed", "tuplan_garage's PDM-Closed: 15 IDM proposals scored by the PDM score", "pdm_closed"
    ),
    Row("idm", "IDM", "nuPlan's IDM planner along the route centreline", "idm"),
    Row("constant_velocity", "Constant velocity", "straight on at the current speed and heading", "constant_velocity"),
    Row(
        "log_replay", "Log replay", "the expert: replays the logged ego future (an oracle, reads the log)", "log_replay"
    ),
)


def _resolved(path: str | None) -> str | None:
    """A run, checkpoint or `pretrained:NAME` as its checkpoint folder (None stays None)."""
    return None if path is None else str(resolve_checkpoint(path))


def table1_rows(config: Table1Config) -> list[Row]:
    """The rows of `config`, the paper's order, then the baselines (module docstring).

    Raises:
        ReadError: a given generator or evaluator is not there.
    """
    base, finetuned = _resolved(config.base), _resolved(config.finetuned)
    pdm_finetuned, evaluator = _resolved(config.pdm_finetuned), _resolved(config.evaluator)
    S = config.samples
    no_evaluator, no_finetuned = "no --evaluator given", "no --finetuned given"
    single = "one scene per plan"
    pdm, learned = (
        f"{S} scenes per plan, the PDM score's choice",
        f"{S} scenes per plan, the learned evaluator's choice",
    )
    rows = [
        Row(BASE_SINGLE, "Gen-Drive (Single)", f"base generator, {single}", "gendrive", base),
        Row("base_multi_pdm", "Gen-Drive (Multiple + PDM)", f"base generator, {pdm}", "gendrive", base, S),
        Row(
            "base_multi_learned",
            "Gen-Drive (Multiple + Learned)",
            f"base generator, {learned}",
            "gendrive",
            base,
            S,
            "learned",
            evaluator,
            "" if evaluator else no_evaluator,
        ),
        Row(
            "finetuned_single",
            "Gen-Drive (Fine-tuned, Single)",
            f"DDPO fine-tuned with the learned reward, {single}",
            "gendrive",
            finetuned,
            missing="" if finetuned else no_finetuned,
        ),
        Row(
            "finetuned_multi",
            "Gen-Drive (Fine-tuned, Multiple)",
            f"DDPO fine-tuned with the learned reward, {learned}",
            "gendrive",
            finetuned,
            S,
            "learned",
            evaluator,
            "; ".join(why for why, given in ((no_finetuned, finetuned), (no_evaluator, evaluator)) if not given),
        ),
        Row(
            "pdm_finetuned_single",
            "Gen-Drive (PDM fine-tuned, Single)",
            f"DDPO fine-tuned with the PDM score as reward, {single}",
            "gendrive",
            pdm_finetuned,
            missing="" if pdm_finetuned else "no --pdm-finetuned given",
        ),
    ]
    return rows + list(BASELINES)


def row_eval_config(config: Table1Config, row: Row) -> EvalConfig:
    """The `gendrive eval` settings of a row on the benchmark."""
    if row.learned:
        select = row.select if row.samples > 1 else "pdm"  # one plan: nothing to select
        validator = ClosedLoopValidator(
            config.bench, row.samples, select, config.workers, config.limit, config.seed, row.evaluator, bench=True
        )
        return validator.config(row.checkpoint or "")
    return EvalConfig(data=config.bench, planner=row.planner, workers=config.workers, limit=config.limit, bench=True)


def spread(values: np.ndarray) -> dict[str, float]:
    """How a figure spreads over the scenarios: population std, min, 10 / 50 / 90 % quantiles, max, and the shares
    of scenarios at 0 and at 1."""
    v = np.asarray(values, dtype=np.float64)
    q10, median, q90 = np.quantile(v, [0.1, 0.5, 0.9])
    return {
        "std": float(v.std()),
        "min": float(v.min()),
        "q10": float(q10),
        "median": float(median),
        "q90": float(q90),
        "max": float(v.max()),
        "share_zero": float(np.mean(v == 0.0)),
        "share_one": float(np.mean(v == 1.0)),
    }


def row_figures(summary: dict[str, Any], folder: Path) -> dict[str, Any]:
    """A finished row's figures: counts, the Table I columns, every metric, intervals, per type, spread."""
    scored = [r for r in read_rows(folder / "scenarios.csv") if is_scored(r)]
    return {
        **{k: summary.get(k) for k in ("scenarios_given", "scenarios_scored", "scenarios_errored")},
        "seconds_per_scenario_mean": summary.get("seconds_per_scenario_mean"),
        **{name: summary[name] for name in FIGURES},
        "metrics": {m: summary.get(m) for m in CLS_METRICS},
        "ci": summary.get("ci", {}),
        "by_type": summary.get("by_type", {}),
        "spread": {name: spread([float(r[col]) for r in scored]) for name, col in FIGURES.items()} if scored else {},
    }


def check_orderings(rows: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """The paper's claims (`ORDERINGS`) on our scores: `holds` is None when a row did not run or scored nothing."""
    checks = []
    for a, b, margin in ORDERINGS:
        score_a, score_b = rows.get(a, {}).get("score"), rows.get(b, {}).get("score")
        holds = None if score_a is None or score_b is None else bool(score_a > score_b + margin)
        claim = f"{a} > {b}" + (f" + {margin:.2f}" if margin else "")
        checks.append(
            {"claim": claim, "a": a, "b": b, "margin": margin, "score_a": score_a, "score_b": score_b, "holds": holds}
        )
    return checks


def run_table1(
    config: Table1Config,
    out: str | Path,
    on_row: Callable[[Row, str], None] | None = None,
    progress: Callable[[int, int | None], None] | None = None,
) -> dict[str, Any]:
    """Evaluate (or reuse) every row of Table I on the benchmark and write `OUT/table1.json`.

    Args:
        config: the table's settings.
        out: output folder: one `gendrive eval` result folder per row and `table1.json`.
        on_row: called as on_row(row, status): "not run" for a row that cannot run; "running" when one starts, then
            "ran" or "reused" when it is done.
        progress: the running row's `evaluate` progress callback.

    Returns:
        The content of `table1.json` (module docstring).

    Raises:
        ReadError: the benchmark does not verify, or a generator or evaluator is not there (before any row runs).
    """
    out = Path(out)
    bench = load_benchmark(config.bench)
    rows = table1_rows(config)
    entries: dict[str, dict[str, Any]] = {}
    for row in rows:
        entry: dict[str, Any] = {"label": row.label, "name": row.name, "description": row.description}
        entry["settings"] = {k: v for k, v in asdict(row).items() if k not in ("label", "name", "description")}
        entry["paper"] = dict(zip(FIGURES, PAPER[row.label], strict=True)) if row.label in PAPER else None
        if row.missing:
            entry.update(status="not run", reason=row.missing)
            if on_row:
                on_row(row, "not run")
        else:
            eval_config, folder = row_eval_config(config, row), out / row.label
            if on_row:
                on_row(row, "running")
            summary, reused = evaluate_once(eval_config, folder, progress)
            entry.update(status="reused" if reused else "ran", folder=str(folder), **row_figures(summary, folder))
            if on_row:
                on_row(row, entry["status"])
        entries[row.label] = entry
    base = entries[BASE_SINGLE]
    for row in rows:
        entry = entries[row.label]
        if row.learned and row.label != BASE_SINGLE and "folder" in entry and "folder" in base:
            try:
                entry["vs_base_single"] = compare_runs(base["folder"], entry["folder"], config.bootstrap).to_dict()
            except ValueError as exc:  # no scenario scored in both: said, not hidden
                entry["vs_base_single"] = {"error": str(exc)}
    table = {
        "bench": bench.provenance(),
        "config": json.loads(json.dumps(asdict(config), default=str)),
        "rows": list(entries.values()),
        "orderings": check_orderings(entries),
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / TABLE_FILE).write_text(json.dumps(table, indent=1) + "\n")
    return table

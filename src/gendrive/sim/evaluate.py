"""`evaluate`: closed-loop evaluation of a planner over every scenario of a dataset, nuPlan's CLS-NR scores.

Writes into the output folder:

* `config.json`: the evaluation and simulation settings;
* `scenarios.csv`: one row per scenario (every metric score, the CLS-NR score, timings) and one per failure, with
  its error; nothing is dropped: given = scored + errored;
* `summary.json`: planner, config, counts, mean score, the paper's Table I columns (collision, progress), the mean
  of every metric and timings.
"""

from __future__ import annotations

import csv
import inspect
import json
import logging
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gendrive.data import ReadError, read_scenarios
from gendrive.data.options import parse_key_values, parse_source_options
from gendrive.data.reader import check_source_options
from gendrive.data.scenario import Scenario
from gendrive.planning import get_planner, planner_factory
from gendrive.planning.base import Planner
from gendrive.sim.dispatch import make_dispatcher
from gendrive.sim.metrics import CLS_METRICS, MetricContext, run_metrics, scenario_score, summarize
from gendrive.sim.simulator import SimulationConfig, Simulator

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EvalConfig:
    """Settings of one evaluation run.

    Attributes:
        data: a converted dataset or raw files (anything `read_scenarios` reads).
        planner: planner name (`gendrive.planning.available_planners()`).
        checkpoint: passed to the planner factory (learned planners).
        samples: passed to the planner factory as `samples` (scenes generated per plan, learned planners).
        options: more planner options, `key=value` strings (values parsed as JSON, else kept as strings).
        replan_hz: planner calls per second (1 as in the paper; 10 replans every step).
        tracker: `ilqr` (the paper's) or `lqr`.
        workers: local processes.
        ray_address: a Ray cluster to use instead of local processes.
        limit: evaluate only the first `limit` scenarios.
        format: force an input format.
        source_options: reader options for raw files, `FORMAT.KEY=VALUE` strings (`Source.with_options`, e.g.
            `av2_sensor.future=15`); none for a converted dataset.
    """

    data: str
    planner: str
    checkpoint: str | None = None
    samples: int | None = None
    options: tuple[str, ...] = ()
    replan_hz: float = 1.0
    tracker: str = "ilqr"
    workers: int = 1
    ray_address: str | None = None
    limit: int | None = None
    format: str | None = None
    source_options: tuple[str, ...] = ()

    def simulation(self) -> SimulationConfig:
        if self.replan_hz <= 0:
            raise ValueError(f"replan_hz must be positive, got {self.replan_hz}")
        return SimulationConfig(replan_interval_s=1.0 / self.replan_hz, tracker=self.tracker)

    def planner_options(self) -> dict[str, Any]:
        """The keyword options of the planner factory (None values are dropped by `get_planner`)."""
        return {"checkpoint": self.checkpoint, "samples": self.samples, **parse_key_values(self.options)}

    def reader_options(self) -> dict[str, dict[str, Any]]:
        """`source_options` as `read_scenarios` takes them, {format: {key: value}}."""
        return parse_source_options(self.source_options)


def check_planner_options(name: str, factory: Callable[..., Planner], options: dict[str, Any]) -> None:
    """Raise `ValueError` when the planner's factory takes none of some given (non-None) options, or when its
    `validate_options` classmethod (if it has one: checks that need no model, e.g. that a checkpoint exists)
    rejects them."""
    given = {k: v for k, v in options.items() if v is not None}
    try:
        inspect.signature(factory).bind_partial(**given)
    except TypeError as exc:
        raise ValueError(f"planner {name!r} does not take these options {sorted(given)}: {exc}") from exc
    validate = getattr(factory, "validate_options", None)
    if validate is not None:
        validate(**given)


@dataclass(frozen=True)
class Task:
    """One unit of work sent to a worker: a scenario (or the read error of an input item)."""

    scenario: Scenario | None
    planner: str
    planner_options: dict[str, Any] = field(default_factory=dict)
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    read_error: str | None = None
    source_path: str = ""


_PLANNERS: dict[tuple, Planner] = {}  # one planner per worker process, re-initialised for every scenario


def cached_planner(name: str, options: dict[str, Any]) -> Planner:
    """The planner `name` built with `options`, once per process (planners are re-initialised per scenario)."""
    key = (name, tuple(sorted(options.items())))
    if key not in _PLANNERS:
        _PLANNERS[key] = get_planner(name, **options)
    return _PLANNERS[key]


def evaluate_scenario(task: Task) -> dict[str, Any]:
    """Simulate and score one scenario; failures become a row with the error (never an exception)."""
    if task.scenario is None:
        return {"scenario_id": "", "source": "", "path": task.source_path, "error": task.read_error}
    scenario = task.scenario
    row: dict[str, Any] = {"scenario_id": scenario.scenario_id, "source": scenario.source, "path": task.source_path}
    try:
        t0 = time.perf_counter()
        history = Simulator(task.simulation).run(scenario, cached_planner(task.planner, task.planner_options))
        t1 = time.perf_counter()
        results = run_metrics(MetricContext(history), list(CLS_METRICS))
        scores = {name: r.score for name, r in results.items()}
        row.update(scores)
        row["score"] = scenario_score(scores)
        row["simulation_s"] = t1 - t0
        row["metrics_s"] = time.perf_counter() - t1
        row["planning_s_mean"] = float(np.mean(history.planning_time_s)) if len(history.planning_time_s) else 0.0
        row["error"] = ""
    except Exception as exc:
        log.debug("scenario %s failed:\n%s", scenario.scenario_id, traceback.format_exc())
        row["error"] = f"{type(exc).__name__}: {exc}"
    return row


def _tasks(config: EvalConfig) -> Iterator[Task]:
    simulation, options = config.simulation(), config.planner_options()
    failures: list[ReadError] = []
    scenarios = read_scenarios(config.data, config.format, failures.append, source_options=config.reader_options())
    for count, scenario in enumerate(scenarios):
        while failures:
            err = failures.pop(0)
            yield Task(None, config.planner, read_error=err.reason, source_path=err.path)
        if config.limit is not None and count >= config.limit:
            break
        yield Task(scenario, config.planner, options, simulation)
    for err in failures:
        yield Task(None, config.planner, read_error=err.reason, source_path=err.path)


def evaluate(
    config: EvalConfig, out: str | Path, progress: Callable[[int, int | None], None] | None = None
) -> dict[str, Any]:
    """Evaluate `config.planner` on every scenario of `config.data` and write the result files into `out`.

    Args:
        config: the run's settings.
        out: output folder (created).
        progress: called with (done, total or None while the input is still being read) after each scenario.

    Returns:
        The summary (as written to `summary.json`).
    """
    out = Path(out)
    check_source_options(config.data, config.reader_options())
    out.mkdir(parents=True, exist_ok=True)
    factory = planner_factory(config.planner)  # fail fast on a bad name; planners are built in the workers
    check_planner_options(config.planner, factory, config.planner_options())
    run_config = {"eval": asdict(config), "simulation": config.simulation().to_dict()}
    (out / "config.json").write_text(json.dumps(run_config, indent=2, default=str))
    dispatcher = make_dispatcher(config.workers, config.ray_address)
    rows: list[dict[str, Any]] = []
    submitted = {"n": 0, "done": False}

    def counted() -> Iterator[Task]:
        for task in _tasks(config):
            submitted["n"] += 1
            yield task
        submitted["done"] = True

    start = time.perf_counter()
    for _, row in dispatcher.map_unordered(evaluate_scenario, counted()):
        rows.append(row)
        if progress is not None:
            progress(len(rows), submitted["n"] if submitted["done"] else None)
    if progress is not None:
        progress(len(rows), len(rows))
    wall = time.perf_counter() - start
    rows.sort(key=lambda r: (r["scenario_id"], r["path"]))
    scored = [r for r in rows if not r["error"]]
    summary = {
        "planner": config.planner,
        "uses_log_future": bool(getattr(factory, "uses_log_future", False)),
        "config": run_config,
        "scenarios_given": len(rows),
        "scenarios_scored": len(scored),
        "scenarios_errored": len(rows) - len(scored),
        **summarize(scored),
        "seconds_total": wall,
        "seconds_per_scenario_mean": float(np.mean([r["simulation_s"] + r["metrics_s"] for r in scored]))
        if scored
        else None,
    }
    _write_csv(out / "scenarios.csv", rows)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


CSV_COLUMNS = (
    "scenario_id",
    "source",
    "path",
    "score",
    *CLS_METRICS,
    "simulation_s",
    "metrics_s",
    "planning_s_mean",
    "error",
)


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_COLUMNS, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: row.get(k, "") for k in CSV_COLUMNS})

"""`evaluate`: closed-loop evaluation of a planner over every scenario of a dataset, nuPlan's CLS-NR scores (CLS-R
with reactive agents, `agents="idm"`; CLS-R (SUMO) with SUMO driving the agents of synthetic scenarios,
`agents="sumo"`).

Writes into the output folder:

* `config.json`: the evaluation and simulation settings;
* `scenarios.csv`: one row per scenario (every metric score, the CLS-NR score, timings) and one per failure, with
  its error, and one per scene with no future to simulate (history-only test-split files, `skipped`); nothing is
  dropped: given = scored + errored + skipped;
* `summary.json`: planner, config, the agents and the aggregation they make (`agents`, `aggregation`: CLS-NR for
  log replay, CLS-R for IDM agents, CLS-R (SUMO) for SUMO's), counts, mean score, the paper's Table I columns
  (collision, progress), the mean of every metric, bootstrap 95 % intervals of score, collision and progress
  (`ci`), the same figures per scenario type (`by_type`) and per source (`by_source`) with their counts
  (`gendrive.sim.results`), and timings.

The scenarios come from a dataset (`data`) or a built benchmark (`bench`, `gendrive.sim.bench`), which is
verified against its hashes before any simulation; its name, version and content hash go into both JSON files.
"""

from __future__ import annotations

import contextlib
import inspect
import json
import logging
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gendrive.data import ReadError, read_scenarios
from gendrive.data.options import parse_key_values, parse_source_options
from gendrive.data.reader import check_source_options, discover
from gendrive.data.scenario import Scenario
from gendrive.planning import get_planner, planner_factory
from gendrive.planning.base import Planner
from gendrive.sim.bench import Benchmark, load_benchmark, read_benchmark
from gendrive.sim.dispatch import make_dispatcher
from gendrive.sim.metrics import AGGREGATIONS, CLS_METRICS, MetricContext, run_metrics, scenario_score, summarize
from gendrive.sim.results import TAG_SEPARATOR, is_scored, uncertainty_summary, write_rows
from gendrive.sim.simulator import NO_FUTURE, SimulationConfig, Simulator, has_future
from gendrive.sim.stats import BootstrapConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EvalConfig:
    """Settings of one evaluation run.

    Attributes:
        data: a converted dataset or raw files (anything `read_scenarios` reads), or with `bench` a built
            benchmark's folder.
        planner: planner name (`gendrive.planning.available_planners()`).
        checkpoint: passed to the planner factory (learned planners).
        samples: passed to the planner factory as `samples` (scenes generated per plan, learned planners).
        options: more planner options, `key=value` strings (values parsed as JSON, else kept as strings).
        replan_hz: planner calls per second (1 as in the paper; 10 replans every step).
        tracker: `ilqr` (the paper's) or `lqr`.
        agents: the other agents replay the log (`log`, CLS-NR), are reactive IDM agents (`idm`, CLS-R) or are
            driven by SUMO (`sumo`, CLS-R (SUMO); a scenario not from `gendrive data synth` is a failed row).
        workers: local processes.
        ray_address: a Ray cluster to use instead of local processes.
        limit: evaluate only the first `limit` scenarios.
        format: force an input format.
        source_options: reader options for raw files, `FORMAT.KEY=VALUE` strings (`Source.with_options`, e.g.
            `av2_sensor.future=15`); none for a converted dataset.
        bench: `data` is a benchmark (`gendrive.sim.bench`): verified first, its listed scenarios evaluated.
        horizon_s: simulate at most this long after each scenario's current time (`SimulationConfig.horizon_s`);
            None runs every scenario to its end.
        bootstrap: how the summary's intervals are computed.
    """

    data: str
    planner: str
    checkpoint: str | None = None
    samples: int | None = None
    options: tuple[str, ...] = ()
    replan_hz: float = 1.0
    tracker: str = "ilqr"
    agents: str = "log"
    workers: int = 1
    ray_address: str | None = None
    limit: int | None = None
    format: str | None = None
    source_options: tuple[str, ...] = ()
    bench: bool = False
    horizon_s: float | None = None
    bootstrap: BootstrapConfig = field(default_factory=BootstrapConfig)

    def simulation(self) -> SimulationConfig:
        if self.replan_hz <= 0:
            raise ValueError(f"replan_hz must be positive, got {self.replan_hz}")
        roots = sumo_roots(self) if self.agents == "sumo" else ()
        return SimulationConfig(
            replan_interval_s=1.0 / self.replan_hz,
            tracker=self.tracker,
            agents=self.agents,
            sumo_roots=roots,
            horizon_s=self.horizon_s,
        )

    def planner_options(self) -> dict[str, Any]:
        """The keyword options of the planner factory (None values are dropped by `get_planner`)."""
        return {"checkpoint": self.checkpoint, "samples": self.samples, **parse_key_values(self.options)}

    def reader_options(self) -> dict[str, dict[str, Any]]:
        """`source_options` as `read_scenarios` takes them, {format: {key: value}}."""
        return parse_source_options(self.source_options)


def sumo_roots(config: EvalConfig) -> tuple[str, ...]:
    """The absolute folders the scenarios of `config.data` are read from, which their `metadata["sumo"]` paths are
    relative to: a benchmark's items (its `scenarios/` folder), or the dataset's folder and its items' (a folder
    item itself, a file's folder)."""
    if config.bench:
        bench = read_benchmark(config.data)
        items = [bench.root / item.path for item in bench.items]
    else:
        path = Path(config.data)
        items = [path]
        with contextlib.suppress(ReadError):  # an unreadable input is reported when the scenarios are read
            items += [item for item, _ in discover(path, config.format).items]
    return tuple(sorted({str((p if p.is_dir() else p.parent).resolve()) for p in items}))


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
    """One unit of work sent to a worker: a scenario (or the read error of an input item), with the type a
    benchmark lists it under (empty outside SUMO benchmarks)."""

    scenario: Scenario | None
    planner: str
    planner_options: dict[str, Any] = field(default_factory=dict)
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    read_error: str | None = None
    source_path: str = ""
    scenario_type: str = ""


_PLANNERS: dict[tuple, Planner] = {}  # one planner per worker process, re-initialised for every scenario


def cached_planner(name: str, options: dict[str, Any]) -> Planner:
    """The planner `name` built with `options`, once per process (planners are re-initialised per scenario)."""
    key = (name, tuple(sorted(options.items())))
    if key not in _PLANNERS:
        _PLANNERS[key] = get_planner(name, **options)
    return _PLANNERS[key]


def _task_row(task: Task) -> dict[str, Any]:
    """The columns of a task's row that name its scenario (or the input item that could not be read)."""
    if task.scenario is None:
        return {"scenario_id": "", "source": "", "path": task.source_path, "error": task.read_error}
    return {
        "scenario_id": task.scenario.scenario_id,
        "source": task.scenario.source,
        "path": task.source_path,
        "scenario_type": task.scenario_type,
        "tags": TAG_SEPARATOR.join(task.scenario.tags),
    }


def sumo_backends(rows: list[dict[str, Any]]) -> dict[str, dict[str, int]]:
    """`{"sumo_backends": {backend: scenarios}}`, the backends SUMO ran with (empty without SUMO agents)."""
    counts = Counter(r["sumo_backend"] for r in rows if r.get("sumo_backend"))
    return {"sumo_backends": dict(sorted(counts.items()))} if counts else {}


def lost_row(task: Task, reason: str) -> dict[str, Any]:
    """The row of a task whose worker died past the dispatcher's retries: an errored scenario, not a crash."""
    return {**_task_row(task), "error": reason}


def evaluate_scenario(task: Task) -> dict[str, Any]:
    """Simulate and score one scenario; failures become a row with the error (never an exception)."""
    row = _task_row(task)
    if task.scenario is None:
        return row
    scenario = task.scenario
    if not has_future(scenario):  # not a failure: such scenes are reported once, as a class, with their count
        row.update(error="", skipped=NO_FUTURE)
        return row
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
        if task.simulation.agents == "sumo":
            row["sumo_backend"] = history.config["sumo_backend"]
        row["error"] = ""
    except Exception as exc:
        log.debug("scenario %s failed:\n%s", scenario.scenario_id, traceback.format_exc())
        row["error"] = f"{type(exc).__name__}: {exc}"
    return row


def eval_scenarios(
    config: EvalConfig, on_error: Callable[[ReadError], None], bench: Benchmark | None = None
) -> Iterator[Scenario]:
    """The scenarios an evaluation runs on: those `bench` (by default the benchmark in `config.data`) lists when
    `config.bench`, else every scenario read from `config.data`; read failures go to `on_error`."""
    if config.bench:
        return (bench or load_benchmark(config.data)).scenarios(on_error)
    return read_scenarios(config.data, config.format, on_error, source_options=config.reader_options())


def _tasks(config: EvalConfig, bench: Benchmark | None) -> Iterator[Task]:
    simulation, options = config.simulation(), config.planner_options()
    types = bench.scenario_types() if bench is not None else {}
    failures: list[ReadError] = []
    for count, scenario in enumerate(eval_scenarios(config, failures.append, bench)):
        while failures:
            err = failures.pop(0)
            yield Task(None, config.planner, read_error=err.reason, source_path=err.path)
        if config.limit is not None and count >= config.limit:
            break
        yield Task(scenario, config.planner, options, simulation, scenario_type=types.get(scenario.scenario_id, ""))
    for err in failures:
        yield Task(None, config.planner, read_error=err.reason, source_path=err.path)


def evaluate(
    config: EvalConfig, out: str | Path, progress: Callable[[int, int | None], None] | None = None
) -> dict[str, Any]:
    """Evaluate `config.planner` on every scenario of `config.data` (or of the benchmark there) and write the
    result files into `out`.

    Args:
        config: the run's settings.
        out: output folder (created).
        progress: called with (done, total or None while the input is still being read) after each scenario.

    Returns:
        The summary (as written to `summary.json`).

    Raises:
        ReadError: `config.bench` and the benchmark does not verify (nothing is simulated or written).
    """
    out = Path(out)
    factory = planner_factory(config.planner)  # fail fast on a bad name; planners are built in the workers
    check_planner_options(config.planner, factory, config.planner_options())
    check_source_options(config.data, config.reader_options())
    if config.bench and (config.format or config.source_options):
        raise ValueError("a benchmark names the reader of each of its files: give no format or reader options")
    bench = load_benchmark(config.data) if config.bench else None
    out.mkdir(parents=True, exist_ok=True)
    run_config = {"eval": asdict(config), "simulation": config.simulation().to_dict()}
    if bench is not None:
        run_config["bench"] = bench.provenance()
    (out / "config.json").write_text(json.dumps(run_config, indent=2, default=str))
    dispatcher = make_dispatcher(config.workers, config.ray_address)
    rows: list[dict[str, Any]] = []
    submitted = {"n": 0, "done": False}

    def counted() -> Iterator[Task]:
        for task in _tasks(config, bench):
            submitted["n"] += 1
            yield task
        submitted["done"] = True

    start = time.perf_counter()
    for _, row in dispatcher.map_unordered(evaluate_scenario, counted(), on_lost=lost_row):
        rows.append(row)
        if progress is not None:
            progress(len(rows), submitted["n"] if submitted["done"] else None)
    if progress is not None:
        progress(len(rows), len(rows))
    wall = time.perf_counter() - start
    rows.sort(key=lambda r: (r["scenario_id"], r["path"]))
    skipped: dict[str, int] = {}
    for r in rows:
        if r.get("skipped"):
            skipped[r["skipped"]] = skipped.get(r["skipped"], 0) + 1
    scored = [r for r in rows if is_scored(r)]
    summary = {
        "planner": config.planner,
        "uses_log_future": bool(getattr(factory, "uses_log_future", False)),
        "agents": config.agents,
        "aggregation": AGGREGATIONS[config.agents],
        "config": run_config,
        "scenarios_given": len(rows),
        "scenarios_scored": len(scored),
        "scenarios_errored": sum(1 for r in rows if r["error"]),
        "scenarios_skipped": skipped,
        **sumo_backends(rows),
        **summarize(scored),
        **uncertainty_summary(scored, config.bootstrap),
        "seconds_total": wall,
        "seconds_per_scenario_mean": float(np.mean([r["simulation_s"] + r["metrics_s"] for r in scored]))
        if scored
        else None,
    }
    write_rows(out / "scenarios.csv", rows)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary

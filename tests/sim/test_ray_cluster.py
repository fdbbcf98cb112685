"""The `--ray` path on a real local Ray cluster (`ray start`, 2 CPUs): SUMO scenarios scored once each with the
local pool's results, through the library and the CLI; a worker killed mid-task retried by Ray, and a task lost past
its retries reported as one errored row (count in = count out + count reported)."""

from __future__ import annotations

import csv
import os
import signal
import threading
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.data import read_scenarios
from gendrive.data.synth import SynthConfig, synthesize
from gendrive.sim.dispatch import RayCluster, TaskLostError
from gendrive.sim.evaluate import EvalConfig, Task, evaluate, evaluate_scenario, lost_row

pytestmark = pytest.mark.slow

#: columns that hold timings (they differ between any two runs)
TIMINGS = ("simulation_s", "metrics_s", "planning_s_mean")
SCENARIOS = 6


def rows(out: Path) -> dict[str, dict[str, str]]:
    """scenarios.csv by scenario id without the timing columns; fails on a scenario listed twice."""
    read = list(csv.DictReader((out / "scenarios.csv").open()))
    by_id = {r["scenario_id"]: {k: v for k, v in r.items() if k not in TIMINGS} for r in read}
    assert len(by_id) == len(read), "a scenario is listed twice"
    return by_id


@pytest.fixture(scope="module")
def sumo(tmp_path_factory) -> Path:
    """Six scenarios from one SUMO run of `gendrive data synth` (the synth tests' seed)."""
    path = tmp_path_factory.mktemp("ray-synth") / "data"
    report = synthesize(path, SCENARIOS, seed=7, workers=1, config=SynthConfig(scenarios_per_run=SCENARIOS))
    assert report.written == SCENARIOS
    return path


@pytest.fixture(scope="module")
def local(sumo, tmp_path_factory) -> dict[str, dict[str, str]]:
    """IDM on the scenarios on a local pool of 2 processes: the reference rows."""
    out = tmp_path_factory.mktemp("local")
    summary = evaluate(EvalConfig(data=str(sumo), planner="idm", workers=2), out)
    assert summary["scenarios_scored"] == SCENARIOS
    return rows(out)


class WorkerKiller(threading.Thread):
    """Kills (SIGKILL) the first `count` Ray workers of `head` seen running a task named `task`, each mid-task."""

    def __init__(self, head, task: str, count: int = 1) -> None:
        super().__init__(daemon=True)
        self.head, self.title, self.count = head, f"ray::{task}".encode(), count
        self.killed: list[int] = []
        self.finished = threading.Event()

    def run(self) -> None:
        while len(self.killed) < self.count and not self.finished.is_set():
            for pid in self.head.processes():
                try:
                    title = Path(f"/proc/{pid}/cmdline").read_bytes()
                except OSError:
                    continue
                if title.split(b"\0")[0] == self.title and pid not in self.killed:
                    os.kill(pid, signal.SIGKILL)
                    self.killed.append(pid)
                    break
            time.sleep(0.02)


def test_eval_on_ray_scores_every_scenario_once_as_the_local_pool(ray_cluster, sumo, local, tmp_path):
    summary = evaluate(EvalConfig(data=str(sumo), planner="idm", ray_address=ray_cluster.address), tmp_path)
    assert summary["scenarios_given"] == summary["scenarios_scored"] == SCENARIOS
    assert rows(tmp_path) == local


def test_the_cli_runs_eval_on_the_cluster(ray_cluster, sumo, local, tmp_path):
    out = tmp_path / "cli"
    args = ["eval", "--data", str(sumo), "--planner", "idm", "--ray", ray_cluster.address, "--out", str(out)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert f"{SCENARIOS} of {SCENARIOS} scenarios scored, 0 errored" in " ".join(result.output.split())
    assert rows(out) == local


def test_a_worker_killed_mid_task_is_retried_and_nothing_is_lost_or_doubled(ray_cluster, sumo, local, tmp_path):
    killer = WorkerKiller(ray_cluster, "evaluate_scenario")
    killer.start()
    try:
        summary = evaluate(EvalConfig(data=str(sumo), planner="idm", ray_address=ray_cluster.address), tmp_path)
    finally:
        killer.finished.set()
        killer.join()
    assert len(killer.killed) == 1, "no worker was seen running a scenario"
    assert summary["scenarios_scored"] == SCENARIOS and summary["scenarios_errored"] == 0
    assert rows(tmp_path) == local


def test_a_task_lost_past_its_retries_is_one_reported_row(ray_cluster, sumo, local):
    tasks = [Task(s, "idm") for s in read_scenarios(sumo)]
    killer = WorkerKiller(ray_cluster, "evaluate_scenario")
    killer.start()
    try:
        dispatcher = RayCluster(ray_cluster.address, max_retries=0)
        out = dict(dispatcher.map_unordered(evaluate_scenario, tasks, on_lost=lost_row))
    finally:
        killer.finished.set()
        killer.join()
    assert len(killer.killed) == 1 and sorted(out) == list(range(len(tasks)))
    lost = [r for r in out.values() if r["error"]]
    assert len(lost) == 1 and "lost with its Ray worker after 0 retries" in lost[0]["error"]
    assert lost[0]["scenario_id"] in local and lost[0]["path"] == ""
    scored = {r["scenario_id"] for r in out.values() if not r["error"]}
    assert scored | {lost[0]["scenario_id"]} == set(local) and len(scored) == len(tasks) - 1


def test_the_dispatcher_retries_a_dead_worker_and_raises_on_a_loss_nobody_reports(ray_cluster, tmp_path):
    def exit_once(item: tuple[int, str]) -> int:
        """item = (value, marker file): the worker process exits at once if the file is missing (creating it), so
        the task dies once and succeeds when Ray runs it again; "" never exits. (Local: pickled by value, so that
        a fresh worker need not import this test module.)"""
        value, marker = item
        if marker and not os.path.exists(marker):
            Path(marker).touch()
            os._exit(1)
        return value * value

    items = [(i, str(tmp_path / "dies-once") if i == 2 else "") for i in range(5)]
    assert dict(RayCluster(ray_cluster.address, max_retries=1).map_unordered(exit_once, items)) == {
        i: i * i for i in range(5)
    }
    items = [(i, str(tmp_path / "dies-unreported") if i == 1 else "") for i in range(3)]
    with pytest.raises(TaskLostError, match=r"after 0 retries: WorkerCrashedError"):
        list(RayCluster(ray_cluster.address, max_retries=0).map_unordered(exit_once, items))

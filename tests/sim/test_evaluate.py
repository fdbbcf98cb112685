import csv
import json
import sys

import pytest
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.data.shards import write_shard
from gendrive.sim.dispatch import InProcess, ProcessPool, RayCluster
from gendrive.sim.evaluate import EvalConfig, evaluate
from gendrive.sim.metrics import CLS_METRICS
from gendrive.testing import AgentSpec, make_scenario, straight_road


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    road = straight_road()
    scenarios = [
        make_scenario(road, [AgentSpec(x=10, speed=10), AgentSpec(x=80, y=3.5, speed=8)], scenario_id="free"),
        make_scenario(road, [AgentSpec(x=10, speed=12), AgentSpec(x=40, speed=5)], scenario_id="rear_end"),
        make_scenario(road, [AgentSpec(x=10, speed=10)], future_steps=0, scenario_id="no_future"),
    ]
    folder = tmp_path_factory.mktemp("ds")
    write_shard(folder / "shard-00000.arrow", scenarios)
    return folder


def test_every_scenario_is_scored_or_reported(dataset, tmp_path):
    summary = evaluate(EvalConfig(data=str(dataset), planner="constant_velocity", tracker="lqr"), tmp_path)
    assert summary["scenarios_given"] == 3 and summary["scenarios_scored"] == 2
    assert summary["scenarios_errored"] + sum(summary["scenarios_skipped"].values()) == 1
    rows = {r["scenario_id"]: r for r in csv.DictReader((tmp_path / "scenarios.csv").open())}
    assert set(rows) == {"free", "rear_end", "no_future"}
    assert "no future" in rows["no_future"]["skipped"]
    assert float(rows["free"]["score"]) > 0.9 and float(rows["rear_end"]["no_ego_at_fault_collisions"]) == 0.0
    assert summary["collision"] == 0.5
    assert all(summary[m] is not None for m in CLS_METRICS)
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert (
        saved["scenarios_given"] == 3 and json.loads((tmp_path / "config.json").read_text())["eval"]["tracker"] == "lqr"
    )


def test_limit_and_progress_callback(dataset, tmp_path):
    calls = []
    summary = evaluate(
        EvalConfig(data=str(dataset), planner="log_replay", tracker="lqr", limit=1),
        tmp_path,
        progress=lambda d, t: calls.append((d, t)),
    )
    assert summary["scenarios_given"] == 1 and calls[-1] == (1, 1)
    assert summary["uses_log_future"] is True and summary["score"] > 0.95


def test_unknown_planner_fails_before_any_work(dataset, tmp_path):
    with pytest.raises(ValueError, match="unknown planner"):
        evaluate(EvalConfig(data=str(dataset), planner="nope"), tmp_path)


def test_cli_writes_the_result_files(dataset, tmp_path):
    out = tmp_path / "cli"
    result = CliRunner().invoke(
        app, ["eval", "--data", str(dataset), "--planner", "constant_velocity", "--tracker", "lqr", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert {p.name for p in out.iterdir()} >= {"summary.json", "scenarios.csv", "config.json"}
    assert "2 of 3 scenarios scored, 0 errored, 1 skipped (no future to simulate)" in " ".join(result.output.split())
    assert "score" in result.output


def square(x):
    return x * x


def test_process_pool_returns_every_result():
    results = dict(ProcessPool(2).map_unordered(abs, iter(range(0, -7, -1))))  # a builtin: light worker start-up
    assert results == {i: i for i in range(7)}
    assert dict(InProcess().map_unordered(square, range(3))) == {0: 0, 1: 1, 2: 4}


def test_missing_ray_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(RuntimeError, match=r"gendrive\[ray\]"):
        list(RayCluster("auto").map_unordered(square, range(2)))


def test_planner_options_are_parsed_as_json_or_kept_as_strings_and_checked_against_the_planner(dataset, tmp_path):
    from gendrive.data.options import parse_key_values as parse_planner_options

    parsed = parse_planner_options(["samples=16", "select=pdm", "threads=null", "ratio=0.5", "flag=true", "xs=[1,2]"])
    assert parsed == {"samples": 16, "select": "pdm", "threads": None, "ratio": 0.5, "flag": True, "xs": (1, 2)}
    with pytest.raises(ValueError, match="key=value"):
        parse_planner_options(["samples"])
    config = EvalConfig(data=str(dataset), planner="constant_velocity", options=("speed=3.0",), tracker="lqr")
    assert evaluate(config, tmp_path / "ok")["scenarios_scored"] == 2  # an option the planner takes
    with pytest.raises(ValueError, match="does not take these options"):
        evaluate(EvalConfig(data=str(dataset), planner="constant_velocity", samples=4), tmp_path / "bad")


def test_scenes_with_no_future_are_one_class_with_their_count_not_errors(dataset, tmp_path):
    summary = evaluate(EvalConfig(data=str(dataset), planner="constant_velocity", workers=1), tmp_path)
    assert summary["scenarios_errored"] == 0 and summary["scenarios_skipped"] == {"no future to simulate": 1}
    rows = {r["scenario_id"]: r for r in csv.DictReader((tmp_path / "scenarios.csv").open())}
    assert rows["no_future"]["skipped"] == "no future to simulate" and rows["no_future"]["error"] == ""
    assert rows["free"]["skipped"] == "" and rows["free"]["score"] != ""


def test_cli_horizon_is_saved_with_the_results(dataset, tmp_path):
    out = tmp_path / "cli"
    command = ["eval", "--data", str(dataset), "--planner", "constant_velocity", "--tracker", "lqr", "--out", str(out)]
    result = CliRunner().invoke(app, [*command, "--horizon", "2"])
    assert result.exit_code == 0, result.output
    config = json.loads((out / "config.json").read_text())
    assert config["eval"]["horizon_s"] == 2.0 and config["simulation"]["horizon_s"] == 2.0
    refused = CliRunner().invoke(app, [*command, "--horizon", "0"])
    assert refused.exit_code == 2 and "--horizon" in refused.output

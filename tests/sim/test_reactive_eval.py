import json

import pytest
from rich.console import Console
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.cli.tables import comparison_table, summary_table
from gendrive.data.shards import write_shard
from gendrive.sim.compare import compare_runs
from gendrive.sim.evaluate import EvalConfig, evaluate
from gendrive.testing import AgentSpec, make_scenario, straight_road


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    road = straight_road()
    scenarios = [
        make_scenario(road, [AgentSpec(x=60, speed=6), AgentSpec(x=30, speed=10)], scenario_id="tailgated"),
        make_scenario(road, [AgentSpec(x=10, speed=10), AgentSpec(x=80, y=3.5, speed=8)], scenario_id="free"),
    ]
    folder = tmp_path_factory.mktemp("reactive-ds")
    write_shard(folder / "shard-00000.arrow", scenarios)
    return folder


@pytest.fixture(scope="module")
def runs(dataset, tmp_path_factory):
    out = {}
    for agents in ("log", "idm"):
        folder = tmp_path_factory.mktemp(f"run-{agents}")
        config = EvalConfig(data=str(dataset), planner="stopped", tracker="lqr", agents=agents, workers=1)
        out[agents] = (folder, evaluate(config, folder))
    return out


def text(table) -> str:
    console = Console(width=200, record=True)
    console.print(table)
    return console.export_text()


def test_summaries_and_tables_name_their_aggregation(runs):
    (_, log), (idm_dir, idm) = runs["log"], runs["idm"]
    assert (log["agents"], log["aggregation"]) == ("log", "CLS-NR")
    assert (idm["agents"], idm["aggregation"]) == ("idm", "CLS-R")
    assert json.loads((idm_dir / "config.json").read_text())["simulation"]["agents"] == "idm"
    assert "CLS-NR" in text(summary_table(log)) and "CLS-R" in text(summary_table(idm))
    assert "CLS-NR" in text(summary_table({k: v for k, v in log.items() if k != "aggregation"}))  # older runs


def test_a_cls_nr_run_and_a_cls_r_run_compare_with_a_warning(runs):
    comparison = compare_runs(runs["log"][0], runs["idm"][0])
    assert comparison.aggregations == ("CLS-NR", "CLS-R") and comparison.paired == 2
    assert any("CLS-NR" in w and "CLS-R" in w for w in comparison.warnings)
    assert comparison.to_dict()["aggregations"] == ["CLS-NR", "CLS-R"]
    title = text(comparison_table(comparison))
    assert "stopped CLS-R" in title and "stopped CLS-NR" in title
    assert not any("CLS" in w for w in compare_runs(runs["idm"][0], runs["idm"][0]).warnings)


def test_cli_agents_option(dataset, tmp_path):
    runner = CliRunner()
    base = ["eval", "--data", str(dataset), "--planner", "constant_velocity", "--tracker", "lqr", "-j", "1"]
    result = runner.invoke(app, [*base, "--agents", "idm", "--out", str(tmp_path / "r")])
    assert result.exit_code == 0, result.output
    assert "CLS-R" in result.output
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["aggregation"] == "CLS-R"
    bad = runner.invoke(app, [*base, "--agents", "sumo-ish", "--out", str(tmp_path / "bad")])
    assert bad.exit_code == 2 and "--agents" in bad.output and not (tmp_path / "bad").exists()
    compared = runner.invoke(app, ["compare", str(tmp_path / "r"), str(tmp_path / "r")])
    assert compared.exit_code == 0, compared.output

"""Reader options (`-s FORMAT.KEY=VALUE`) on `data cache` and `eval` over raw files: checked before any work,
applied to the reader of their format, and saved in the cache manifest / the run's config.json."""

import csv
import json

import pytest
from tests.conftest import shared_data
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.data import read_scenarios
from gendrive.data.shards import write_shard
from gendrive.testing import AgentSpec, make_scenario, straight_road

OPTIONS = ["-s", "av2_sensor.future=3", "-s", "av2_sensor.stride=2"]  # 2 s + 3 s windows every 2 s
PARSED = {"av2_sensor": {"future": 3, "stride": 2}}


def _run(*args: str):
    """The command's result, printed wide enough that no message is wrapped."""
    return CliRunner().invoke(app, list(args), env={"COLUMNS": "400"})


@pytest.fixture(scope="module")
def sensor_log():
    """One raw AV2 sensor log and the ids of the scenarios it is cut into with `OPTIONS` (6, against 2 with the
    defaults)."""
    log = shared_data("av2_sensor_logs") / "3b3570b4-7b0b-3268-a571-b0889dbf40b6"
    ids = sorted(s.scenario_id for s in read_scenarios(log, source_options=PARSED))
    assert len(ids) > len(list(read_scenarios(log)))
    return log, ids


@pytest.fixture
def converted(tmp_path):
    folder = tmp_path / "converted"
    folder.mkdir()
    write_shard(folder / "shard-00000.arrow", [make_scenario(straight_road(), [AgentSpec(x=10)], scenario_id="a")])
    return folder


def test_cache_reads_raw_files_with_the_options_and_saves_them(sensor_log, tmp_path):
    log, ids = sensor_log
    out = tmp_path / "cache"
    args = ["data", "cache", str(log), "--out", str(out), "--config", "small", "-j", "1", *OPTIONS]
    result = _run(*args)
    assert result.exit_code == 0, result.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["options"]["source_options"] == PARSED
    sampled = {sid for split in manifest["samples"].values() for sid in split["scenario_id"]}
    assert sorted(sampled) == ids and manifest["counts"]["scenarios_read"] == len(ids)
    # the same command again finds the finished cache; other options are refused
    assert _run(*args).exit_code == 0
    result = _run(*args[:-2])
    assert result.exit_code == 2 and "built with other options" in result.output


@pytest.mark.parametrize(
    ("option", "message"),
    [("av2_sensor.futur=3", "takes no option futur"), ("nope.x=1", "unknown format 'nope'"), ("future=3", "FORMAT")],
)
def test_cache_checks_the_options_before_any_work(sensor_log, tmp_path, option, message):
    out = tmp_path / "cache"
    result = _run("data", "cache", str(sensor_log[0]), "--out", str(out), "-s", option)
    assert result.exit_code == 2 and message in result.output
    assert not out.exists()


def test_cache_of_a_converted_dataset_takes_no_reader_options(converted, tmp_path):
    out = tmp_path / "cache"
    result = _run("data", "cache", str(converted), "--out", str(out), *OPTIONS)
    assert result.exit_code == 2 and "is a converted dataset: reader options apply to raw files" in result.output
    assert not out.exists()


def test_eval_reads_raw_files_with_the_options_and_saves_them(sensor_log, tmp_path):
    log, ids = sensor_log
    out = tmp_path / "eval"
    result = _run(
        "eval",
        "--data",
        str(log),
        "--planner",
        "log_replay",
        "--tracker",
        "lqr",
        "-j",
        "1",
        "--out",
        str(out),
        *OPTIONS,
    )
    assert result.exit_code == 0, result.output
    config = json.loads((out / "config.json").read_text())
    assert config["eval"]["source_options"] == ["av2_sensor.future=3", "av2_sensor.stride=2"]
    with (out / "scenarios.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert sorted(r["scenario_id"] for r in rows) == ids and not any(r["error"] for r in rows)


@pytest.mark.parametrize(
    ("option", "message"), [("av2_sensor.futur=3", "takes no option futur"), ("nope.x=1", "unknown format 'nope'")]
)
def test_eval_checks_the_options_before_any_work(sensor_log, tmp_path, option, message):
    out = tmp_path / "eval"
    result = _run("eval", "--data", str(sensor_log[0]), "--planner", "log_replay", "--out", str(out), "-s", option)
    assert result.exit_code == 2 and message in result.output
    assert not out.exists()


def test_eval_of_a_converted_dataset_takes_no_reader_options(converted, tmp_path):
    out = tmp_path / "eval"
    result = _run("eval", "--data", str(converted), "--planner", "log_replay", "--out", str(out), *OPTIONS)
    assert result.exit_code == 1 and "is a converted dataset: reader options apply to raw files" in result.output
    assert not out.exists()

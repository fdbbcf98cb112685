"""Each command given another command's output folder says what it got instead of failing obscurely."""

import json

import pytest
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.data.shards import write_shard
from gendrive.features.cache import CacheOptions, build_cache
from gendrive.features.spec import SMALL
from gendrive.testing import AgentSpec, make_scenario, straight_road


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("folders")
    dataset = root / "dataset"
    dataset.mkdir()
    scenes = [make_scenario(straight_road(), [AgentSpec(x=10.0 * i, speed=8.0)], scenario_id=f"s{i}") for i in (1, 2)]
    write_shard(dataset / "shard-00000.arrow", scenes)
    build_cache(dataset, root / "cache", CacheOptions(config=SMALL, config_name="small", stride=1.0, val_fraction=0.0))
    return dataset, root / "cache"


def test_data_info_summarises_a_sample_cache(folders):
    _, cache = folders
    result = CliRunner().invoke(app, ["data", "info", str(cache)])
    assert result.exit_code == 0, result.output
    assert "sample cache (config small" in result.output and "read 2 = sampled 2 + failed 0" in result.output
    as_json = json.loads(CliRunner().invoke(app, ["data", "info", str(cache), "--json"]).output)
    assert as_json["kind"] == "gendrive sample cache" and as_json["samples"]["train"] > 0


def test_train_base_on_a_dataset_instead_of_a_cache_is_a_clear_error(folders, tmp_path):
    dataset, _ = folders
    converted = tmp_path / "converted"
    converted.mkdir()
    (converted / "manifest.json").write_text(json.dumps({"kind": "gendrive converted dataset"}))
    for data, message in ((dataset, "no manifest.json"), (converted, "not a sample cache (its manifest.json says")):
        args = ["train", "base", "--data", str(data), "--out", str(tmp_path / "run"), "--max-steps", "1"]
        result = CliRunner().invoke(app, args)
        assert result.exit_code == 2 and message in result.output


def test_eval_on_a_sample_cache_says_it_found_no_scenarios(folders, tmp_path):
    _, cache = folders
    result = CliRunner().invoke(app, ["eval", "--data", str(cache), "--planner", "idm", "--out", str(tmp_path / "e")])
    assert result.exit_code == 1 and "a sample cache holds training samples, not scenarios" in result.output

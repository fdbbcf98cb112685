"""`gendrive table1`: every row of the paper's Table I on a tiny benchmark with tiny random models, rows without
their inputs listed as not run, each Gen-Drive row paired with the base single, report.html, reuse on a rerun."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.data.shards import write_shard
from gendrive.models.config import EvaluatorConfig, ModelConfig, apply_overrides
from gendrive.models.evaluator import GENERATOR_KEY, SceneEvaluator
from gendrive.models.generator import GenDrive
from gendrive.sim.bench import build_real
from gendrive.sim.metrics import CLS_METRICS
from gendrive.sim.table1 import BASELINES, Table1Config, table1_rows
from gendrive.testing import AgentSpec, make_scenario, straight_road

torch.set_num_threads(1)  # the planners run in this process

TINY = ("d_model=32", "num_heads=2", "encoder_layers=1", "decoder_layers=1", "knn=12")
GENDRIVE_ROWS = [
    "base_single",
    "base_multi_pdm",
    "base_multi_learned",
    "finetuned_single",
    "finetuned_multi",
    "pdm_finetuned_single",
]


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """A tiny base generator, another one standing for the fine-tuned one, and a tiny evaluator for them."""
    root = tmp_path_factory.mktemp("models")
    config = apply_overrides(ModelConfig.small(), TINY)
    for seed, name in ((0, "base"), (1, "finetuned")):
        torch.manual_seed(seed)
        GenDrive(config).save_pretrained(root / name)
    small = dataclasses.replace(EvaluatorConfig.small(), d_model=32, num_heads=2, encoder_layers=1, decoder_layers=1)
    SceneEvaluator(small).save_pretrained(root / "reward", extra_config={GENERATOR_KEY: {"model": config.to_dict()}})
    return root


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    """The real suite of two one-car scenes on a straight road, 3 s of future each."""
    data = tmp_path_factory.mktemp("table1-data")
    road = straight_road(num_lanes=2, length=400.0)
    scenes = [
        make_scenario(road, [AgentSpec(x=60.0, speed=speed)], future_steps=30, scenario_id=f"t1-{i}", tags=("cruise",))
        for i, speed in enumerate((6.0, 9.0))
    ]
    write_shard(data / "shard-00000.arrow", scenes)
    return build_real(data, tmp_path_factory.mktemp("table1-bench") / "real").folder


def test_rows_without_their_inputs_are_listed_with_the_reason(models, bench):
    rows = {r.label: r for r in table1_rows(Table1Config(str(bench), base=str(models / "base")))}
    assert list(rows) == GENDRIVE_ROWS + [b.label for b in BASELINES]
    assert rows["base_single"].missing == "" and rows["base_multi_pdm"].samples == 16
    assert rows["base_multi_learned"].missing == "no --evaluator given"
    assert rows["finetuned_single"].missing == "no --finetuned given"
    assert rows["finetuned_multi"].missing == "no --finetuned given; no --evaluator given"
    assert rows["pdm_finetuned_single"].missing == "no --pdm-finetuned given"
    assert all(not rows[b.label].missing for b in BASELINES)


def test_table1_evaluates_every_row_compares_with_the_base_and_reuses_finished_rows(models, bench, tmp_path):
    out = tmp_path / "table1"
    command = ["table1", "--bench", str(bench), "--out", str(out), "--base", str(models / "base")]
    command += ["--evaluator", str(models / "reward"), "--finetuned", str(models / "finetuned")]
    command += ["--samples", "2", "-j", "1"]
    result = CliRunner().invoke(app, command)
    assert result.exit_code == 0, result.output
    table = json.loads((out / "table1.json").read_text())
    rows = {r["label"]: r for r in table["rows"]}
    assert list(rows) == GENDRIVE_ROWS + [b.label for b in BASELINES]
    assert rows["pdm_finetuned_single"]["status"] == "not run"
    assert rows["pdm_finetuned_single"]["reason"] == "no --pdm-finetuned given"
    ran = [label for label in rows if label != "pdm_finetuned_single"]
    for label in ran:
        r = rows[label]
        assert r["status"] == "ran" and r["scenarios_scored"] == 2, (label, r)
        assert 0.0 <= r["score"] <= 1.0 and set(r["metrics"]) == set(CLS_METRICS)
        assert set(r["ci"]) == {"score", "collision", "progress"}
        assert r["spread"]["score"]["min"] <= r["spread"]["score"]["median"] <= r["spread"]["score"]["max"]
        assert (out / label / "scenarios.csv").is_file()
    assert rows["log_replay"]["score"] > 0.9  # the expert on an empty straight road
    compared = [label for label in rows if "vs_base_single" in rows[label]]
    assert compared == ["base_multi_pdm", "base_multi_learned", "finetuned_single", "finetuned_multi"]
    vs = rows["finetuned_single"]["vs_base_single"]
    assert vs["paired"] == 2 and vs["overall"]["score"]["mean_a"] == pytest.approx(rows["base_single"]["score"])
    evaluated = json.loads((out / "finetuned_multi" / "config.json").read_text())["eval"]
    assert evaluated["samples"] == 2 and "select=learned" in evaluated["options"]
    assert f"evaluator={models / 'reward'}" in evaluated["options"]
    assert rows["base_single"]["paper"] == {"score": 0.826, "collision": 0.916, "progress": 0.8435}
    checks = {o["claim"]: o["holds"] for o in table["orderings"]}
    assert checks["finetuned_single > pdm_finetuned_single"] is None
    assert isinstance(checks["finetuned_multi > finetuned_single"], bool)
    page = (out / "report.html").read_text()
    for r in table["rows"]:
        assert r["name"] in page
    assert "not run (no --pdm-finetuned given)" in page and "The paper&#x27;s orderings" in page
    assert "Against the base policy" in page and "no_ego_at_fault_collisions" in page
    again = CliRunner().invoke(app, command)
    assert again.exit_code == 0, again.output
    assert again.output.count(": reused") == len(ran)
    assert json.loads((out / "table1.json").read_text())["rows"][0]["score"] == rows["base_single"]["score"]

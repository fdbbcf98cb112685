import json

import pytest
import torch

from gendrive.data.shards import write_shard
from gendrive.features import SMALL
from gendrive.features.cache import CacheOptions, build_cache
from gendrive.features.dataset import CachedSamples
from gendrive.models.config import ModelConfig, apply_overrides
from gendrive.models.generator import GenDrive
from gendrive.sim.checkpoint_eval import ClosedLoopValidator, check_disjoint
from gendrive.testing import AgentSpec, make_scenario, straight_road

torch.set_num_threads(1)  # the planner runs in this process: no OpenMP threads spinning against the others

TINY = ("d_model=32", "num_heads=2", "encoder_layers=1", "decoder_layers=1", "knn=12")


def dataset(root, ids):
    """A dataset of one-agent scenes on a straight road, 3 s of future each (three 1 Hz plans)."""
    road = straight_road(num_lanes=2, length=400.0)
    ego = [AgentSpec(x=60.0, y=0.0, speed=8.0)]
    scenes = [make_scenario(road, ego, future_steps=30, scenario_id=i) for i in ids]
    root.mkdir()
    write_shard(root / "shard-00000.arrow", scenes)
    return root


def test_a_checkpoint_is_scored_closed_loop_with_the_gendrive_planner(tmp_path):
    torch.manual_seed(0)
    GenDrive(apply_overrides(ModelConfig.small(), TINY)).save_pretrained(tmp_path / "ckpt")
    suite = dataset(tmp_path / "suite", ["val-a", "val-b"])
    validator = ClosedLoopValidator(str(suite), limit=1)
    metrics = validator(tmp_path / "ckpt", tmp_path / "eval")
    assert set(metrics) == {"score", "collision", "progress", "scenarios_scored"}
    assert metrics["scenarios_scored"] == 1 and 0.0 <= metrics["score"] <= 1.0
    config = json.loads((tmp_path / "eval" / "config.json").read_text())["eval"]
    assert config["planner"] == "gendrive" and config["checkpoint"] == str(tmp_path / "ckpt")
    assert validator.scenario_ids() == {"val-a"}


def test_contexts_from_the_validation_suite_are_refused(tmp_path):
    data = dataset(tmp_path / "data", ["a", "b", "c"])
    options = CacheOptions(config=SMALL, config_name="small", stride=2.0, val_fraction=0.0)
    build_cache(data, tmp_path / "cache", options)
    samples = CachedSamples(tmp_path / "cache")
    check_disjoint(samples, ClosedLoopValidator(str(dataset(tmp_path / "other", ["x"]))))
    with pytest.raises(ValueError, match=r"3 scenario\(s\) .* also fine-tuning contexts \(a, b, c\)"):
        check_disjoint(samples, ClosedLoopValidator(str(data)))


def test_ddpo_sweep_evaluates_the_checkpoints_at_the_given_steps_and_reuses_them(tmp_path):
    """Table III on a tiny run: steps 0 (the base model), 1 and 2 closed loop on a one-scenario suite."""
    from typer.testing import CliRunner

    from gendrive.cli.main import app
    from gendrive.features.spec import FutureFeature
    from gendrive.train.ddpo import train_ddpo
    from gendrive.train.ddpo_args import DDPOArgs

    contexts = dataset(tmp_path / "contexts", ["ctx-a", "ctx-b"])
    build_cache(contexts, tmp_path / "cache", CacheOptions(config=SMALL, config_name="small", stride=1.0))
    torch.manual_seed(0)
    GenDrive(apply_overrides(ModelConfig.small(), TINY)).save_pretrained(tmp_path / "base")
    run = tmp_path / "ddpo"
    args = DDPOArgs(
        data=str(tmp_path / "cache"),
        base=str(tmp_path / "base"),
        out=str(run),
        steps=2,
        scenes_per_step=4,
        samples_per_context=2,
        inner_iterations=1,
        lr=1e-3,
        ckpt_every=1,
        keep_checkpoints=0,
        progress=False,
    )
    train_ddpo(args, lambda batch, scenes: scenes.ego_plan[..., -1, FutureFeature.Y])
    suite = dataset(tmp_path / "suite", ["val-a", "val-b"])
    command = ["train", "ddpo-sweep", str(run), "--steps", "2,0,1", "--data", str(suite), "--samples", "1"]
    command += ["--limit", "1", "--out", str(tmp_path / "sweep")]
    result = CliRunner().invoke(app, command)
    assert result.exit_code == 0, result.output
    table = json.loads((tmp_path / "sweep" / "table3.json").read_text())
    assert [r["step"] for r in table["rows"]] == [0, 1, 2]
    assert table["rows"][0]["checkpoint"] == str(tmp_path / "base")
    assert table["rows"][2]["checkpoint"].endswith("step-00000002")
    assert all(r["scenarios_scored"] == 1 and 0.0 <= r["score"] <= 1.0 and not r["reused"] for r in table["rows"])
    assert table["best_step"] == max(table["rows"], key=lambda r: r["score"])["step"]
    assert table["validator"]["select"] == "pdm" and table["validator"]["samples"] == 1
    evaluated = json.loads((tmp_path / "sweep" / "step-00000001" / "config.json").read_text())["eval"]
    assert evaluated["checkpoint"].endswith("step-00000001") and evaluated["planner"] == "gendrive"
    again = CliRunner().invoke(app, command)
    assert again.exit_code == 0 and again.output.count("reused") == 3
    missing = CliRunner().invoke(app, [*command[:4], "1,5", *command[5:]])
    assert missing.exit_code == 2 and "no checkpoint of step 5" in missing.output
    assert "step-00000001, step-00000002" in missing.output and "--keep-checkpoints 0" in missing.output


def test_a_finished_evaluation_is_reused_only_with_the_same_settings(tmp_path):
    from dataclasses import replace

    from gendrive.sim.evaluate import EvalConfig
    from gendrive.sim.resume import evaluate_once, finished_summary

    suite = dataset(tmp_path / "suite", ["val-a"])
    config = EvalConfig(data=str(suite), planner="constant_velocity", tracker="lqr")
    assert finished_summary(config, tmp_path / "eval") is None
    first, reused = evaluate_once(config, tmp_path / "eval")
    assert not reused and first["scenarios_scored"] == 1
    again, reused = evaluate_once(replace(config, workers=2), tmp_path / "eval")  # how the work is spread
    assert reused and again == json.loads((tmp_path / "eval" / "summary.json").read_text())
    assert again["score"] == first["score"]
    assert finished_summary(replace(config, tracker="ilqr"), tmp_path / "eval") is None
    assert finished_summary(replace(config, horizon_s=4.0), tmp_path / "eval") is None
    summary = json.loads((tmp_path / "eval" / "summary.json").read_text())
    del summary["config"]["eval"]["horizon_s"]  # written before the setting existed: the default, the whole scene
    (tmp_path / "eval" / "summary.json").write_text(json.dumps(summary))
    assert finished_summary(config, tmp_path / "eval") is not None
    assert finished_summary(replace(config, horizon_s=4.0), tmp_path / "eval") is None
    (tmp_path / "eval" / "summary.json").write_text("{")  # a damaged summary is not a finished evaluation
    assert finished_summary(config, tmp_path / "eval") is None

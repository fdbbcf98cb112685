import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from gendrive.features.dataset import CachedSamples
from gendrive.models.generator import GenDrive
from gendrive.train.base import learning_rate, train, validation_sampler
from gendrive.train.checkpoint import ONLINE_WEIGHTS, list_checkpoints


def test_training_writes_checkpoints_logs_and_validation_metrics(tiny_args):
    args = tiny_args(max_steps=4, ckpt_every=2, val_every=2)
    metrics = train(args)
    run = args.out
    ckpts = list_checkpoints(run)
    assert [c.name for c in ckpts] == ["step-00000002", "step-00000004"]
    config = json.loads((ckpts[-1] / "config.json").read_text())
    assert config["model"]["d_model"] == 32 and config["train"]["max_steps"] == 4
    assert config["model"]["features"] == json.loads((ckpts[-1] / "config.json").read_text())["model"]["features"]
    model = GenDrive.from_pretrained(ckpts[-1])
    assert model.config.features == CachedSamples(args.data, "train").config  # sample sizes from the cache
    logged = [json.loads(line) for line in Path(run, "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in logged if "losses/denoise_smooth_l1" in r] == [1, 2, 3, 4]
    assert any("val/min_ade" in r for r in logged)
    for key in ("loss", "ade", "fde", "ego_ade", "ego_fde", "min_ade", "ego_min_ade", "collision", "offroad"):
        assert key in metrics and metrics[key] >= 0
    assert json.loads(Path(run, "val.json").read_text())["step"] == 4
    assert any(p.name.startswith("events.out.tfevents") for p in (ckpts[-1].parents[1] / "tb").iterdir())


def test_resuming_after_an_interruption_reproduces_an_uninterrupted_run(tiny_args, tmp_path):
    straight = tiny_args(out=str(tmp_path / "straight"), max_steps=6, ckpt_every=0, val_every=0)
    train(straight)
    interrupted = tiny_args(out=str(tmp_path / "resumed"), max_steps=3, ckpt_every=0, val_every=0)
    train(interrupted)  # stops at step 3 with a checkpoint, as an interrupted run would have
    train(tiny_args(out=str(tmp_path / "resumed"), max_steps=6, ckpt_every=0, val_every=0))
    a = load_file(list_checkpoints(straight.out)[-1] / "model.safetensors")
    b = load_file(list_checkpoints(interrupted.out)[-1] / "model.safetensors")
    assert list_checkpoints(interrupted.out)[-1].name == "step-00000006"
    for name in a:
        torch.testing.assert_close(a[name], b[name], rtol=1e-5, atol=1e-6, msg=name)
    losses = [json.loads(x) for x in (tmp_path / "resumed" / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in losses if "losses/denoise_smooth_l1" in r] == [1, 2, 3, 4, 5, 6]


def test_a_warm_start_begins_from_the_init_weights_and_config_with_a_fresh_schedule(tiny_args, tmp_path):
    first = tiny_args(out=str(tmp_path / "first"), max_steps=3, ckpt_every=0, val_every=0, ema=0.9)
    train(first)
    init = list_checkpoints(first.out)[-1]
    # lr 0: the weights cannot move, so the new run's are what it started from; --config is not used with --init
    warm = tiny_args(
        out=str(tmp_path / "warm"), init=first.out, config="paper", overrides=(), max_steps=1, lr=0.0, val_every=0
    )
    train(warm)
    started, saved = load_file(init / "model.safetensors"), list_checkpoints(warm.out)[-1]
    assert saved.name == "step-00000001"  # the schedule starts again at step 0
    for name, value in load_file(saved / "model.safetensors").items():
        torch.testing.assert_close(value, started[name], rtol=0, atol=0, msg=name)  # the average, not online
    config = json.loads((saved / "config.json").read_text())
    assert config["model"]["d_model"] == 32 and config["train"]["init"] == first.out
    head = "denoiser.head.proj.weight"
    assert not torch.equal(load_file(init / ONLINE_WEIGHTS)[head], started[head])  # the average was loaded

    # a run with checkpoints of its own resumes from them, not from --init
    train(dataclasses.replace(warm, max_steps=2, lr=1e-3))
    assert list_checkpoints(warm.out)[-1].name == "step-00000002"

    other = tmp_path / "other"
    shutil.copytree(init, other)
    saved_config = json.loads((other / "config.json").read_text())
    saved_config["model"]["features"]["num_agents"] += 1
    (other / "config.json").write_text(json.dumps(saved_config))
    with pytest.raises(ValueError, match="other samples than the cache"):
        train(tiny_args(out=str(tmp_path / "bad"), init=str(other), max_steps=1))


def test_a_warm_start_with_more_layers_grows_the_init_model(tiny_args, tmp_path):
    first = tiny_args(out=str(tmp_path / "first"), max_steps=2, ckpt_every=0, val_every=0)
    train(first)
    init = load_file(list_checkpoints(first.out)[-1] / "model.safetensors")
    depth = json.loads((list_checkpoints(first.out)[-1] / "config.json").read_text())["model"]["decoder_layers"]
    deeper = ("encoder_layers=3", f"decoder_layers={depth + 1}")
    warm = tiny_args(out=str(tmp_path / "warm"), init=first.out, overrides=deeper, max_steps=1, lr=0.0, val_every=0)
    train(warm)
    saved = list_checkpoints(warm.out)[-1]
    grown = load_file(saved / "model.safetensors")
    assert json.loads((saved / "config.json").read_text())["model"]["decoder_layers"] == depth + 1
    for name, value in init.items():
        torch.testing.assert_close(grown[name], value, rtol=0, atol=0, msg=name)
    assert torch.count_nonzero(grown[f"denoiser.blocks.{depth}.mlp.proj.weight"]) == 0
    wider = (*deeper, "d_model=64")
    with pytest.raises(ValueError, match=r"cannot grow the model: .*d_model: 32 != 64"):
        train(tiny_args(out=str(tmp_path / "wide"), init=first.out, overrides=wider, max_steps=1))
    # a change that keeps the weights' shapes applies on a warm start as before
    train(tiny_args(out=str(tmp_path / "dropout"), init=first.out, overrides=("dropout=0.2",), max_steps=1, lr=0.0))
    loaded = load_file(list_checkpoints(tmp_path / "dropout")[-1] / "model.safetensors")
    assert all(torch.equal(loaded[name], value) for name, value in init.items())


def test_validation_draws_the_same_samples_from_all_over_the_split_every_time():
    first = [list(b) for b in validation_sampler(10_000, 16, 3)]
    assert first == [list(b) for b in validation_sampler(10_000, 16, 3)]  # the same batches at every validation
    scored = np.concatenate(first[:8])  # the 8 batches a validation scores
    assert scored.min() < 1000 and scored.max() > 9000  # from all over the split, not its first 128 samples
    assert sorted(np.concatenate(first).tolist()) == list(range(10_000))  # every sample once


def test_learning_rate_decays_by_0_95_every_1000_steps(tiny_args):
    args = tiny_args()
    assert learning_rate(args, 0) == 2e-4 and learning_rate(args, 999) == 2e-4
    assert abs(learning_rate(args, 2500) - 2e-4 * 0.95**2) < 1e-12


def test_cli_trains_with_model_overrides_and_reports_bad_input(small_cache, tmp_path, tiny_overrides):
    from typer.testing import CliRunner

    from gendrive.cli.main import app

    args = ["train", "base", "--data", str(small_cache), "--out", str(tmp_path / "cli"), "--max-steps", "2"]
    args += ["--batch-size", "2", "--val-batches", "1", "--val-samples", "1", "--no-progress"]
    args += ["--lr", "1e-3", "--lr-decay", "0.5", "--lr-decay-every", "1", "--log-every", "1", "--ema", "0.9"]
    for item in tiny_overrides:
        args += ["--set", item]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "min_ade=" in result.output
    assert GenDrive.from_pretrained(list_checkpoints(tmp_path / "cli")[-1]).config.d_model == 32
    saved = json.loads((tmp_path / "cli" / "config.json").read_text())["train"]
    assert (saved["lr_decay"], saved["lr_decay_every"], saved["ema"]) == (0.5, 1, 0.9)
    assert (list_checkpoints(tmp_path / "cli")[-1] / ONLINE_WEIGHTS).is_file()
    logged = [json.loads(line) for line in (tmp_path / "cli" / "metrics.jsonl").read_text().splitlines()]
    assert [r["charts/lr"] for r in logged if "charts/lr" in r] == pytest.approx([1e-3, 5e-4])
    bad = CliRunner().invoke(app, [*args[:6], "--out", str(tmp_path / "bad"), "--set", "d_model=big"])
    assert bad.exit_code == 2 and "cannot parse" in bad.output
    empty = tmp_path / "empty"
    empty.mkdir()
    missing = CliRunner().invoke(app, ["train", "base", "--data", str(empty), "--out", str(tmp_path / "x")])
    assert missing.exit_code == 2 and "manifest.json" in missing.output

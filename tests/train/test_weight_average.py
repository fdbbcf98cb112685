import json

import pytest
import torch
from safetensors.torch import load_file

from gendrive.models.generator import GenDrive
from gendrive.train.base import train
from gendrive.train.checkpoint import ONLINE_WEIGHTS, list_checkpoints
from gendrive.train.weight_average import average_decay, new_average, update_average


def test_the_average_follows_the_weights_with_the_decay_and_its_warm_up():
    assert average_decay(0.999, 0) == pytest.approx(0.1)
    assert average_decay(0.999, 90) == pytest.approx(0.91)
    assert average_decay(0.999, 10**6) == 0.999
    model = torch.nn.Linear(3, 2)
    average = new_average(model)
    assert not any(p.requires_grad for p in average.parameters())
    before = average.weight.clone()
    with torch.no_grad():
        model.weight.add_(1.0)
    update_average(average, model, 0.75)
    torch.testing.assert_close(average.weight, before + 0.25)  # 0.75 old + 0.25 new
    torch.testing.assert_close(average.bias, model.bias)


def test_an_averaged_run_checkpoints_the_average_and_resumes_like_an_uninterrupted_one(tiny_args, tmp_path):
    straight = tiny_args(out=str(tmp_path / "straight"), max_steps=6, ckpt_every=0, val_every=0, ema=0.9)
    train(straight)
    last = list_checkpoints(straight.out)[-1]
    average, online = load_file(last / "model.safetensors"), load_file(last / ONLINE_WEIGHTS)
    assert any(not torch.equal(average[k], online[k]) for k in average)  # the average is not the weights
    assert json.loads((last / "config.json").read_text())["train"]["ema"] == 0.9
    GenDrive.from_pretrained(last)  # the average is the checkpoint's model

    train(tiny_args(out=str(tmp_path / "resumed"), max_steps=3, ckpt_every=0, val_every=0, ema=0.9))
    train(tiny_args(out=str(tmp_path / "resumed"), max_steps=6, ckpt_every=0, val_every=0, ema=0.9))
    resumed = list_checkpoints(tmp_path / "resumed")[-1]
    for name in ("model.safetensors", ONLINE_WEIGHTS):
        a, b = load_file(last / name), load_file(resumed / name)
        for key in a:
            torch.testing.assert_close(a[key], b[key], rtol=1e-5, atol=1e-6, msg=f"{name}: {key}")


def test_an_average_started_on_a_run_without_one_starts_from_its_weights(tiny_args, tmp_path):
    out = str(tmp_path / "run")
    train(tiny_args(out=out, max_steps=3, ckpt_every=0, val_every=0))
    plain = load_file(list_checkpoints(out)[-1] / "model.safetensors")
    train(tiny_args(out=out, max_steps=4, ckpt_every=0, val_every=0, ema=0.999))
    last = list_checkpoints(out)[-1]
    average, online = load_file(last / "model.safetensors"), load_file(last / ONLINE_WEIGHTS)
    decay = average_decay(0.999, 3)  # one update, from step 3's weights towards step 4's
    for key in plain:
        torch.testing.assert_close(average[key], decay * plain[key] + (1 - decay) * online[key], msg=key)

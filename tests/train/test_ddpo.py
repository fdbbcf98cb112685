import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from gendrive.features.dataset import CachedSamples
from gendrive.features.spec import FutureFeature
from gendrive.models.config import ModelConfig, apply_overrides
from gendrive.models.denoiser import Denoiser
from gendrive.models.generator import GenDrive
from gendrive.sim.rewards import RewardContext, reward_from_name
from gendrive.testing import random_batch
from gendrive.train import ddpo
from gendrive.train.base import ProcessInfo
from gendrive.train.checkpoint import latest_checkpoint, list_checkpoints
from gendrive.train.ddpo import (
    chunk_loss,
    encode_contexts,
    normalize_rewards,
    policy_update,
    rollout,
    train_ddpo,
)
from gendrive.train.ddpo_args import DDPOArgs
from gendrive.train.scene_metrics import displacement_errors

SRC = Path(__file__).resolve().parents[2] / "src"
ALONE = ProcessInfo(world=1, rank=0, local_rank=0, device=torch.device("cpu"))


@pytest.fixture
def tiny_config(tiny_overrides) -> ModelConfig:
    return apply_overrides(ModelConfig.small(), tiny_overrides)


@pytest.fixture
def base_checkpoint(small_cache, tiny_config, tmp_path) -> Path:
    """A tiny generator (random weights) with the cache's sample sizes, saved like a checkpoint."""
    torch.manual_seed(0)
    model = GenDrive(dataclasses.replace(tiny_config, features=CachedSamples(small_cache).config))
    model.save_pretrained(tmp_path / "base")
    return tmp_path / "base"


@pytest.fixture
def toy_generator(monkeypatch):
    """A toy generator: the denoiser's prediction is the noisy actions plus the network's output. A freshly
    initialised GenDrive ignores its noisy input (its samples hardly differ), while this one samples diverse
    futures from the start, a random walk around the network's offset, for the policy gradient to act on."""
    forward = Denoiser.forward
    monkeypatch.setattr(Denoiser, "forward", lambda self, ctx, actions, k: actions + forward(self, ctx, actions, k))


@pytest.fixture
def ddpo_args(small_cache, base_checkpoint, tmp_path):
    """A factory of `DDPOArgs` for 4 contexts x 2 scenes per step, 2 inner iterations."""
    base = DDPOArgs(
        data=str(small_cache),
        base=str(base_checkpoint),
        out=str(tmp_path / "ddpo"),
        reward="test",
        steps=2,
        scenes_per_step=8,
        samples_per_context=2,
        inner_iterations=2,
        ckpt_every=0,
        progress=False,
    )
    return lambda **kwargs: dataclasses.replace(base, **kwargs)


def ego_final_y(batch, scenes):
    """A reward for ending the 5 s plan to the ego's left."""
    return scenes.ego_plan[..., -1, FutureFeature.Y]


def mean_final_y(checkpoint, small_cache, seed=123):
    """The ego's mean final lateral offset over 8 scenes of each of the first 8 training samples."""
    model = GenDrive.from_pretrained(checkpoint).eval()
    batch = CachedSamples(small_cache)[list(range(8))]
    scenes = model.generate(batch, num_samples=8, generator=torch.Generator().manual_seed(seed))
    return float(scenes.ego_plan[..., -1, FutureFeature.Y].mean())


def generated_ade(checkpoint, small_cache, seed=123):
    """The ADE of all generated agents to the logged futures (8 samples x 4 scenes)."""
    model = GenDrive.from_pretrained(checkpoint).eval()
    batch = CachedSamples(small_cache)[list(range(8))]
    scenes = model.generate(batch, num_samples=4, generator=torch.Generator().manual_seed(seed))
    targets = model.targets(batch)
    values, weights = displacement_errors(scenes.states, targets.future, targets.mask)["ade"]
    return float((values * weights).sum() / weights.sum())


def test_the_first_inner_update_sees_ratios_of_exactly_one_and_later_ones_a_sane_clip_fraction(tiny_config):
    torch.manual_seed(0)
    model = GenDrive(tiny_config).eval()
    for name, parameter in model.named_parameters():
        parameter.requires_grad_(name.startswith("denoiser."))
    batch = random_batch(tiny_config.features, batch_size=2, seed=0)
    roll = rollout(model, batch, 4, torch.Generator().manual_seed(0))
    assert roll.chain.shape == (11, 2, 4, 16, 10, 2) and roll.log_probs.shape == (10, 2, 4)
    assert torch.equal(roll.log_probs[-1], torch.zeros(2, 4))  # k = 1 is deterministic
    advantages = normalize_rewards(roll.scenes.ego_plan[..., -1, FutureFeature.Y])
    args = DDPOArgs(scenes_per_step=8, samples_per_context=4)  # the paper's lr 1e-5 and ε = 0.01
    optimizer = torch.optim.AdamW(model.denoiser.parameters(), lr=args.lr)
    chunks = encode_contexts(model, batch, 0)
    stats = [policy_update(model, optimizer, chunks, roll, advantages, args, ALONE) for _ in range(5)]
    assert stats[0]["ratio_max_deviation"] == 0.0 and stats[0]["approx_kl"] == 0.0
    assert stats[0]["clip_fraction"] == 0.0
    assert 0 < stats[1]["ratio_max_deviation"] < stats[4]["ratio_max_deviation"]
    assert all(s["clip_fraction"] < 0.5 for s in stats)


def test_gradients_reach_the_denoiser_only(tiny_config):
    torch.manual_seed(0)
    model = GenDrive(tiny_config).eval()
    for name, parameter in model.named_parameters():
        parameter.requires_grad_(name.startswith("denoiser."))
    batch = random_batch(tiny_config.features, batch_size=2, seed=1)
    roll = rollout(model, batch, 2, torch.Generator().manual_seed(0))
    args = DDPOArgs(scenes_per_step=4, samples_per_context=2)
    optimizer = torch.optim.AdamW(model.denoiser.parameters(), lr=args.lr)
    advantages = normalize_rewards(torch.randn(2, 2, generator=torch.Generator().manual_seed(0)))
    policy_update(model, optimizer, encode_contexts(model, batch, 0), roll, advantages, args, ALONE)
    assert all(p.grad is None for p in model.encoder.parameters())
    assert all(p.grad is not None for p in model.denoiser.parameters())
    assert sum(float(p.grad.abs().sum()) for p in model.denoiser.parameters()) > 0


def test_fine_tuning_keeps_the_encoder_bit_identical_and_logs_every_step(ddpo_args, base_checkpoint):
    args = ddpo_args()
    logged = train_ddpo(args, ego_final_y)
    final = latest_checkpoint(args.out)
    assert final.name == "step-00000002"
    before, after = load_file(base_checkpoint / "model.safetensors"), load_file(final / "model.safetensors")
    encoder = [name for name in before if name.startswith("encoder.")]
    assert encoder and all(torch.equal(before[name], after[name]) for name in encoder)
    assert any(not torch.equal(before[n], after[n]) for n in before if n.startswith("denoiser."))
    optimizer = json.loads((final / "optimizer.json").read_text())
    assert len(optimizer["param_groups"][0]["params"]) == len(GenDrive.from_pretrained(final).denoiser.state_dict())
    config = json.loads((final / "config.json").read_text())
    assert config["ddpo"]["clip_range"] == 0.01 and config["model"]["d_model"] == 32
    rows = [json.loads(line) for line in Path(args.out, "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [1, 2]
    for key in (
        "reward/mean",
        "reward/std",
        "reward/min",
        "reward/max",
        "advantage/std",
        "ddpo/approx_kl",
        "ddpo/clip_fraction",
        "ddpo/policy_loss",
        "ddpo/regularizer_loss",
        "scenes/collision",
        "scenes/offroad",
        "scenes/ego_offroad",
    ):
        assert key in rows[0], key
    assert rows[0]["ddpo/first_ratio_max_deviation"] == 0.0
    assert abs(rows[0]["advantage/mean"]) < 1e-5 and abs(rows[0]["advantage/std"] - 1) < 1e-3
    assert logged == {k: v for k, v in rows[-1].items() if k != "step"}


def test_a_reward_for_ending_left_moves_a_toy_generator_left(toy_generator, ddpo_args, small_cache, base_checkpoint):
    args = ddpo_args(steps=6, inner_iterations=3, lr=3e-3, clip_range=0.2, regularizer_weight=0.0, grad_clip=0)
    train_ddpo(args, ego_final_y)
    before = mean_final_y(base_checkpoint, small_cache)
    after = mean_final_y(latest_checkpoint(args.out), small_cache)
    assert after > before + 5.0, (before, after)  # metres; the samples' spread is about 7 m


def test_the_regulariser_alone_pulls_the_samples_to_the_logged_future(
    toy_generator, ddpo_args, small_cache, base_checkpoint
):
    args = ddpo_args(steps=6, inner_iterations=3, lr=3e-3, grad_clip=0)
    train_ddpo(args, reward_from_name("zero", RewardContext(CachedSamples(small_cache))))  # the control reward
    before = generated_ade(base_checkpoint, small_cache)
    after = generated_ade(latest_checkpoint(args.out), small_cache)
    assert after < 0.8 * before, (before, after)
    logged = [json.loads(line) for line in (Path(args.out) / "metrics.jsonl").read_text().splitlines()]
    assert logged and all(row["advantage/std"] == 0.0 and row["ddpo/policy_loss"] == 0.0 for row in logged)


class KilledError(Exception):
    """Stands for the process being killed (no checkpoint written on the way out)."""


def test_resuming_after_a_kill_reproduces_an_uninterrupted_run(ddpo_args, tmp_path):
    straight = ddpo_args(out=str(tmp_path / "straight"), steps=4)
    train_ddpo(straight, ego_final_y)
    calls = {"n": 0}

    def dies_at_step_4(batch, scenes):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KilledError
        return ego_final_y(batch, scenes)

    resumed = ddpo_args(out=str(tmp_path / "resumed"), steps=4, ckpt_every=2)
    with pytest.raises(KilledError):
        train_ddpo(resumed, dies_at_step_4)
    assert latest_checkpoint(resumed.out).name == "step-00000002"  # step 3 was logged, then lost
    train_ddpo(resumed, ego_final_y)
    a = load_file(latest_checkpoint(straight.out) / "model.safetensors")
    b = load_file(latest_checkpoint(resumed.out) / "model.safetensors")
    assert latest_checkpoint(resumed.out).name == "step-00000004"
    assert all(torch.equal(a[name], b[name]) for name in a)

    def curve(run):
        rows = [json.loads(line) for line in (Path(run) / "metrics.jsonl").read_text().splitlines()]
        return [(r["step"], r["reward/mean"], r["ddpo/approx_kl"]) for r in rows]

    assert curve(resumed.out) == curve(straight.out) and len(curve(straight.out)) == 4


def test_nan_rewards_stop_the_run_and_keep_the_last_good_checkpoint(ddpo_args, tmp_path):
    calls = {"n": 0}

    def nan_at_step_3(batch, scenes):
        calls["n"] += 1
        rewards = ego_final_y(batch, scenes)
        return rewards * float("nan") if calls["n"] == 3 else rewards

    args = ddpo_args(steps=4)
    with pytest.raises(FloatingPointError, match=r"DDPO step 3: 8 of 8 rewards \(test\) are NaN") as info:
        train_ddpo(args, nan_at_step_3)
    assert [c.name for c in list_checkpoints(args.out)] == ["step-00000002"]
    assert "step-00000002" in str(info.value)
    two = ddpo_args(out=str(tmp_path / "two"), steps=2)
    train_ddpo(two, ego_final_y)
    a = load_file(latest_checkpoint(args.out) / "model.safetensors")
    b = load_file(latest_checkpoint(two.out) / "model.safetensors")
    assert all(torch.equal(a[name], b[name]) for name in a)


def test_closed_loop_evaluation_keeps_the_best_checkpoint(ddpo_args):
    scores = {"step-00000000": 0.5, "step-00000001": 0.7, "step-00000002": 0.6, "step-00000003": 0.65}
    seen = []

    def validate(checkpoint, out):
        seen.append(checkpoint.name)
        return {"score": scores[checkpoint.name], "collision": 1.0}

    args = ddpo_args(steps=3, eval_every=1, inner_iterations=1)
    train_ddpo(args, ego_final_y, validate)
    assert seen == ["step-00000000", "step-00000001", "step-00000002", "step-00000003"]
    best = Path(args.out) / "best"
    assert json.loads((best / "best.json").read_text())["checkpoint"] == "step-00000001"
    assert GenDrive.from_pretrained(best).config.d_model == 32
    rows = [json.loads(line) for line in Path(args.out, "metrics.jsonl").read_text().splitlines()]
    assert [r["eval/score"] for r in rows if "eval/score" in r] == [0.5, 0.7, 0.6, 0.65]
    train_ddpo(args, ego_final_y, validate)  # finished: nothing is evaluated twice
    assert len(seen) == 4


def test_per_context_normalisation_centres_each_context():
    rewards = torch.tensor([[1.0, 3.0], [10.0, 30.0]])
    per_context = normalize_rewards(rewards, per_context=True)
    assert torch.allclose(per_context, torch.tensor([[-1.0, 1.0], [-1.0, 1.0]]), atol=1e-6)
    overall = normalize_rewards(rewards)
    assert abs(float(overall.mean())) < 1e-6 and abs(float(overall.std(correction=0)) - 1) < 1e-6
    assert torch.equal(normalize_rewards(torch.ones(2, 2)), torch.zeros(2, 2))


def test_cli_help_and_a_two_step_pdm_run(small_cache, base_checkpoint, tmp_path):
    from typer.testing import CliRunner

    from gendrive.cli.main import app

    help_text = CliRunner().invoke(app, ["train", "ddpo", "--help"])
    assert help_text.exit_code == 0 and "Examples" in help_text.output and "--reward" in help_text.output
    out = tmp_path / "cli"
    args = ["train", "ddpo", "--data", str(small_cache), "--base", str(base_checkpoint), "--out", str(out)]
    args += ["--steps", "2", "--scenes", "4", "--samples-per-context", "2", "--inner", "1", "--no-progress"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "reward/mean=" in result.output
    assert latest_checkpoint(out).name == "step-00000002"
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert all(0.0 <= r["reward/min"] <= r["reward/max"] <= 1.0 for r in rows)
    assert json.loads((out / "config.json").read_text())["ddpo"]["reward"] == "pdm"
    bad = CliRunner().invoke(app, [*args[:8], "--out", str(tmp_path / "bad"), "--reward", "nope"])
    assert bad.exit_code == 2 and "unknown reward 'nope'" in bad.output
    source = CachedSamples(small_cache).manifest["source"]["path"]  # the contexts' own scenarios
    overlap = CliRunner().invoke(app, [*args, "--eval-every", "1", "--eval-data", source])
    assert overlap.exit_code == 2 and "also fine-tuning contexts" in overlap.output


@pytest.mark.slow
def test_two_cpu_processes_fine_tune_with_ddp_and_gloo(small_cache, base_checkpoint, tmp_path):
    out = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", "-m", "gendrive"]
    cmd += ["train", "ddpo", "--data", str(small_cache), "--base", str(base_checkpoint), "--out", str(out)]
    cmd += ["--steps", "2", "--scenes", "4", "--samples-per-context", "2", "--inner", "2", "--no-progress"]
    cmd += ["--device", "cpu"]
    env = {**os.environ, "PYTHONPATH": f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}", "OMP_NUM_THREADS": "1"}
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    final = latest_checkpoint(out)
    assert final.name == "step-00000002"
    assert json.loads((final / "config.json").read_text())["data"]["world_size"] == 2
    before, after = load_file(base_checkpoint / "model.safetensors"), load_file(final / "model.safetensors")
    assert any(not torch.equal(before[n], after[n]) for n in before if n.startswith("denoiser."))
    assert len((out / "metrics.jsonl").read_text().splitlines()) == 2  # rank 0 logs


@pytest.mark.parametrize("value", [float("inf"), float("-inf")])
def test_infinite_rewards_stop_the_run_with_the_last_good_checkpoint(ddpo_args, value):
    calls = {"n": 0}

    def one_infinite_at_step_2(batch, scenes):
        calls["n"] += 1
        rewards = ego_final_y(batch, scenes).clone()
        if calls["n"] == 2:
            rewards[0, 1] = value
        return rewards

    args = ddpo_args(steps=3)
    with pytest.raises(FloatingPointError, match=r"DDPO step 2: 1 of 8 rewards \(test\) are NaN or infinite"):
        train_ddpo(args, one_infinite_at_step_2)
    assert [c.name for c in list_checkpoints(args.out)] == ["step-00000001"]


@pytest.mark.parametrize("value", [float("nan"), float("-inf")])
def test_non_finite_log_probabilities_stop_the_run_with_the_last_good_checkpoint(
    ddpo_args, tmp_path, monkeypatch, value
):
    """A rollout whose ego log-probabilities (of the step's sampling policy) are not finite: the run stops before
    any update of that step, its last checkpoint is the previous step's, equal to a run of that many steps."""
    calls = {"n": 0}

    def broken_at_step_2(model, batch, num_samples, generator):
        roll = rollout(model, batch, num_samples, generator)
        calls["n"] += 1
        if calls["n"] == 2:
            roll.log_probs[3, 0, 0] = value
        return roll

    monkeypatch.setattr(ddpo, "rollout", broken_at_step_2)
    args = ddpo_args(steps=3)
    with pytest.raises(FloatingPointError, match="DDPO step 2: the rollout's log-probabilities are not finite") as info:
        train_ddpo(args, ego_final_y)
    assert [c.name for c in list_checkpoints(args.out)] == ["step-00000001"]
    assert "step-00000001" in str(info.value)
    monkeypatch.undo()
    one = ddpo_args(out=str(tmp_path / "one"), steps=1)
    train_ddpo(one, ego_final_y)
    a = load_file(latest_checkpoint(args.out) / "model.safetensors")
    b = load_file(latest_checkpoint(one.out) / "model.safetensors")
    assert all(torch.equal(a[name], b[name]) for name in a)


@pytest.mark.parametrize("ckpt_every", [1, 0])
def test_a_non_finite_loss_stops_before_the_update_naming_what_is_kept(ddpo_args, monkeypatch, ckpt_every):
    """The loss turns NaN at step 2's second inner iteration (after one update of that step): nothing of step 2 is
    saved; the message names the last checkpoint, or the base model when none was written."""
    calls = {"n": 0}

    def nan_at_the_fourth_call(*args):
        loss, pieces = chunk_loss(*args)
        calls["n"] += 1
        return (loss * float("nan"), pieces) if calls["n"] == 4 else (loss, pieces)

    monkeypatch.setattr(ddpo, "chunk_loss", nan_at_the_fourth_call)
    args = ddpo_args(steps=3, ckpt_every=ckpt_every)  # 2 inner iterations a step
    with pytest.raises(
        FloatingPointError, match="DDPO step 2: the fine-tuning loss is nan at inner iteration 2"
    ) as info:
        train_ddpo(args, ego_final_y)
    kept = [c.name for c in list_checkpoints(args.out)]
    assert kept == (["step-00000001"] if ckpt_every else [])
    expected = "the last good checkpoint is" if ckpt_every else f"no checkpoint yet: the base model {args.base}"
    assert expected in str(info.value)


def test_a_cache_of_other_sample_sizes_than_the_base_model_is_refused_naming_the_fields(
    ddpo_args, small_cache, tiny_config, tmp_path
):
    other = dataclasses.replace(
        CachedSamples(small_cache).config, num_agents=CachedSamples(small_cache).config.num_agents + 1
    )
    GenDrive(dataclasses.replace(tiny_config, features=other)).save_pretrained(tmp_path / "other")
    with pytest.raises(ValueError, match="other samples than the cache") as raised:
        train_ddpo(ddpo_args(base=str(tmp_path / "other")), ego_final_y)
    assert "num_agents" in str(raised.value) and not (tmp_path / "ddpo" / "checkpoints").exists()

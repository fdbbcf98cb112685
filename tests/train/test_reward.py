"""Reward-model training (§III-D, Eq. (4)) on synthetic pairs judged by a rule the evaluator can learn: "the scene
whose ego goes farther without leaving y in [-2, 2] m wins" (both leaving: a tie)."""

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.data import ReadError
from gendrive.features import SMALL
from gendrive.models.config import ModelConfig
from gendrive.models.dynamics import Unicycle, state_from_history
from gendrive.models.evaluator import SceneEvaluator, check_generator
from gendrive.models.generator import GenDrive
from gendrive.testing import random_sample
from gendrive.train.checkpoint import list_checkpoints
from gendrive.train.reward import (
    FILTER_JUDGE,
    PDM_JUDGE,
    PairDataset,
    Preference,
    bradley_terry_loss,
    pair_agreement,
    preference_target,
    train,
)
from gendrive.train.reward_args import RewardArgs

from .test_ddp import free_port

#: sample sizes small enough for a few hundred CPU training steps in a test
FEATURES = dataclasses.replace(SMALL, num_agents=16, num_map_polylines=32, num_predicted=8)
#: a tiny evaluator (`--set` strings)
TINY = ("d_model=32", "num_heads=2", "encoder_layers=1", "decoder_layers=1", "knn=12")


def lane_value(scenes: np.ndarray) -> np.ndarray:
    """(C, S, N_a, T_f, 4) -> (C, S): the ego's progress along x at T_f, -inf where it leaves |y| <= 2 m."""
    ego = scenes[:, :, 0]
    return np.where(np.abs(ego[..., 1]).max(-1) <= 2.0, ego[:, :, -1, 0], -np.inf)


def synthetic_pairs(num_contexts: int = 40, num_samples: int = 8, pairs_per_context: int = 12, seed: int = 0):
    """`random_sample` contexts; S scenes each, rolled out by the unicycle from random actions (the ego keeps its
    lane or turns out of it, 40 %); pairs judged by `lane_value` (judge `lane`); a `pdm` score that sees progress
    only, so it misses the lane rule."""
    rng = np.random.default_rng(seed)
    samples = [random_sample(FEATURES, seed=seed * 1000 + i) for i in range(num_contexts)]
    contexts = {k: np.stack([s[k] for s in samples]) for k in samples[0]}
    na, T = FEATURES.num_predicted, FEATURES.future_steps
    shape = (num_contexts, num_samples, na, T)
    actions = np.stack([rng.normal(0, 0.5, shape), rng.normal(0, 0.02, shape)], -1)
    turn = rng.random((num_contexts, num_samples, 1)) < 0.4
    actions[:, :, 0, :, 0] = rng.uniform(-2, 2, turn.shape)
    actions[:, :, 0, :, 1] = np.where(
        turn,
        rng.choice([-1, 1], turn.shape) * rng.uniform(0.08, 0.15, turn.shape),
        rng.uniform(-5e-3, 5e-3, turn.shape),
    )
    current = state_from_history(torch.from_numpy(contexts["agents"][:, :na]).float())
    scenes = Unicycle(0.5, 0.1).rollout(current[:, None], torch.from_numpy(actions).float()).numpy()
    scenes *= contexts["agents_valid"][:, None, :na, -1, None, None]
    a = rng.integers(0, num_samples, (num_contexts, pairs_per_context))
    b = (a + rng.integers(1, num_samples, a.shape)) % num_samples
    context = np.repeat(np.arange(num_contexts), pairs_per_context)
    a, b = a.ravel(), b.ravel()
    value = lane_value(scenes)
    va, vb = value[context, a], value[context, b]
    preferred = np.where(va > vb, Preference.A, np.where(vb > va, Preference.B, Preference.TIE)).astype(np.int8)
    return PairDataset(
        features=FEATURES,
        context_keys=np.array([f"scene-{i}@0" for i in range(num_contexts)]),
        contexts=contexts,
        scenes=scenes.astype(np.float32),
        context=context,
        sample_a=a,
        sample_b=b,
        judge=np.full(len(context), "lane"),
        preferred=preferred,
        pdm_score_a=(scenes[context, a, 0, -1, 0] / 50).astype(np.float32),
        pdm_score_b=(scenes[context, b, 0, -1, 0] / 50).astype(np.float32),
    )


@pytest.fixture(scope="module")
def pairs_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("pairs") / "pairs.npz"
    synthetic_pairs().save(path)
    return path


@pytest.fixture(scope="module")
def generator(tmp_path_factory):
    """A tiny random generator checkpoint on `FEATURES` samples (only its config matters here)."""
    config = dataclasses.replace(
        ModelConfig.small(), features=FEATURES, d_model=32, num_heads=2, encoder_layers=1, decoder_layers=1, knn=12
    )
    path = tmp_path_factory.mktemp("generator") / "checkpoints" / "step-00000001"
    GenDrive(config).save_pretrained(path)
    return path


def reward_args(pairs_file, generator, out, **kwargs) -> RewardArgs:
    base = RewardArgs(
        pairs=str(pairs_file),
        judge="lane",
        generator=str(generator),
        out=str(out),
        overrides=TINY,
        batch_size=16,
        lr=2e-3,
        reconstruction_weight=0.01,
        val_fraction=0.25,
        log_every=5,
        progress=False,
    )
    return dataclasses.replace(base, **kwargs)


def test_the_bradley_terry_loss_is_eq_4_and_a_tie_pulls_the_scores_together():
    a, b = torch.tensor([2.0, -1.0, 0.3]), torch.tensor([0.5, 1.0, 0.3])
    accepted = bradley_terry_loss(a, b, torch.ones(3))
    torch.testing.assert_close(accepted, -torch.nn.functional.logsigmoid(a - b).mean())
    torch.testing.assert_close(bradley_terry_loss(b, a, torch.zeros(3)), accepted)  # B preferred: roles swapped
    d = torch.tensor([0.0, 0.7], requires_grad=True)
    bradley_terry_loss(d, torch.zeros(2), torch.full((2,), 0.5)).backward()
    assert d.grad[0] == 0 and d.grad[1] > 0  # a tie is at its minimum when both scores are equal
    codes = torch.tensor([Preference.A, Preference.B, Preference.TIE], dtype=torch.int8)
    assert preference_target(codes).tolist() == [1.0, 0.0, 0.5]
    agree = pair_agreement(torch.tensor([1.0, 1.0, 0.0]), torch.tensor([Preference.A, Preference.B, Preference.A]))
    assert agree.tolist() == [1.0, 0.0, 0.5]


def test_pairs_round_trip_through_npz_and_bad_arrays_are_refused(tmp_path):
    pairs = synthetic_pairs(num_contexts=4, pairs_per_context=3)
    pairs.save(tmp_path / "p.npz")
    again = PairDataset.load(tmp_path / "p.npz")
    assert again.features == FEATURES and again.judges == ["lane"] and len(again) == 12
    np.testing.assert_array_equal(again.scenes, pairs.scenes)
    np.testing.assert_array_equal(again.contexts["map_points"], pairs.contexts["map_points"])
    np.testing.assert_array_equal(again.pdm_score_b, pairs.pdm_score_b)
    batch = again.batch(np.array([0, 5]))
    assert batch.scenes.shape == (2, 2, FEATURES.num_predicted, FEATURES.future_steps, 4)
    assert batch.context["agents"].shape == (2, FEATURES.num_agents, FEATURES.history_steps, 7)
    np.testing.assert_array_equal(batch.scenes[1, 1].numpy(), pairs.scenes[pairs.context[5], pairs.sample_b[5]])
    with pytest.raises(ValueError, match="contexts lack 'map_valid'"):
        dataclasses.replace(pairs, contexts={k: v for k, v in pairs.contexts.items() if k != "map_valid"})
    with pytest.raises(ValueError, match="sample is outside"):
        dataclasses.replace(pairs, sample_b=pairs.sample_b + 8)
    with pytest.raises(ValueError, match="0 \\(A\\), 1 \\(B\\) or -1"):
        dataclasses.replace(pairs, preferred=np.full(12, 2, np.int8))
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ReadError, match="not a pair file"):
        PairDataset.load(tmp_path / "junk.npz")


def test_held_out_pairs_are_whole_contexts_chosen_by_the_seed():
    pairs = synthetic_pairs(num_contexts=20, pairs_per_context=4)
    held = pairs.held_out(0.25, seed=3)
    assert set(pairs.context[held]).isdisjoint(pairs.context[~held])
    assert len(set(pairs.context[held])) == 5
    np.testing.assert_array_equal(held, pairs.held_out(0.25, seed=3))
    assert not np.array_equal(held, pairs.held_out(0.25, seed=4))
    # the split follows the context keys, not the order the contexts are stored in
    order = np.arange(20)[::-1]
    flipped = dataclasses.replace(
        pairs,
        context_keys=pairs.context_keys[order],
        contexts={k: v[order] for k, v in pairs.contexts.items()},
        scenes=pairs.scenes[order],
        context=19 - pairs.context,
    )
    np.testing.assert_array_equal(flipped.held_out(0.25, seed=3), held)
    assert not pairs.held_out(0.0, seed=3).any()


@pytest.mark.parametrize("extra", [(), ("future_relations=true",)], ids=["paper", "future_relations"])
def test_training_beats_chance_and_the_pdm_ranking_on_held_out_contexts(pairs_file, generator, tmp_path, extra):
    out = tmp_path / "reward"
    result = CliRunner().invoke(
        app,
        [
            "train", "reward", "--pairs", str(pairs_file), "--judge", "lane", "--generator", str(generator),
            "--out", str(out), "--max-steps", "60", "--batch-size", "16", "--lr", "2e-3", "--recon-weight", "0.01",
            "--val-fraction", "0.25", "--no-progress", "--device", "cpu",
            *[arg for item in (*TINY, *extra) for arg in ("--set", item)],
        ],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    report = json.loads((out / "val.json").read_text())
    lane = report["accuracy"]["lane"]
    assert lane["pairs"] > 80 and report["pairs"]["held_out_contexts"] == 10
    assert lane["evaluator"] >= 0.85 and lane["evaluator"] > lane["pdm"]
    assert "held-out pair accuracy" in result.output
    checkpoint = list_checkpoints(out)[-1]
    assert checkpoint.name == "step-00000060" and (out / "tb").is_dir()
    check_generator(checkpoint, GenDrive.from_pretrained(generator).config)  # it records its generator
    loaded = SceneEvaluator.from_pretrained(checkpoint).config
    assert loaded.features == FEATURES and loaded.future_relations == bool(extra)
    logged = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert any("val/accuracy/lane" in row for row in logged) and any("losses/bradley_terry" in row for row in logged)


def test_a_resumed_run_ends_with_the_weights_of_an_uninterrupted_one(pairs_file, generator, tmp_path):
    args = reward_args(pairs_file, generator, tmp_path / "whole", max_steps=6, val_every=0)
    train(args)
    parts = dataclasses.replace(args, out=str(tmp_path / "parts"), max_steps=3)
    train(parts)
    train(dataclasses.replace(parts, max_steps=6))
    whole, resumed = (SceneEvaluator.from_pretrained(list_checkpoints(tmp_path / d)[-1]) for d in ("whole", "parts"))
    for (name, a), b in zip(whole.state_dict().items(), resumed.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b, msg=name)


def test_pairs_of_another_feature_config_or_judge_are_refused(pairs_file, generator, tmp_path):
    other = tmp_path / "other"
    GenDrive(ModelConfig.small()).save_pretrained(other)
    with pytest.raises(ValueError, match=r"another feature config.*num_agents: 32 != 16"):
        train(reward_args(pairs_file, other, tmp_path / "a"))
    with pytest.raises(ValueError, match="no pairs labelled by judge 'vlm' \\(judges: lane\\)"):
        train(reward_args(pairs_file, generator, tmp_path / "b", judge="vlm"))
    with pytest.raises(ValueError, match="cannot change the evaluator's feature config"):
        train(reward_args(pairs_file, generator, tmp_path / "c", overrides=(*TINY, "features.num_agents=20")))
    with pytest.raises(ReadError, match="not a gendrive generator"):
        train(reward_args(pairs_file, tmp_path, tmp_path / "d"))


def test_a_preference_store_is_read_with_one_row_per_label_and_the_filter_decided_pairs(tmp_path):
    store_module = pytest.importorskip("gendrive.train.preference_store")
    from gendrive.data.serialize import encode_scenario
    from gendrive.testing import AgentSpec, make_scenario, straight_road

    pairs = synthetic_pairs(num_contexts=2, num_samples=4, pairs_per_context=2)
    scenario = make_scenario(straight_road(), [AgentSpec(x=10.0, speed=5.0)], scenario_id="road")
    with store_module.PreferenceStore.open(tmp_path / "store", FEATURES, create=True) as store:
        store.add_scenarios([("road", "test", encode_scenario(scenario))])
        for i in range(2):
            S, na, T = 4, FEATURES.num_predicted, FEATURES.future_steps
            arrays = {"states": pairs.scenes[i], "agent_valid": np.ones(na, bool), "anchors": np.zeros((S, 2))}
            arrays |= {"actions": np.zeros((S, na, T, 2)), "ego_dense": np.zeros((S, 5 * T, 4))}
            arrays |= {store_module.CONTEXT + k: v[i] for k, v in pairs.contexts.items()}
            path = store.scene_file(f"road@{i}")
            sha = store_module.write_scene_file(path, arrays)
            scene_id = store.add_scene(f"road@{i}", "road", i, "train", i, path, sha, 4, {})
            flags = {"discrepancy": 1.0, "a_collision": 0, "a_off_road": 0, "b_collision": 0, "b_off_road": 0}
            store.add_pairs(
                scene_id,
                [
                    {"a": 0, "b": 1, "decided_by": "judge", **flags},
                    {"a": 2, "b": 3, "decided_by": "collision", "filter_label": "B", **flags},
                ],
            )
        judged = [p.pair_id for p in store.pairs(decided_by="judge")]
        store.add_labels("rules", "rules", [store_module.Label(judged[0], "A"), store_module.Label(judged[1], "tie")])
        store.add_labels("vlm", "gpt", [store_module.Label(judged[0], "B")])
    data = PairDataset.from_store(tmp_path / "store")
    assert data.judges == sorted([FILTER_JUDGE, "rules", "vlm"]) and len(data) == 5
    assert data.pdm_score_a is None and data.pdm_score_b is None  # no pdm judge labels: no PDM columns
    assert list(data.context_keys) == ["road@0", "road@1"]
    rows = {
        (j, int(c), int(a)): int(p)
        for j, c, a, p in zip(data.judge, data.context, data.sample_a, data.preferred, strict=True)
    }
    assert rows == {
        (FILTER_JUDGE, 0, 2): Preference.B,
        (FILTER_JUDGE, 1, 2): Preference.B,
        ("rules", 0, 0): Preference.A,
        ("rules", 1, 0): Preference.TIE,
        ("vlm", 0, 0): Preference.B,
    }
    np.testing.assert_array_equal(data.scenes, pairs.scenes)
    assert data.training_rows("rules").sum() == 4 and data.training_rows("rules", include_filtered=False).sum() == 2

    # the pdm judge's recorded scores reach every row of the pair it scored, for the held-out PDM ranking
    with store_module.PreferenceStore.open(tmp_path / "store") as store:
        details = {"score_a": 0.25, "score_b": 0.75}
        store.add_labels(PDM_JUDGE, "auto", [store_module.Label(judged[0], "B", "", details)])
        store.add_labels(PDM_JUDGE, "auto", [store_module.Label(judged[1], "failed", "pdm: no map")])
    data = PairDataset.from_store(tmp_path / "store")
    scored = data.context == 0
    scored &= (data.sample_a == 0) & (data.judge != FILTER_JUDGE)
    assert sorted(data.judge[scored]) == [PDM_JUDGE, "rules", "vlm"]
    np.testing.assert_array_equal(data.pdm_score_a[scored], 0.25)
    np.testing.assert_array_equal(data.pdm_score_b[scored], 0.75)
    assert np.isnan(data.pdm_score_a[~scored]).all() and np.isnan(data.pdm_score_b[~scored]).all()
    assert pytest.importorskip("gendrive.prefs.judges").PDMJudge.name == PDM_JUDGE


@pytest.mark.slow
def test_two_cpu_processes_train_the_evaluator_with_ddp_and_gloo(pairs_file, generator, tmp_path):
    out = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nnodes=1", "--nproc_per_node=2", "--rdzv-backend=c10d",
           f"--rdzv-endpoint=127.0.0.1:{free_port()}", "-m", "gendrive", "train", "reward", "--pairs", str(pairs_file),
           "--judge", "lane", "--generator", str(generator), "--out", str(out), "--max-steps", "3", "--batch-size", "8",
           "--no-progress", "--device", "cpu", *[arg for item in TINY for arg in ("--set", item)]]  # fmt: skip
    src = Path(__file__).resolve().parents[2] / "src"
    env = {**os.environ, "PYTHONPATH": f"{src}{os.pathsep}{os.environ.get('PYTHONPATH', '')}", "OMP_NUM_THREADS": "1"}
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert list_checkpoints(out)[-1].name == "step-00000003"
    report = json.loads((out / "val.json").read_text())
    assert report["pairs"]["world_size"] == 2 and report["accuracy"]["lane"]["pairs"] > 0

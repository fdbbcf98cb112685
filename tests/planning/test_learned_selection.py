""" "Multiple + Learned" planning: the gendrive planner's `select=learned` with tiny random generator and scene
evaluator checkpoints (the weights do not matter: the tests check which plan is chosen and what is refused)."""

import dataclasses
import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.data.shards import write_shard
from gendrive.features import SMALL
from gendrive.models.config import EvaluatorConfig, ModelConfig
from gendrive.models.evaluator import GENERATOR_KEY, SceneEvaluator
from gendrive.models.generator import GenDrive
from gendrive.planning.gendrive_planner import GenDrivePlanner
from gendrive.planning.plan_selection import LearnedSelector, make_selector
from gendrive.sim.evaluate import check_planner_options
from gendrive.sim.simulator import SimulationConfig, Simulator
from gendrive.testing import AgentSpec, make_scenario, straight_road

from .helpers import planner_input

torch.set_num_threads(1)

GENERATOR = dataclasses.replace(
    ModelConfig.small(), d_model=32, num_heads=2, encoder_layers=1, decoder_layers=1, knn=12
)
EVALUATOR = dataclasses.replace(EvaluatorConfig.small(), d_model=32, num_heads=2, encoder_layers=1, decoder_layers=1)


def save_evaluator(folder, config: EvaluatorConfig, generator: ModelConfig, seed: int = 0):
    """A `gendrive train reward` run directory holding one checkpoint of a random evaluator."""
    torch.manual_seed(seed)
    checkpoint = folder / "checkpoints" / "step-00000003"
    SceneEvaluator(config).save_pretrained(checkpoint, extra_config={GENERATOR_KEY: {"model": generator.to_dict()}})
    return folder


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A generator run and evaluators: one trained for it, one for another feature config, one for a wider
    generator with the same features."""
    root = tmp_path_factory.mktemp("runs")
    torch.manual_seed(0)
    GenDrive(GENERATOR).save_pretrained(root / "base" / "checkpoints" / "step-00000007")
    fewer = dataclasses.replace(SMALL, num_predicted=8)
    return {
        "base": root / "base",
        "evaluator": save_evaluator(root / "reward", EVALUATOR, GENERATOR),
        "other_features": save_evaluator(
            root / "reward-n8",
            dataclasses.replace(EVALUATOR, features=fewer),
            dataclasses.replace(GENERATOR, features=fewer),
        ),
        "wider_generator": save_evaluator(root / "reward-d64", EVALUATOR, dataclasses.replace(GENERATOR, d_model=64)),
    }


@pytest.fixture(scope="module")
def scene():
    road = straight_road(num_lanes=2, length=400.0)
    agents = [AgentSpec(x=40.0, speed=8.0), AgentSpec(x=70.0, speed=6.0), AgentSpec(x=55.0, y=3.5, speed=9.0)]
    return make_scenario(road, agents, future_steps=60, scenario_id="two-lanes")


def test_the_chosen_plan_is_the_argmax_of_the_evaluators_scores_from_one_forward(runs, scene):
    planner = GenDrivePlanner(runs["base"], samples=8, select="learned", evaluator=str(runs["evaluator"]))
    assert isinstance(planner.selector, LearnedSelector)
    evaluator = planner.selector.evaluator
    seen = []
    hook = evaluator.register_forward_hook(lambda _m, args, out: seen.append((args, out.score.clone())))
    try:
        planner.initialize(scene)
        trajectory = planner.plan(planner_input(scene))
    finally:
        hook.remove()
    plan = planner.last_plan
    assert len(seen) == 1  # the 8 scenes in one batched forward
    (batch, states), score = seen[0]
    assert states.shape == (1, 8, SMALL.num_predicted, SMALL.future_steps, 4)
    # the scored scenes are the planner's generated scenes, and the choice is their best
    xy = plan.scenes_xy[:, 0]
    assert np.isfinite(xy).all() and np.ptp(xy[:, -1, 0]) > 0
    with torch.no_grad():
        again = SceneEvaluator.from_pretrained(runs["evaluator"] / "checkpoints" / "step-00000003")(batch, states)
    np.testing.assert_allclose(plan.selection.scores, again.score[0].numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(plan.selection.scores, score[0].numpy(), rtol=1e-6)
    assert plan.selection.index == int(np.argmax(plan.selection.scores))
    np.testing.assert_array_equal(trajectory.x, plan.plans.x[plan.selection.index])
    assert planner.config.evaluator == str(runs["evaluator"])


def test_learned_selection_drives_closed_loop(runs, scene):
    planner = GenDrivePlanner(runs["base"], samples=4, select="learned", evaluator=str(runs["evaluator"]))
    history = Simulator(SimulationConfig(tracker="lqr")).run(scene, planner)
    assert len(history.plans) >= 3 and planner.last_plan.selection.scores.shape == (4,)


def test_an_evaluator_trained_for_another_generator_config_is_refused_before_simulation(runs):
    options = {"checkpoint": str(runs["base"]), "samples": 16, "select": "learned"}
    options["evaluator"] = str(runs["other_features"])
    with pytest.raises(ValueError, match=r"features\.num_predicted: 16 != 8"):
        check_planner_options("gendrive", GenDrivePlanner, options)
    with pytest.raises(ValueError, match="trained for another generator config"):
        GenDrivePlanner(**options)
    # the generator's width is not what the evaluator reads: one trained on a wider generator's scenes scores these
    options["evaluator"] = str(runs["wider_generator"])
    check_planner_options("gendrive", GenDrivePlanner, options)
    assert GenDrivePlanner(**options).selector.evaluator.config == EVALUATOR


def test_learned_needs_an_evaluator_and_only_learned_takes_one(runs):
    with pytest.raises(ValueError, match="select=learned needs one"):
        GenDrivePlanner.validate_options(str(runs["base"]), samples=16, select="learned")
    with pytest.raises(ValueError, match="goes with select=learned"):
        GenDrivePlanner.validate_options(str(runs["base"]), samples=16, select="pdm", evaluator=str(runs["evaluator"]))
    with pytest.raises(ValueError, match="unknown plan selection rule 'best'"):
        GenDrivePlanner.validate_options(str(runs["base"]), select="best")
    with pytest.raises(ValueError, match="not a scene evaluator"):  # a generator is no evaluator
        GenDrivePlanner.validate_options(str(runs["base"]), select="learned", evaluator=str(runs["base"]))
    with pytest.raises(ValueError, match="select=learned needs one"):
        make_selector("learned")


def test_gendrive_eval_refuses_a_mismatched_evaluator_before_any_work_and_runs_a_matching_one(runs, scene, tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    write_shard(data / "shard-00000.arrow", [scene])
    out = tmp_path / "eval"
    common = ["eval", "--data", str(data), "--planner", "gendrive", "--checkpoint", str(runs["base"]), "-j", "1"]
    bad = CliRunner().invoke(
        app, [*common, "--samples", "16", "-p", "select=learned", "-p", f"evaluator={runs['other_features']}",
              "--out", str(out)],
    )  # fmt: skip
    assert bad.exit_code == 1 and "another generator config" in " ".join(bad.output.split())
    assert not out.exists()
    good = CliRunner().invoke(
        app, [*common, "--samples", "16", "-p", "select=learned", "-p", f"evaluator={runs['evaluator']}",
              "--out", str(out)],
    )  # fmt: skip
    assert good.exit_code == 0, good.output
    assert "select=learned" in json.loads((out / "config.json").read_text())["eval"]["options"]
    assert json.loads((out / "summary.json").read_text())["scenarios_scored"] == 1

"""The Gen-Drive planner with a tiny randomly initialised model saved in the test (weights do not matter here:
the tests check the pipeline around the model, not its driving)."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from gendrive.control import pacifica
from gendrive.control.state import EgoState
from gendrive.control.trajectory import Trajectory
from gendrive.data import ReadError
from gendrive.features import SMALL
from gendrive.models.config import ModelConfig
from gendrive.models.generator import GenDrive
from gendrive.planning import available_planners, get_planner, planner_factory
from gendrive.planning.ego_plans import check_plan_start, ego_plans_to_trajectories
from gendrive.planning.gendrive_planner import GenDrivePlanner, plan_generator
from gendrive.planning.plan_selection import MedoidSelector, make_selector
from gendrive.sim.simulator import SimulationConfig, Simulator
from gendrive.testing import AgentSpec, make_scenario, straight_road
from gendrive.train.checkpoint import resolve_checkpoint

from .helpers import planner_input

torch.set_num_threads(1)

TINY = dataclasses.replace(ModelConfig.small(), d_model=32, num_heads=2, encoder_layers=1, decoder_layers=1, knn=12)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """A run directory holding one checkpoint of a tiny random model (as `gendrive train base` lays it out)."""
    torch.manual_seed(0)
    run = tmp_path_factory.mktemp("run")
    GenDrive(TINY).save_pretrained(run / "checkpoints" / "step-00000007", extra_config={"train": {"max_steps": 7}})
    return run


@pytest.fixture(scope="module")
def scene():
    road = straight_road(num_lanes=2, length=400.0)
    agents = [AgentSpec(x=40.0, speed=8.0), AgentSpec(x=70.0, speed=6.0), AgentSpec(x=55.0, y=3.5, speed=9.0)]
    return make_scenario(road, agents, future_steps=60, scenario_id="two-lanes")


def first_plan(planner, scenario):
    planner.initialize(scenario)
    return planner.plan(planner_input(scenario))


def test_registered_lazily_under_its_name(checkpoint):
    assert "gendrive" in available_planners()
    assert planner_factory("gendrive") is GenDrivePlanner
    assert isinstance(get_planner("gendrive", checkpoint=str(checkpoint)), GenDrivePlanner)


def test_a_run_directory_resolves_to_its_newest_checkpoint(checkpoint, tmp_path):
    assert resolve_checkpoint(checkpoint).name == "step-00000007"
    assert (
        resolve_checkpoint(checkpoint / "checkpoints" / "step-00000007") == checkpoint / "checkpoints" / "step-00000007"
    )
    with pytest.raises(ReadError, match="not a gendrive checkpoint"):
        resolve_checkpoint(tmp_path)
    with pytest.raises(ValueError, match="needs a checkpoint"):
        GenDrivePlanner()


def test_the_plan_starts_at_the_ego_and_lasts_the_model_horizon_at_0_1_s(checkpoint, scene):
    planner = GenDrivePlanner(checkpoint)
    inp = planner_input(scene)
    planner.initialize(scene)
    trajectory = planner.plan(inp)
    horizon = SMALL.future_steps * SMALL.future_interval  # 5 s
    assert len(trajectory.times) == round(horizon / 0.1) + 1
    np.testing.assert_allclose(trajectory.times, inp.time_s + 0.1 * np.arange(len(trajectory.times)), atol=1e-9)
    ego = inp.ego_state
    assert np.hypot(trajectory.x[0] - float(ego.x), trajectory.y[0] - float(ego.y)) < 1e-3
    assert abs(trajectory.heading[0] - float(ego.heading)) < 1e-4
    assert trajectory.speed[0] == pytest.approx(float(ego.speed), abs=1e-4)
    plan = planner.last_plan
    na = SMALL.num_predicted
    assert plan.scenes_xy.shape == (1, na, SMALL.future_steps, 2) and plan.plans.x.shape == (1, len(trajectory.times))
    assert list(plan.agent_index[:3]) == [0, 2, 1]  # ego, then by distance
    assert np.isnan(plan.scenes_xy[0, 3:]).all() and np.isfinite(plan.scenes_xy[0, :3]).all()


def test_runs_closed_loop_and_every_plan_starts_at_the_simulated_ego(checkpoint, scene):
    history = Simulator(SimulationConfig(tracker="lqr")).run(scene, GenDrivePlanner(checkpoint, samples=2))
    assert history.num_samples == scene.num_steps - scene.current_index
    assert [step for step, _ in history.plans] == list(range(scene.current_index, scene.num_steps, 10))
    for step, trajectory in history.plans:
        ego = history.ego.index(step - scene.current_index)
        assert trajectory.start_time == pytest.approx(step * scene.dt)
        assert np.hypot(trajectory.x[0] - float(ego.x), trajectory.y[0] - float(ego.y)) < 0.05


def test_s_samples_come_from_one_encoder_call_per_plan(checkpoint, scene):
    planner = GenDrivePlanner(checkpoint, samples=6, select="medoid")
    calls = []
    hook = planner.model.encoder.register_forward_hook(lambda *_: calls.append(1))
    try:
        first_plan(planner, scene)
    finally:
        hook.remove()
    plan = planner.last_plan
    assert len(calls) == 1
    assert plan.scenes_xy.shape[0] == 6 and plan.plans.x.shape[0] == 6 and len(plan.selection.scores) == 6
    assert np.ptp(plan.plans.x[:, -1]) > 0  # six different futures


def test_the_same_seed_gives_the_same_plan_and_another_seed_another(checkpoint, scene):
    a = first_plan(GenDrivePlanner(checkpoint, samples=3, seed=1), scene)
    b = first_plan(GenDrivePlanner(checkpoint, samples=3, seed=1), scene)
    c = first_plan(GenDrivePlanner(checkpoint, samples=3, seed=2), scene)
    np.testing.assert_array_equal(a.x, b.x)
    assert not np.allclose(a.x, c.x)
    # the noise depends on (seed, scenario, step) only, not on what was planned before
    torch.testing.assert_close(
        torch.randn(4, generator=plan_generator(1, "two-lanes", 20)),
        torch.randn(4, generator=plan_generator(1, "two-lanes", 20)),
    )


def test_scenario_noise_draws_the_same_noise_at_every_step_and_step_noise_does_not(checkpoint, scene):
    planners = {noise: GenDrivePlanner(checkpoint, samples=2, noise=noise) for noise in ("scenario", "step")}
    for planner in planners.values():
        planner.initialize(scene)
    sample = planners["step"].featurizer.featurize(scene)  # one observation planned at two steps
    a, b = (planners["scenario"].generate(sample, "two-lanes", step).states for step in (10, 20))
    c, d = (planners["step"].generate(sample, "two-lanes", step).states for step in (10, 20))
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert not torch.allclose(c, d)
    assert not torch.allclose(a, planners["scenario"].generate(sample, "other-scenario", 10).states)
    # closed loop, every plan of the scenario still starts at the simulated ego
    history = Simulator(SimulationConfig(tracker="lqr")).run(scene, planners["scenario"])
    assert len(history.plans) >= 3
    with pytest.raises(ValueError, match="noise must be one of"):
        GenDrivePlanner(checkpoint, noise="episode")


def test_temperature_zero_plans_the_chains_means_and_is_checked(checkpoint, scene):
    planners = {t: GenDrivePlanner(checkpoint, samples=4, temperature=t) for t in (1.0, 0.0)}
    for planner in planners.values():
        planner.initialize(scene)
    sample = planners[1.0].featurizer.featurize(scene)
    exact, cold = (planners[t].generate(sample, "two-lanes", 10).states for t in (1.0, 0.0))
    assert not torch.allclose(exact, cold)
    spread = {t: s[0, :, 0].std(dim=0).mean() for t, s in ((1.0, exact), (0.0, cold))}  # ego across the 4 samples
    assert spread[0.0] < spread[1.0]
    assert planners[0.0].config.to_dict()["temperature"] == 0.0
    with pytest.raises(ValueError, match="temperature must be >= 0"):
        GenDrivePlanner(checkpoint, temperature=-0.5)


def test_pdm_selection_returns_the_best_scored_plan(checkpoint, scene):
    planner = GenDrivePlanner(checkpoint, samples=8, select="pdm")
    trajectory = first_plan(planner, scene)
    plan = planner.last_plan
    scores = plan.selection.scores
    assert scores.shape == (8,) and np.all((scores >= 0) & (scores <= 1))
    assert plan.selection.index == int(np.argmax(scores))
    np.testing.assert_array_equal(trajectory.x, plan.plans.x[plan.selection.index])


def test_medoid_selection_picks_the_plan_nearest_the_others():
    times = np.arange(5) * 0.1
    ys = np.array([0.0, 1.0, 2.0, 2.5, 6.0])  # summed distances 11.5, 8.5, 7.5, 8, 18.5
    plans = Trajectory(
        times, np.tile(times, (5, 1)), np.repeat(ys[:, None], 5, axis=1), np.zeros((5, 5)), np.ones((5, 5))
    )
    selection = MedoidSelector().select(None, plans)
    assert selection.index == 2
    np.testing.assert_allclose(selection.scores, [-11.5, -8.5, -7.5, -8.0, -18.5])
    with pytest.raises(ValueError, match="unknown plan selection rule"):
        make_selector("best")


def test_ego_frame_plans_map_to_the_global_frame_at_the_rear_axle():
    vehicle = pacifica()
    ego = EgoState.from_center(100.0, 50.0, np.pi / 2, vx=10.0, time_s=2.0, vehicle=vehicle)
    dense = np.zeros((1, 5, 4))
    dense[0, :, 0] = 1.0 * np.arange(1, 6)  # 1 m per 0.1 s straight ahead in the ego frame
    dense[0, :, 3] = 10.0
    plans = ego_plans_to_trajectories(dense, 10.0, np.array([100.0, 50.0, np.pi / 2]), 2.0, 0.1, ego)
    d = vehicle.rear_axle_to_center
    np.testing.assert_allclose(plans.x[0], 100.0, atol=1e-9)  # heading north: x constant
    np.testing.assert_allclose(plans.y[0], 50.0 - d + np.arange(6), atol=1e-9)
    np.testing.assert_allclose(plans.times, 2.0 + 0.1 * np.arange(6))
    np.testing.assert_allclose(plans.speed[0], 10.0)
    check_plan_start(plans, ego, 2.0)
    shifted = EgoState.from_center(100.5, 50.0, np.pi / 2, vehicle=vehicle)
    with pytest.raises(ValueError, match="does not match the ego state"):
        check_plan_start(plans, shifted, 2.0)


def test_gendrive_eval_cli_takes_samples_and_planner_options(checkpoint, scene, tmp_path):
    from typer.testing import CliRunner

    from gendrive.cli.main import app
    from gendrive.data.shards import write_shard

    data = tmp_path / "data"
    data.mkdir()
    write_shard(data / "shard-00000.arrow", [scene])
    out = tmp_path / "eval"
    args = ["eval", "--data", str(data), "--planner", "gendrive", "--checkpoint", str(checkpoint), "--out", str(out)]
    args += ["--samples", "2", "--planner-option", "select=medoid", "-p", "seed=3", "--tracker", "lqr"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    config = json.loads((out / "config.json").read_text())["eval"]
    assert config["samples"] == 2 and config["options"] == ["select=medoid", "seed=3"]
    assert json.loads((out / "summary.json").read_text())["scenarios_scored"] == 1
    bad = CliRunner().invoke(app, [*args[:4], "idm", "--out", str(tmp_path / "idm"), "--samples", "2"])
    assert bad.exit_code == 1 and "does not take these options" in bad.output


def test_eval_refuses_a_missing_checkpoint_before_simulating_anything(scene, tmp_path):
    from typer.testing import CliRunner

    from gendrive.cli.main import app
    from gendrive.data.shards import write_shard

    data = tmp_path / "data"
    data.mkdir()
    write_shard(data / "shard-00000.arrow", [scene])
    for extra in ([], ["--checkpoint", str(tmp_path / "no-such-run")]):
        out = tmp_path / f"eval{len(extra)}"
        result = CliRunner().invoke(
            app, ["eval", "--data", str(data), "--planner", "gendrive", "--out", str(out), *extra]
        )
        assert result.exit_code == 1
        assert ("needs a checkpoint" if not extra else "not a gendrive checkpoint") in result.output
        assert not (out / "scenarios.csv").exists()


def _threads_in_a_worker(checkpoint, queue):
    get_planner("gendrive", checkpoint=str(checkpoint))
    queue.put(torch.get_num_threads())


def test_a_planner_built_in_a_worker_process_uses_one_thread_by_default(checkpoint):
    import multiprocessing

    before = torch.get_num_threads()
    torch.set_num_threads(2)  # what the child inherits: more than one
    try:
        context = multiprocessing.get_context("fork")
        queue = context.Queue()
        worker = context.Process(target=_threads_in_a_worker, args=(checkpoint, queue))
        worker.start()
        threads = queue.get(timeout=60)
        worker.join(timeout=60)
    finally:
        torch.set_num_threads(before)
    assert threads == 1


def test_a_checkpoint_saved_before_route_order_existed_featurises_with_the_lanes_order(checkpoint, tmp_path):
    old = tmp_path / "old"
    GenDrive.from_pretrained(resolve_checkpoint(checkpoint)).save_pretrained(old)
    config = json.loads((old / "config.json").read_text())
    del config["model"]["features"]["route_order"]  # written before the field was added
    (old / "config.json").write_text(json.dumps(config))
    assert GenDrivePlanner(checkpoint=str(old)).featurizer.config == dataclasses.replace(SMALL, route_order="lanes")
    assert GenDrivePlanner(checkpoint=str(checkpoint)).featurizer.config == SMALL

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

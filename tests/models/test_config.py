from dataclasses import replace

import pytest

from gendrive.features import SMALL, FeatureConfig
from gendrive.models.config import ModelConfig, apply_overrides, config_from_dict
from gendrive.train.args import TrainArgs


def test_paper_preset_has_the_papers_sizes():
    cfg = ModelConfig.paper()
    f = cfg.features
    assert (cfg.encoder_layers, cfg.decoder_layers, cfg.d_model, cfg.diffusion_steps) == (6, 6, 256, 10)
    assert (f.num_agents, f.num_map_polylines, f.num_route_polylines, f.num_predicted, f.future_steps) == (
        100,
        350,
        30,
        50,
        10,
    )
    assert (f.history_steps, f.points_per_polyline, f.future_interval) == (4, 20, 0.5)
    assert cfg.substeps == 5
    assert ModelConfig.small().features == SMALL


def test_presets_by_name_and_medium_sits_between_small_and_paper():
    small, medium, paper = (ModelConfig.preset(name) for name in ("small", "medium", "paper"))
    assert small == ModelConfig.small() and paper == ModelConfig.paper()
    assert medium.features == SMALL  # trains on the small presets' caches
    assert small.d_model < medium.d_model < paper.d_model
    assert small.encoder_layers < medium.encoder_layers < paper.encoder_layers
    assert ModelConfig.from_dict(medium.to_dict()) == medium
    with pytest.raises(ValueError, match="unknown ModelConfig preset 'large'"):
        ModelConfig.preset("large")


def test_overrides_parse_by_field_type_and_reach_nested_fields():
    cfg = apply_overrides(
        ModelConfig.small(),
        ["d_model=96", "dropout=0.25", "action_std=2.0,0.3", "features.num_agents=48", "features.map_radius=80"],
    )
    assert cfg.d_model == 96 and cfg.dropout == 0.25 and cfg.action_std == (2.0, 0.3)
    assert cfg.features.num_agents == 48 and cfg.features.map_radius == 80.0
    args = apply_overrides(TrainArgs(), ["progress=false", "overrides=a,b"])
    assert args.progress is False and args.overrides == ("a", "b")


@pytest.mark.parametrize(
    "item, message",
    [
        ("widht=3", "has no field 'widht'"),
        ("d_model=big", "cannot parse"),
        ("action_std=1.0", "expected 2"),
        ("d_model", "key=value"),
        ("d_model.x=1", "not a nested config"),
        ("d_model=98", "not divisible by num_heads"),
    ],
)
def test_bad_overrides_are_refused_with_a_reason(item, message):
    with pytest.raises(ValueError, match=message):
        apply_overrides(ModelConfig.small(), [item])


def test_config_round_trips_through_a_dict():
    cfg = apply_overrides(ModelConfig.paper(), ["features.num_predicted=20", "relation_wavelengths=1,100"])
    again = ModelConfig.from_dict(cfg.to_dict())
    assert again == cfg and isinstance(again.features, FeatureConfig)
    with pytest.raises(ValueError, match="no field"):
        config_from_dict(ModelConfig, {**cfg.to_dict(), "extra": 1})


def test_a_config_saved_before_ego_loss_weight_existed_loads_with_the_papers_loss():
    saved = ModelConfig.small().to_dict()
    del saved["ego_loss_weight"]  # checkpoints written before the field was added
    assert ModelConfig.from_dict(saved).ego_loss_weight == 1.0
    assert apply_overrides(ModelConfig.small(), ["ego_loss_weight=4"]).ego_loss_weight == 4.0


def test_a_config_saved_before_route_order_existed_featurises_with_the_lanes_order():
    saved = ModelConfig.small().to_dict()
    assert ModelConfig.from_dict(saved).features.route_order == "driven"
    del saved["features"]["route_order"]  # checkpoints written before the field was added
    assert ModelConfig.from_dict(saved).features == replace(SMALL, route_order="lanes")

"""Published checkpoints: exported in fp16, loaded by name as `pretrained:NAME` wherever a checkpoint is taken."""

import dataclasses

import pytest
import torch
from safetensors.torch import load_file

from gendrive.data import ReadError
from gendrive.models import hub
from gendrive.models.config import ModelConfig
from gendrive.models.generator import GenDrive
from gendrive.train.checkpoint import resolve_checkpoint

TINY = dataclasses.replace(ModelConfig.small(), d_model=32, num_heads=2, encoder_layers=1, decoder_layers=1, knn=12)


@pytest.fixture
def published(tmp_path, monkeypatch):
    """A tiny random model exported as `pretrained:tiny` into a temporary weights folder."""
    monkeypatch.setattr(hub, "WEIGHTS_DIR", tmp_path / "weights")
    torch.manual_seed(0)
    model = GenDrive(TINY)
    run = tmp_path / "run"
    (run / "metrics.jsonl").parent.mkdir(parents=True)
    (run / "metrics.jsonl").write_text('{"step": 1, "train/loss": 2.0}\n')
    checkpoint = run / "checkpoints" / "step-00000001"
    model.save_pretrained(checkpoint, extra_config={"train": {"max_steps": 1}})
    folder = hub.export_pretrained(checkpoint, "tiny", {"commands": ["gendrive train base ..."]})
    return model, folder


def test_exported_weights_are_fp16_and_load_back_as_rounded(published):
    model, folder = published
    stored = load_file(folder / hub.WEIGHTS_FILE)
    assert all(v.dtype == torch.float16 for v in stored.values() if v.is_floating_point())
    loaded = GenDrive.from_pretrained(resolve_checkpoint("pretrained:tiny"))
    for key, value in model.state_dict().items():
        reloaded = loaded.state_dict()[key]
        assert reloaded.dtype == value.dtype
        torch.testing.assert_close(reloaded, value.half().to(value.dtype), rtol=0, atol=0)
    assert (folder / hub.LOG_FILE).read_text().startswith('{"step": 1')
    assert hub.available_pretrained() == ["tiny"]


def test_an_unknown_name_is_a_clear_error_listing_the_published_ones(published):
    with pytest.raises(ReadError, match="no published checkpoint 'nope' \\(published: tiny\\)"):
        resolve_checkpoint("pretrained:nope")


def test_train_export_publishes_a_run_by_name(tmp_path, monkeypatch):
    import json

    from typer.testing import CliRunner

    from gendrive.cli.main import app

    monkeypatch.setattr(hub, "WEIGHTS_DIR", tmp_path / "weights")
    torch.manual_seed(0)
    GenDrive(TINY).save_pretrained(tmp_path / "run" / "checkpoints" / "step-00000004")
    (tmp_path / "recipe.json").write_text(json.dumps({"data": "10 SUMO scenarios"}))
    args = ["train", "export", str(tmp_path / "run"), "--name", "mine", "--recipe", str(tmp_path / "recipe.json")]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    recipe = json.loads((hub.pretrained_path("pretrained:mine") / hub.RECIPE_FILE).read_text())
    assert recipe["data"] == "10 SUMO scenarios" and recipe["source_checkpoint"].endswith("step-00000004")
    missing = CliRunner().invoke(app, ["train", "export", str(tmp_path / "nothing"), "--name", "x"])
    assert missing.exit_code == 2 and "not a gendrive checkpoint" in missing.output


def test_the_shipped_checkpoint_loads_by_name_with_its_recipe():
    import json

    assert "sumo-small-v1" in hub.available_pretrained()
    folder = resolve_checkpoint("pretrained:sumo-small-v1")
    model = GenDrive.from_pretrained(folder)
    assert model.config.features.route_order == "driven"
    recipe = json.loads((folder / hub.RECIPE_FILE).read_text())
    assert recipe["weights_dtype"] == "float16" and any("gendrive train base" in c for c in recipe["commands"])
    assert (folder / hub.WEIGHTS_FILE).stat().st_size <= 20 * 2**20


@pytest.mark.parametrize(
    "name, future_relations", [("sumo-small-evaluator-v1", False), ("sumo-small-evaluator-v2", True)]
)
def test_the_shipped_evaluators_load_by_name_for_the_shipped_generators(name, future_relations):
    """`-p evaluator=pretrained:NAME` works with the generators it was trained for; v2 has the time-aligned
    relations, v1 the paper's decoder."""
    import json

    from gendrive.models.evaluator import SceneEvaluator, check_generator, generator_config
    from gendrive.planning.gendrive_planner import GenDrivePlanner

    folder = resolve_checkpoint(f"pretrained:{name}")
    evaluator = SceneEvaluator.from_pretrained(folder)
    assert evaluator.config.encoder_layers == 3 and evaluator.config.decoder_layers == 3
    assert evaluator.config.future_relations == future_relations and not evaluator.config.route
    for generator in ("sumo-small-v2-avg20k", "sumo-small-v3"):
        check_generator(folder, generator_config(f"pretrained:{generator}"))
        assert GenDrivePlanner.validate_options(
            checkpoint=f"pretrained:{generator}", samples=16, select="learned", evaluator=f"pretrained:{folder.name}"
        ) == resolve_checkpoint(f"pretrained:{generator}")
    recipe = json.loads((folder / hub.RECIPE_FILE).read_text())
    assert recipe["weights_dtype"] == "float32" and any("gendrive train reward" in c for c in recipe["commands"])
    with pytest.raises(ValueError, match="scene evaluator"):
        GenDrivePlanner.validate_options(
            checkpoint="pretrained:sumo-small-v3", samples=16, select="pdm", evaluator=str(folder)
        )


@pytest.mark.parametrize(
    "fine_tune, base",
    [
        ("sumo-small-v2-ddpo-pdm", "sumo-small-v2"),
        ("sumo-small-v3", "sumo-small-v2-avg20k"),
        ("sumo-small-v4", "sumo-small-v2-avg20k"),
        ("sumo-small-v6", "sumo-small-v5"),
    ],
)
def test_the_shipped_fine_tunes_keep_their_base_encoder_bit_for_bit(fine_tune, base):
    """DDPO trains the denoiser only (the paper's frozen encoder): each published fine-tune's encoder is its
    published base's, and its denoiser is not."""
    tuned = load_file(resolve_checkpoint(f"pretrained:{fine_tune}") / hub.WEIGHTS_FILE)
    start = load_file(resolve_checkpoint(f"pretrained:{base}") / hub.WEIGHTS_FILE)
    assert tuned.keys() == start.keys()
    encoder = [k for k in tuned if k.startswith("encoder.")]
    assert encoder and all(torch.equal(tuned[k], start[k].to(tuned[k].dtype)) for k in encoder)
    assert any(not torch.equal(tuned[k], start[k].to(tuned[k].dtype)) for k in tuned if k.startswith("denoiser."))


def test_the_shipped_warm_start_is_its_base_trained_on_with_the_same_config():
    """`sumo-small-v5` is `sumo-small-v2-avg20k` trained further from its weights (`gendrive train base --init`):
    the same model config, every tensor moved (the encoder too, unlike a DDPO fine-tune), its command recorded."""
    import json

    warm, base = (resolve_checkpoint(f"pretrained:{name}") for name in ("sumo-small-v5", "sumo-small-v2-avg20k"))
    assert GenDrive.from_pretrained(warm).config == GenDrive.from_pretrained(base).config
    tuned, start = load_file(warm / hub.WEIGHTS_FILE), load_file(base / hub.WEIGHTS_FILE)
    assert tuned.keys() == start.keys()
    for prefix in ("encoder.", "denoiser."):
        assert any(not torch.equal(tuned[k], start[k]) for k in tuned if k.startswith(prefix))
    recipe = json.loads((warm / hub.RECIPE_FILE).read_text())
    assert any("--init pretrained:sumo-small-v2-avg20k" in c for c in recipe["commands"])

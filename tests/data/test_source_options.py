"""Reader options (`FORMAT.KEY=VALUE`): parsed, checked against the format's config, applied, and kept by convert."""

import pytest
from tests.conftest import shared_data
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.data import ReadError, read_scenarios
from gendrive.data.convert import convert
from gendrive.data.options import parse_key_values, parse_source_options
from gendrive.data.shards import read_manifest, write_shard
from gendrive.data.sources import get_source
from gendrive.testing import AgentSpec, make_scenario, straight_road


def test_parse_source_options_groups_keys_by_format():
    parsed = parse_source_options(["av2_sensor.future=15", "av2_sensor.stride=2.5", "nuplan.maps_root=/maps"])
    assert parsed == {"av2_sensor": {"future": 15, "stride": 2.5}, "nuplan": {"maps_root": "/maps"}}
    with pytest.raises(ValueError, match=r"FORMAT\.KEY=VALUE"):
        parse_source_options(["future=15"])
    with pytest.raises(ValueError, match="key=value"):
        parse_key_values(["future"])


def test_options_configure_a_copy_of_the_source_and_unknown_keys_are_refused():
    default = get_source("av2_sensor")
    longer = get_source("av2_sensor", {"future": 15.0})
    assert longer.slicing.future == 15.0 and default.slicing.future == 8.0  # the registered one is untouched
    assert get_source("nuplan", {"future_s": 5.0}).config.future_s == 5.0
    with pytest.raises(ValueError, match="takes no option futur; its options: history, future, stride"):
        get_source("av2_sensor", {"futur": 1.0})
    with pytest.raises(ValueError, match="must be a non-negative number"):
        get_source("av2_sensor", {"future": -1.0})
    with pytest.raises(ValueError, match="'gpudrive' takes no options"):
        get_source("gpudrive", {"x": 1})


def test_sensor_logs_are_cut_to_the_chosen_length():
    folder = shared_data("av2_sensor_logs")
    default = list(read_scenarios(folder))
    cut = list(read_scenarios(folder, source_options={"av2_sensor": {"future": 12.0, "stride": 20.0}}))
    assert {s.num_steps for s in default} == {20 + 80 + 1}
    assert {s.num_steps for s in cut} == {20 + 120 + 1}
    assert len(cut) < len(default)  # longer windows, further apart


def test_convert_records_the_options_and_a_resume_with_others_is_refused(tmp_path):
    raw = tmp_path / "raw"
    raw.mkdir()
    write_shard(raw / "shard-00000.arrow", [make_scenario(straight_road(), [AgentSpec(x=10)], scenario_id="a")])
    options = {"av2_sensor": {"future": 12}}
    convert([raw], tmp_path / "out", source_options=options)
    assert read_manifest(tmp_path / "out")["options"]["source_options"] == options
    assert convert([raw], tmp_path / "out", source_options=options).skipped_done == 1
    with pytest.raises(ReadError, match="converted with source options"):
        convert([raw], tmp_path / "out")
    (tmp_path / "out" / "manifest.json").unlink()  # as if the first run had died before writing its manifest
    with pytest.raises(ReadError, match="converted with source options"):
        convert([raw], tmp_path / "out")


def test_cli_checks_source_options_before_any_work(tmp_path):
    result = CliRunner().invoke(app, ["data", "convert", str(tmp_path), "--out", str(tmp_path / "o"), "-s", "x.y=1"])
    assert result.exit_code == 2 and "unknown format 'x'" in result.output
    assert not (tmp_path / "o").exists()

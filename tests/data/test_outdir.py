"""Batch jobs write only into a new, empty or own output folder, and a lone file no reader claims is a failure."""

import json

import pytest
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.data import ReadError
from gendrive.data.convert import convert
from gendrive.data.outdir import claim_output_dir
from gendrive.data.shards import dataset_shards, write_shard
from gendrive.data.synth import synthesize
from gendrive.features.cache import CacheOptions, build_cache
from gendrive.testing import AgentSpec, make_scenario, straight_road


@pytest.fixture()
def converted(tmp_path):
    raw = tmp_path / "raw"
    raw.mkdir()
    write_shard(
        raw / "shard-00000.arrow", [make_scenario(straight_road(), [AgentSpec(x=10, speed=10)], scenario_id="a")]
    )
    out = tmp_path / "converted"
    convert([raw], out)
    return out


def test_claim_accepts_new_empty_and_own_folders_and_refuses_others(tmp_path):
    assert claim_output_dir(tmp_path / "new", "k", ("m",)).is_dir()
    (tmp_path / "empty").mkdir()
    claim_output_dir(tmp_path / "empty", "k", ("m",))
    own = tmp_path / "own"
    own.mkdir()
    (own / "m").write_text("")
    claim_output_dir(own, "k", ("m",))  # a resume marker: the job's own, unfinished
    (own / "manifest.json").write_text(json.dumps({"kind": "k"}))
    claim_output_dir(own, "k", ("m",))
    (own / "manifest.json").write_text(json.dumps({"kind": "other"}))
    with pytest.raises(ReadError, match="holds other, not a k"):
        claim_output_dir(own, "k", ("m",))
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("")
    with pytest.raises(ReadError, match=r"not empty \(notes.txt\) and holds no k"):
        claim_output_dir(other, "k", ("m",))
    with pytest.raises(ReadError, match="is a file"):
        claim_output_dir(other / "notes.txt", "k", ("m",))


def test_convert_into_another_jobs_folder_is_refused_and_deletes_nothing(tmp_path, converted):
    synthetic = tmp_path / "synthetic"
    synthetic.mkdir()
    write_shard(synthetic / "shard-00000.arrow", [make_scenario(straight_road(), [AgentSpec(x=5)], scenario_id="s")])
    (synthetic / "manifest.json").write_text(json.dumps({"kind": "gendrive synthetic dataset (Eclipse SUMO)"}))
    result = CliRunner().invoke(app, ["data", "convert", str(converted), "--out", str(synthetic), "-j", "1"])
    assert result.exit_code == 2
    assert "holds gendrive synthetic dataset" in result.output
    assert [p.name for p in dataset_shards(synthetic)] == ["shard-00000.arrow"]


def test_synth_and_cache_refuse_a_converted_dataset_as_output(tmp_path, converted):
    before = sorted(p.name for p in converted.iterdir())
    with pytest.raises(ReadError, match="holds gendrive converted dataset"):
        synthesize(converted, 2)
    with pytest.raises(ReadError, match="holds gendrive converted dataset"):
        build_cache(converted, converted, CacheOptions())
    assert sorted(p.name for p in converted.iterdir()) == before


def test_convert_resumes_in_its_own_folder(tmp_path, converted):
    summary = convert([tmp_path / "raw"], converted)
    assert summary.skipped_done == 1 and summary.scenarios_written == 1


def test_a_lone_file_no_reader_claims_is_a_failure_for_convert_and_an_error_for_cache(tmp_path):
    stray = tmp_path / "notes.xml"
    stray.write_text("<notes/>")
    summary = convert([stray], tmp_path / "out")
    assert (summary.items_read, summary.items_failed, summary.scenarios_failed) == (1, 1, 1)
    failures = [json.loads(line) for line in (tmp_path / "out" / "failures.jsonl").read_text().splitlines()]
    assert failures[0]["path"] == str(stray.resolve()) and "unrecognised format" in failures[0]["reason"]
    assert convert([stray], tmp_path / "out").skipped_done == 1  # recorded once, not again on resume
    result = CliRunner().invoke(app, ["data", "cache", str(stray), "--out", str(tmp_path / "cache"), "-j", "1"])
    assert result.exit_code == 2 and "unrecognised format" in result.output


def test_two_runs_into_one_dataset_give_a_manifest_of_both(tmp_path, converted):
    more = tmp_path / "more"
    more.mkdir()
    write_shard(more / "shard-00000.arrow", [make_scenario(straight_road(), [AgentSpec(x=20)], scenario_id="b")])
    summary = convert([more], converted)
    manifest = json.loads((converted / "manifest.json").read_text())
    assert manifest["options"]["sources"] == [str((tmp_path / "raw").resolve()), str(more.resolve())]
    assert manifest["inputs"]["items"] == summary.items_read == 2
    assert manifest["inputs"]["by_format"] == {"gendrive": 2}

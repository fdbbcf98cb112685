import dataclasses
import json
import shutil

import pytest
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.data.errors import ReadError
from gendrive.data.shards import write_shard
from gendrive.demo.config import DemoConfig
from gendrive.sim.bench import (
    BENCH_SEED_MIN,
    BENCHMARKS,
    SumoBenchmark,
    build_real,
    build_sumo,
    load_benchmark,
    locate,
)
from gendrive.sim.bench.manifest import MANIFEST_FILE, ROOT_ENV
from gendrive.sim.bench.select import balanced
from gendrive.sim.evaluate import EvalConfig, evaluate
from gendrive.testing import AgentSpec, make_scenario, straight_road

#: one SUMO town of 12 scenarios, one per type: the same code path as sumo-300 at a test's size
TINY = SumoBenchmark(name="tiny-test", version=1, seed=BENCH_SEED_MIN + 7, towns=1, scenarios_per_town=12, per_type=1)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(BENCHMARKS, TINY.name, TINY)
        folder = tmp_path_factory.mktemp("bench") / "tiny"
        build_sumo(TINY, folder)
        yield folder


@pytest.fixture
def known_tiny(monkeypatch):
    monkeypatch.setitem(BENCHMARKS, TINY.name, TINY)


def test_benchmark_seeds_are_disjoint_from_training_and_demo_seeds():
    demo = DemoConfig()
    for bench in BENCHMARKS.values():
        if isinstance(bench, SumoBenchmark):
            assert bench.seed >= BENCH_SEED_MIN > max(demo.seed, demo.eval_seed, 0)
            assert bench.size >= 300 or bench.name != "sumo-300"
    with pytest.raises(ValueError, match="benchmark seeds start"):
        dataclasses.replace(TINY, seed=10_000)


def test_a_reduced_build_keeps_the_definition_at_a_smaller_size():
    sumo = BENCHMARKS["sumo-300"]
    assert sumo.reduced(9) == (1, 1) and sumo.reduced(18) == (2, 2)
    assert sumo.reduced(sumo.size) == (sumo.towns, sumo.per_type) == (30, 34)


def test_selection_fills_rare_types_first_and_takes_each_scenario_once():
    tags = {f"s{k}": ("common",) for k in range(10)}
    tags.update({"r0": ("rare", "common"), "r1": ("rare", "common"), "x": ()})
    selection = balanced(tags, ("common", "rare"), per_type=2, salt="t")
    assert selection.groups["rare"] == ["r0", "r1"]
    assert len(selection.groups["common"]) == 2 and not set(selection.groups["common"]) & {"r0", "r1"}
    assert selection.available == {"common": 12, "rare": 2} and selection.short == {}
    assert balanced(tags, ("common", "rare"), per_type=2, salt="t") == selection
    assert balanced(tags, ("common", "rare"), per_type=3, salt="t").short == {"rare": 1}


def test_building_twice_gives_the_same_hash_and_first_use_builds_by_name(tiny, known_tiny, tmp_path, monkeypatch):
    monkeypatch.setenv(ROOT_ENV, str(tmp_path / "root"))
    assert locate(TINY.name) == tmp_path / "root" / TINY.name
    out = tmp_path / "eval"
    result = CliRunner().invoke(
        app, ["eval", "--bench", TINY.name, "--planner", "log_replay", "--tracker", "lqr", "-j", "1", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert "not built yet" in result.output and "per scenario type" in result.output
    first, again = load_benchmark(tiny), load_benchmark(tmp_path / "root" / TINY.name)
    assert first.content_hash == again.content_hash
    assert (tiny / MANIFEST_FILE).read_text() == (again.folder / MANIFEST_FILE).read_text()
    assert not (tiny / "pool").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["bench"]["content_hash"] == first.content_hash
    assert summary["scenarios_given"] == first.num_scenarios


def test_the_benchmark_lists_balanced_types_and_reports_short_ones(tiny, known_tiny):
    bench = load_benchmark(tiny)
    assert list(bench.groups) == list(TINY.types)
    selected = bench.details["selection"]["selected"]
    assert all(n <= 1 for n in selected.values()) and sum(selected.values()) == bench.num_scenarios
    assert bench.details["selection"]["short"] == {t: 1 for t, n in selected.items() if n == 0}
    assert bench.definition["seed"] == TINY.seed


def test_eval_on_a_benchmark_scores_by_its_types(tiny, known_tiny, tmp_path):
    summary = evaluate(EvalConfig(data=str(tiny), planner="log_replay", tracker="lqr", bench=True), tmp_path)
    bench = load_benchmark(tiny)
    assert summary["scenarios_given"] == bench.num_scenarios == summary["scenarios_scored"]
    assert summary["by_type_rule"].startswith("benchmark")
    assert {t: e["count"] for t, e in summary["by_type"].items()} == {
        t: len(ids) for t, ids in bench.groups.items() if ids
    }
    assert summary["ci"]["score"][0] <= summary["score"] <= summary["ci"]["score"][1]


def test_a_built_benchmark_is_kept_not_rebuilt(tiny, known_tiny):
    shard = tiny / "scenarios" / "shard-00000.arrow"
    mtime = shard.stat().st_mtime_ns
    assert build_sumo(TINY, tiny).content_hash == load_benchmark(tiny).content_hash
    assert shard.stat().st_mtime_ns == mtime


def test_eval_refuses_a_tampered_benchmark(tiny, known_tiny, tmp_path):
    changed = tmp_path / "changed"
    shutil.copytree(tiny, changed)
    with (changed / "scenarios" / "shard-00000.arrow").open("ab") as f:
        f.write(b"\0")
    with pytest.raises(ReadError, match="changed since benchmark tiny-test was built"):
        evaluate(EvalConfig(data=str(changed), planner="log_replay", bench=True), tmp_path / "out")
    assert not (tmp_path / "out").exists()
    result = CliRunner().invoke(
        app, ["eval", "--bench", str(changed), "--planner", "log_replay", "--out", str(tmp_path / "cli")]
    )
    assert result.exit_code == 1 and "changed since" in result.output

    edited = tmp_path / "edited"
    shutil.copytree(tiny, edited)
    manifest = json.loads((edited / MANIFEST_FILE).read_text())
    dropped = next(t for t, ids in manifest["groups"].items() if ids)
    manifest["groups"][dropped] = []
    (edited / MANIFEST_FILE).write_text(json.dumps(manifest))
    with pytest.raises(ReadError, match="was edited"):
        load_benchmark(edited)

    missing = tmp_path / "missing"
    shutil.copytree(tiny, missing)
    (missing / "scenarios" / "shard-00000.arrow").unlink()
    with pytest.raises(ReadError, match="missing"):
        load_benchmark(missing)


def test_a_folder_holding_another_benchmark_is_refused(tiny, known_tiny, tmp_path):
    other = dataclasses.replace(TINY, per_type=2)
    with pytest.raises(ReadError, match="built otherwise"):
        build_sumo(other, tiny)


def _scene(scenario_id, source):
    scene = make_scenario(straight_road(), [AgentSpec(x=10, speed=10)], scenario_id=scenario_id, tags=("cruise",))
    return dataclasses.replace(scene, source=source)


def test_the_real_suite_lists_every_readable_scene_per_source(tmp_path):
    data = tmp_path / "data"
    (data / "a").mkdir(parents=True)
    (data / "b").mkdir()
    write_shard(data / "a" / "shard-00000.arrow", [_scene("a1", "womd"), _scene("a2", "womd")])
    write_shard(data / "b" / "shard-00000.arrow", [_scene("b1", "nuscenes")])
    (data / "README.md").write_text("not data")
    bench = build_real(data, tmp_path / "real")
    assert bench.groups == {"nuscenes": ["b1"], "womd": ["a1", "a2"]}
    assert bench.group_by == "source" and bench.details["unclaimed_files"] == 1
    summary = evaluate(EvalConfig(data=str(bench.folder), planner="log_replay", bench=True), tmp_path / "eval")
    assert {s: e["count"] for s, e in summary["by_source"].items()} == {"nuscenes": 1, "womd": 2}
    assert summary["by_type_rule"].startswith("tags") and summary["by_type"]["cruise"]["count"] == 3
    write_shard(data / "b" / "shard-00000.arrow", [_scene("b1", "nuscenes"), _scene("b2", "nuscenes")])
    with pytest.raises(ReadError, match="changed since benchmark real was built"):
        load_benchmark(bench.folder)

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.data.errors import ReadError
from gendrive.sim.compare import compare_runs
from gendrive.sim.metrics import CLS_METRICS
from gendrive.sim.results import write_rows

TYPES = ("changing_lane", "starting_left_turn")


def write_run(folder, scores, ids=None, planner="p", errors=()):
    """A result folder with one row per scenario: the given score (and as every metric), types alternating."""
    folder.mkdir(parents=True)
    ids = ids if ids is not None else [f"s{k:03d}" for k in range(len(scores))]
    rows = []
    for k, (scenario_id, score) in enumerate(zip(ids, scores, strict=True)):
        row = {"scenario_id": scenario_id, "source": "sumo", "path": "", "scenario_type": TYPES[k % 2]}
        if scenario_id in errors:
            row["error"] = "ValueError: failed"
        else:
            row.update({m: float(score) for m in CLS_METRICS}, score=float(score), error="")
        rows.append(row)
    write_rows(folder / "scenarios.csv", rows)
    (folder / "summary.json").write_text(json.dumps({"planner": planner, "config": {}}))
    return folder


def _base(n=120, seed=0):
    return np.random.default_rng(seed).uniform(0.3, 0.9, n)


def test_a_real_difference_is_significant(tmp_path):
    a = _base()
    b = a + 0.03 + np.random.default_rng(1).normal(0, 0.03, len(a))
    c = compare_runs(write_run(tmp_path / "a", a), write_run(tmp_path / "b", b, planner="q"))
    score = c.overall["score"]
    assert c.paired == 120 and c.planners == ("p", "q")
    assert score.significant and 0 < score.interval[0] < 0.03 < score.interval[1]
    assert score.difference == pytest.approx(np.mean(b - a))


def test_noise_alone_is_not_significant(tmp_path):
    a = _base()
    b = a + np.random.default_rng(2).normal(0, 0.03, len(a))
    score = compare_runs(write_run(tmp_path / "a", a), write_run(tmp_path / "b", b)).overall["score"]
    assert not score.significant and score.interval[0] < 0 < score.interval[1] and score.p_value > 0.05


def test_per_type_comparison_finds_the_type_that_changed(tmp_path):
    a = _base()
    b = a.copy()
    b[1::2] += 0.1  # starting_left_turn rows only
    c = compare_runs(write_run(tmp_path / "a", a), write_run(tmp_path / "b", b))
    assert c.by_type["starting_left_turn"]["score"].significant
    assert c.by_type["starting_left_turn"]["score"].count == 60
    assert not c.by_type["changing_lane"]["score"].significant


def test_scenarios_in_one_run_or_failed_in_one_are_counted_not_compared(tmp_path):
    ids = [f"s{k:03d}" for k in range(110)]
    a = write_run(tmp_path / "a", _base(100), ids=ids[:100], errors=("s050",))
    b = write_run(tmp_path / "b", _base(100), ids=ids[10:], errors=("s060", "s105"))
    c = compare_runs(a, b)
    assert len(c.only_a) == 10 and len(c.only_b) == 10 and c.only_a[0] == "s000"
    assert (c.errored_a, c.errored_b) == (1, 1) and c.paired == 88


def test_runs_with_no_common_scenario_are_refused(tmp_path):
    a = write_run(tmp_path / "a", _base(5), ids=list("abcde"))
    b = write_run(tmp_path / "b", _base(5), ids=list("vwxyz"))
    with pytest.raises(ValueError, match="no scenario in common"):
        compare_runs(a, b)
    result = CliRunner().invoke(app, ["compare", str(a), str(b)])
    assert result.exit_code == 1 and "no scenario in common" in result.output


def test_a_folder_without_results_is_named(tmp_path):
    a = write_run(tmp_path / "a", _base(5))
    (tmp_path / "empty").mkdir()
    with pytest.raises(ReadError, match=r"no scenarios\.csv"):
        compare_runs(a, tmp_path / "empty")


def test_cli_prints_the_verdict_and_writes_json(tmp_path):
    a = _base()
    a_dir, b_dir = write_run(tmp_path / "a", a), write_run(tmp_path / "b", a + 0.05)
    out = tmp_path / "cmp.json"
    result = CliRunner().invoke(app, ["compare", str(a_dir), str(b_dir), "--out", str(out), "--resamples", "2000"])
    assert result.exit_code == 0, result.output
    assert "score B - A = +0.0500 over 120 scenarios: significant at 95 %" in result.output
    saved = json.loads(out.read_text())
    assert saved["overall"]["score"]["significant"] and saved["bootstrap"]["resamples"] == 2000
    assert set(saved["by_type"]) == set(TYPES)


def test_runs_simulated_over_other_horizons_are_compared_with_a_warning(tmp_path):
    a = _base()
    a_dir, b_dir = write_run(tmp_path / "a", a), write_run(tmp_path / "b", a)
    (b_dir / "summary.json").write_text(json.dumps({"planner": "p", "config": {"eval": {"horizon_s": 8.0}}}))
    warnings = compare_runs(a_dir, b_dir).warnings
    assert any("run A is simulated to the scenario's end and run B 8 s" in w for w in warnings)
    assert not compare_runs(a_dir, write_run(tmp_path / "c", a)).warnings

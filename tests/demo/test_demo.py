"""`gendrive demo` end to end with tiny settings: every stage runs for real (SUMO, cache, training, closed loop,
preference data, scene evaluator, DDPO, the CLS-R evaluations with reactive IDM agents), then again (every stage
reused), then with another judge, then (in a copy) with filters that leave no pair to train an evaluator on."""

import json
import re
import shutil
import sqlite3
from contextlib import closing

import numpy as np
import pytest
from rich.console import Console
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.demo.config import DemoConfig, DemoPaths
from gendrive.demo.pipeline import REACTIVE_ROWS, build_stages, planner_runs, reactive_runs
from gendrive.demo.preferences import pick_views
from gendrive.demo.stages import StageRunner
from gendrive.demo.table1 import table1_rows
from gendrive.models.hub import pretrained_path
from gendrive.train.preference_store import PreferenceStore

TINY = ["--scenarios", "8", "--train-steps", "60", "--eval-scenarios", "2", "--samples", "2", "--cases", "1"]
# the evaluator and fine-tuning stages at tiny sizes: 3 scenes of 4 guided samples, 6 pairs each (every pair kept
# past the discrepancy filter: 60 training steps leave the samples of a scene close together), 2 evaluator steps,
# one DDPO step of 4 scenes
TINY_EVALUATOR = ["--anchors", "4", "--pref-scenes", "3", "--pairs", "6", "--min-discrepancy", "0"]
TINY_EVALUATOR += ["--reward-steps", "2", "--reward-batch", "4", "--pair-views", "2"]
TINY_EVALUATOR += ["--ddpo-steps", "1", "--ddpo-scenes", "4", "--ddpo-samples-per-context", "2"]
NEW_ROWS = ("published_multi_learned", "finetuned_single", "finetuned_multi")
#: the stages downstream of the judge
AFTER_JUDGE = ["prefs-judge", "pair-views", "reward", "eval-published_multi_learned", "ddpo"]
AFTER_JUDGE += ["eval-finetuned_single", "eval-finetuned_multi", "report"]


def table_row(report: str, label: str) -> list[str]:
    rows = re.findall(rf"<tr><td>{label}</td>(.*?)</tr>", report)
    assert len(rows) == 1, f"{label} has {len(rows)} rows in the score table"
    return re.findall(r"<td>(.*?)</td>", rows[0])


def timings(out):
    return json.loads((out / "timings.json").read_text())


@pytest.fixture(scope="module")
def demo_runs(tmp_path_factory):
    """The tiny demo run three times into one folder: fresh, again, and with the pdm judge."""
    out = tmp_path_factory.mktemp("demo") / "demo"
    args = ["demo", "--out", str(out), *TINY, *TINY_EVALUATOR, "--val-every", "30"]
    runs = {}
    for name, extra in (("first", []), ("again", []), ("pdm", ["--judge", "pdm"])):
        result = CliRunner().invoke(app, args + extra)
        assert result.exit_code == 0, result.output
        views = json.loads((out / "prefs" / "views" / "views.json").read_text())["views"]
        report = (out / "report.html").read_text()
        runs[name] = {"output": result.output, "timings": timings(out), "report": report, "views": views}
    # a copy of the finished folder in which the filters drop every pair as too alike: no evaluator can be trained
    dropped = out.with_name("dropped")
    shutil.copytree(out, dropped)
    result = CliRunner().invoke(
        app, ["demo", "--out", str(dropped), *TINY, *TINY_EVALUATOR, "--val-every", "30", "--min-discrepancy", "1000"]
    )
    assert result.exit_code == 0, result.output
    runs["dropped"] = {
        "output": result.output,
        "timings": timings(dropped),
        "report": (dropped / "report.html").read_text(),
    }
    return out, runs


@pytest.mark.slow
def test_tiny_demo_writes_a_report_whose_numbers_are_the_saved_summaries(demo_runs):
    out, runs = demo_runs
    report, first = runs["first"]["report"], runs["first"]["timings"]
    labels = [run.label for run in planner_runs(DemoConfig(samples=2))]
    assert set(NEW_ROWS) <= set(labels)
    for label in labels:
        summary = json.loads((out / "eval" / label / "summary.json").read_text())
        cells = table_row(runs["pdm"]["report"], label)
        assert cells[0] == f"{summary['scenarios_scored']} / {summary['scenarios_given']}" == "2 / 2"
        assert cells[1:4] == [f"{summary[k]:.3f}" for k in ("score", "collision", "progress")]
    config = json.loads((out / "eval" / "gendrive_multi" / "config.json").read_text())["eval"]
    assert config["samples"] == 2 and config["planner"] == "gendrive" and "select=pdm" in config["options"]

    names = [t["stage"] for t in first["stages"]]
    assert names[:2] == ["synth-train", "synth-eval"] and names[-1] == "report" and "train" in names
    assert names.index("cases") < names.index("anchors") < names.index("prefs-generate") < names.index("reward")
    assert names.index("reward") < names.index("ddpo") < names.index("eval-finetuned_single")
    assert names[-7:-1] == [f"eval-{label}_reactive" for label in REACTIVE_ROWS]  # the CLS-R stages, last
    assert all(t["seconds"] > 0 and not t["reused"] for t in first["stages"])
    assert all(f">{name}<" in report for name in names[:-1])  # the stage list with its timings
    assert all(f"] {name}" in runs["first"]["output"] for name in names)  # each stage announced as it runs

    rows = [json.loads(line) for line in (out / "train" / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows if "val/ego_ade" in r] == [30, 60]  # validated every 30 steps and at the end
    cases = len(list((out / "cases").glob("*.npz")))
    assert report.count("data:image/png;base64,") == 1 + cases + 2 * len(runs["first"]["views"]) >= 4

    rerun = runs["again"]["timings"]["stages"]
    assert all(t["reused"] for t in rerun[:-1]) and not rerun[-1]["reused"]
    assert np.allclose([t["seconds"] for t in rerun[:-1]], [t["seconds"] for t in first["stages"][:-1]])


@pytest.mark.slow
def test_the_evaluator_and_fine_tuning_stages_add_their_rows_and_judged_pictures(demo_runs):
    out, runs = demo_runs
    report = runs["first"]["report"]
    # by default the evaluator and the fine-tune start from the published checkpoint, not the demo's model
    published = DemoConfig().published
    learned = json.loads((out / "eval" / "published_multi_learned" / "config.json").read_text())["eval"]
    assert learned["samples"] == 2 and "select=learned" in learned["options"]
    assert f"evaluator={out / 'reward'}" in learned["options"] and learned["checkpoint"] == published
    with PreferenceStore.open(out / "prefs" / "scenes") as store:
        generated = store.meta("settings.generate")
    reward = json.loads((out / "reward" / "config.json").read_text())
    assert {generated["checkpoint"], reward["train"]["generator"]} <= {published, str(pretrained_path(published))}
    tuned = json.loads((out / "eval" / "finetuned_multi" / "config.json").read_text())["eval"]
    assert tuned["checkpoint"] == str(out / "ddpo") and f"evaluator={out / 'reward'}" in tuned["options"]
    single = json.loads((out / "eval" / "finetuned_single" / "config.json").read_text())["eval"]
    assert single["checkpoint"] == str(out / "ddpo") and single["samples"] == 1

    ddpo = json.loads((out / "ddpo" / "config.json").read_text())["ddpo"]
    assert (ddpo["steps"], ddpo["scenes_per_step"], ddpo["reward"]) == (1, 4, "learned")
    assert (ddpo["lr"], ddpo["regularizer_weight"]) == (1e-4, 0.3) and "sumo-small-v2" in ddpo["base"]
    assert list((out / "ddpo" / "checkpoints").iterdir())
    val = json.loads((out / "reward" / "val.json").read_text())
    assert val["step"] == 2 and val["pairs"]["train_pairs"] > 0
    reward = next(t for t in runs["first"]["timings"]["stages"] if t["stage"] == "reward")
    assert reward["detail"].startswith("2 steps on ") and "rules-judged pairs" in report

    views = runs["first"]["views"]
    assert len(views) == 2 and all(v["judge"] == "rules" and v["label"] in ("A", "B", "tie") for v in views)
    verdicts = {"A": "A is better", "B": "B is better", "tie": "A and B are equally good"}
    for i, view in enumerate(views, start=1):
        for side in "AB":
            assert f"Pair {i}, side {side}: scene {view['scene']}" in report
        assert f"judge rules: {verdicts[view['label']]}" in report
    assert "Table I layout" in report and "Gen-Drive (Multiple + Learned)" in report
    assert "Gen-Drive (Fine-tuned, Multiple)" in report and "0.851" in report  # the paper's figure next to ours
    assert "DDPO: 1 steps of m = 4 scenes" in report and "against the paper&#x27;s 1000" in report


@pytest.mark.slow
def test_changing_the_judge_reruns_only_the_stages_downstream_of_it(demo_runs):
    out, runs = demo_runs
    stages = runs["pdm"]["timings"]["stages"]
    rerun = [t["stage"] for t in stages if not t["reused"]]
    assert rerun == AFTER_JUDGE
    first = {t["stage"]: t for t in runs["first"]["timings"]["stages"]}
    for t in stages:
        if t["reused"]:
            assert t["seconds"] == first[t["stage"]]["seconds"]
    with closing(sqlite3.connect(out / "prefs" / "judged" / "prefs.sqlite")) as db:
        judges = {row[0] for row in db.execute("SELECT DISTINCT judge FROM labels")}
    with closing(sqlite3.connect(out / "prefs" / "pairs" / "prefs.sqlite")) as db:
        pairs_labels = db.execute("SELECT COUNT(*) FROM labels").fetchone()[0]
    assert judges == {"pdm"} and pairs_labels == 0  # the judge's copy of the store; the pairs' store unlabelled
    assert json.loads((out / "reward" / "val.json").read_text())["judge"] == "pdm"
    assert {v["judge"] for v in runs["pdm"]["views"]} == {"pdm"}
    assert "judge pdm:" in runs["pdm"]["report"] and "pdm-judged pairs" in runs["pdm"]["report"]


@pytest.mark.slow
def test_the_score_table_has_cls_r_columns_from_real_reactive_evaluations(demo_runs):
    out, runs = demo_runs
    report, config = runs["first"]["report"], DemoConfig(samples=2)
    assert "<th>CLS-R score</th><th>CLS-R collision</th><th>aggregation</th>" in report
    scores = {row["label"]: row["scores"] for row in json.loads((out / "scores.json").read_text())["rows"]}
    assert list(scores) == [run.label for run in planner_runs(config)]
    for label in REACTIVE_ROWS:
        nr = json.loads((out / "eval" / label / "summary.json").read_text())
        r = json.loads((out / "eval" / f"{label}_reactive" / "summary.json").read_text())
        # a real evaluation with reactive IDM agents, on the same held-out scenarios
        assert (r["agents"], r["aggregation"], nr["aggregation"]) == ("idm", "CLS-R", "CLS-NR")
        simulation = json.loads((out / "eval" / f"{label}_reactive" / "config.json").read_text())["simulation"]
        assert simulation["agents"] == "idm" and r["scenarios_scored"] == r["scenarios_given"] == 2
        ids = [(out / "eval" / x / "scenarios.csv").read_text().splitlines()[1:] for x in (label, f"{label}_reactive")]
        assert [i.split(",")[0] for i in ids[0]] == [i.split(",")[0] for i in ids[1]]
        cells = table_row(report, label)
        assert cells[1:4] == [f"{nr[k]:.3f}" for k in ("score", "collision", "progress")]
        assert cells[4:7] == [f"{r['score']:.3f}", f"{r['collision']:.3f}", "CLS-NR, CLS-R"]
        assert [(s["aggregation"], s["agents"]) for s in scores[label]] == [("CLS-NR", "log"), ("CLS-R", "idm")]
        assert [s["score"] for s in scores[label]] == [nr["score"], r["score"]]
        assert f"eval-{label}_reactive" in runs["first"]["output"]
    printed = runs["first"]["output"].split("closed-loop scores on 2 held-out scenarios")[-1]
    assert "CLS-R" in printed and f"{scores['pdm_closed'][1]['score']:.3f}" in printed  # the console table
    assert table_row(report, "gendrive_multi")[4:7] == ["–", "–", "CLS-NR"]  # not evaluated with reactive agents
    assert [s["aggregation"] for s in scores["gendrive_multi"]] == ["CLS-NR"]


def test_no_reactive_leaves_out_exactly_the_cls_r_stages_and_changes_no_other_stage(tmp_path):
    paths = DemoPaths(tmp_path)
    keys = {}
    for reactive in (True, False):
        runner = StageRunner(tmp_path, console=Console(quiet=True))
        keys[reactive] = {
            stage.name: runner.key(stage)
            for stage, _ in runner.plan(build_stages(DemoConfig(reactive=reactive), paths))
        }
    added = [name for name in keys[True] if name not in keys[False]]
    assert added == [f"eval-{label}_reactive" for label in REACTIVE_ROWS]
    assert all(keys[True][name] == key for name, key in keys[False].items())  # reused when the CLS-R stages are added
    runs = reactive_runs(DemoConfig())
    assert all(run.agents == "idm" and run.label == f"{label}_reactive" for label, run in runs.items())
    assert runs["published_single"].checkpoint and runs["gendrive_single"].samples == 1
    assert reactive_runs(DemoConfig(reactive=False)) == {} and "published_single" not in reactive_runs(
        DemoConfig(pretrained="", pref_model="trained")
    )


def test_pictured_pairs_are_decided_ones_of_distinct_scenes_first_then_ties():
    labels = [
        {"pair_id": 1, "scene_id": 0, "label": "tie"},
        {"pair_id": 2, "scene_id": 0, "label": "A"},
        {"pair_id": 3, "scene_id": 0, "label": "B"},
        {"pair_id": 4, "scene_id": 1, "label": "failed"},
        {"pair_id": 5, "scene_id": 1, "label": "B"},
    ]
    assert [x["pair_id"] for x in pick_views(labels, 2)] == [2, 5]
    assert [x["pair_id"] for x in pick_views(labels, 4)] == [2, 5, 3, 1]
    assert pick_views(labels, 0) == []


def test_table_one_base_rows_are_the_generator_the_evaluator_and_fine_tune_start_from(tmp_path):
    def rows(config):
        return table1_rows([{"label": r.label, "table1": r.table1} for r in planner_runs(config)])

    tuned = {"finetuned_single": "finetuned_single", "finetuned_multi": "finetuned_multi"}
    published = rows(DemoConfig())
    assert published == {
        "base_single": "published_single",
        "base_multi_pdm": "published_multi",
        "base_multi_learned": "published_multi_learned",
        **tuned,
        "pdm_closed": "pdm_closed",
        "idm": "idm",
        "constant_velocity": "constant_velocity",
        "log_replay": "log_replay",
    }
    trained = rows(DemoConfig(pref_model="trained"))
    assert [trained[k] for k in ("base_single", "base_multi_pdm", "base_multi_learned")] == [
        "gendrive_single",
        "gendrive_multi",
        "gendrive_multi_learned",
    ]
    assert "base_multi_pdm" not in rows(DemoConfig(select="medoid"))  # Table I's multiple row chooses by PDM
    assert "published_single" not in rows(DemoConfig(pretrained="", pref_model="trained")).values()
    with pytest.raises(ValueError, match="published checkpoint"):
        DemoConfig(pretrained="")
    with pytest.raises(ValueError, match="pref_model"):
        DemoConfig(pref_model="other")

    # from the published checkpoint, the preference and fine-tuning stages do not read the demo's training: a
    # changed training recipe redoes none of them; from the demo's model they all follow it
    paths = DemoPaths(tmp_path)
    second_half = ("prefs-generate", "reward", "ddpo", "eval-finetuned_single")
    for model, follows in (("published", False), ("trained", True)):
        keys = []
        for steps in (100, 200):
            runner = StageRunner(tmp_path, console=Console(quiet=True))
            stages = build_stages(DemoConfig(pref_model=model, train_steps=steps), paths)
            keys.append({stage.name: runner.key(stage) for stage, _ in runner.plan(stages)})
        assert keys[0]["train"] != keys[1]["train"]
        assert all((keys[0][name] != keys[1][name]) == follows for name in second_half)


def test_an_unknown_judge_or_judge_option_stops_the_demo_before_any_stage(tmp_path):
    for extra in (["--judge", "oracle"], ["--judge", "rules", "-O", "temperature=0"]):
        result = CliRunner().invoke(app, ["demo", "--out", str(tmp_path / "out"), *extra])
        assert result.exit_code == 1 and "error:" in result.output and "judge" in result.output
        assert not (tmp_path / "out").exists()
    # the preference stages start from the published checkpoint by default: leaving it out needs --pref-model trained
    result = CliRunner().invoke(app, ["demo", "--out", str(tmp_path / "out"), "--pretrained", ""])
    assert result.exit_code == 1 and "error:" in result.output and "published checkpoint" in result.output
    assert not (tmp_path / "out").exists()


def test_demo_learning_rate_decay_ego_weight_perturbation_and_average_reach_the_training_run(tmp_path):
    from gendrive.demo.config import DemoPaths
    from gendrive.demo.pipeline import train_args

    config = DemoConfig(lr=1e-3, lr_decay=0.5, lr_decay_every=300, ego_loss_weight=4.0, perturb=0.5, ema=0.999)
    args = train_args(DemoPaths(tmp_path), config)
    assert (args.lr, args.lr_decay, args.lr_decay_every) == (1e-3, 0.5, 300)
    assert (args.perturb, args.ema) == (0.5, 0.999)
    assert args.overrides == ("ego_loss_weight=4.0",)
    assert train_args(DemoPaths(tmp_path), DemoConfig(ego_loss_weight=1.0)).overrides == ()
    with pytest.raises(ValueError, match="lr_decay_every"):
        DemoConfig(lr_decay_every=0)
    with pytest.raises(ValueError, match="ddpo_samples_per_context"):
        DemoConfig(ddpo_scenes=30, ddpo_samples_per_context=4)


def test_vlm_judge_options_pass_through_and_its_answers_are_cached_outside_the_judged_store(tmp_path):
    from gendrive.demo.config import DemoPaths
    from gendrive.demo.preferences import judge_options

    paths = DemoPaths(tmp_path)
    config = DemoConfig(judge="vlm", judge_options=("base_url=http://127.0.0.1:9/v1", "model=m", "concurrency=4"))
    options = judge_options(config, paths)
    assert options == {
        "base_url": "http://127.0.0.1:9/v1",
        "model": "m",
        "concurrency": 4,
        "cache_dir": str((tmp_path / "prefs" / "vlm-cache").resolve()),
    }
    assert not str(paths.vlm_cache).startswith(str(paths.pref_judged))  # kept when the judge stage is redone
    assert judge_options(DemoConfig(judge_options=("tie_margin=0.1",)), paths) == {"tie_margin": 0.1}


@pytest.mark.slow
def test_with_no_decided_pair_the_evaluator_and_what_needs_it_are_skipped_and_the_demo_finishes(demo_runs):
    _, runs = demo_runs
    stages = {t["stage"]: t for t in runs["dropped"]["timings"]["stages"]}
    needs_evaluator = ["eval-published_multi_learned", "ddpo", "eval-finetuned_single", "eval-finetuned_multi"]
    assert stages["reward"]["skipped"] and "no scene evaluator" in stages["reward"]["detail"]
    assert "no labelled pairs" in stages["reward"]["detail"]
    assert all(stages[name]["skipped"] and "it reads " in stages[name]["detail"] for name in needs_evaluator)
    assert not any(stages[name]["skipped"] for name in ("prefs-pairs", "prefs-judge", "eval-gendrive_multi"))
    report = runs["dropped"]["report"]
    for label in NEW_ROWS:
        assert f"<tr><td>{label}</td>" not in report
    for label in ("gendrive_single", "gendrive_multi", "pdm_closed"):
        table_row(report, label)
    assert "no scene evaluator" in report and ">skipped<" in report
    printed = " ".join(runs["dropped"]["output"].split())  # rich wraps long lines
    assert "skipped: no scene evaluator" in printed and "ddpo: skipped: it reads reward" in printed

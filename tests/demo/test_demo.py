"""`gendrive demo` end to end with tiny settings: every stage runs for real (SUMO, cache, training, closed loop)."""

import json
import re

import numpy as np
import pytest
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.demo.config import DemoConfig
from gendrive.demo.pipeline import planner_runs

TINY = ["--scenarios", "8", "--train-steps", "5", "--eval-scenarios", "2", "--samples", "2", "--cases", "1"]


def table_row(report: str, label: str) -> list[str]:
    rows = re.findall(rf"<tr><td>{label}</td>(.*?)</tr>", report)
    assert len(rows) == 1, f"{label} has {len(rows)} rows in the score table"
    return re.findall(r"<td>(.*?)</td>", rows[0])


@pytest.mark.slow
def test_tiny_demo_writes_a_report_whose_numbers_are_the_saved_summaries(tmp_path):
    out = tmp_path / "demo"
    args = ["demo", "--out", str(out), *TINY, "--val-every", "3"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    report = (out / "report.html").read_text()
    labels = [run.label for run in planner_runs(DemoConfig(samples=2))]
    for label in labels:
        summary = json.loads((out / "eval" / label / "summary.json").read_text())
        cells = table_row(report, label)
        assert cells[0] == f"{summary['scenarios_scored']} / {summary['scenarios_given']}" == "2 / 2"
        assert cells[1:4] == [f"{summary[k]:.3f}" for k in ("score", "collision", "progress")]
    config = json.loads((out / "eval" / "gendrive_multi" / "config.json").read_text())["eval"]
    assert config["samples"] == 2 and config["planner"] == "gendrive" and "select=pdm" in config["options"]

    timings = json.loads((out / "timings.json").read_text())
    names = [t["stage"] for t in timings["stages"]]
    assert names[:2] == ["synth-train", "synth-eval"] and names[-1] == "report" and "train" in names
    assert all(t["seconds"] > 0 and not t["reused"] for t in timings["stages"])
    assert all(f">{name}<" in report for name in names[:-1])  # the stage list with its timings

    rows = [json.loads(line) for line in (out / "train" / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows if "val/ego_ade" in r] == [3, 5]  # validated every 3 steps and at the end
    assert report.count("data:image/png;base64,") == 1 + len(list((out / "cases").glob("*.npz"))) >= 2

    again = CliRunner().invoke(app, args)
    assert again.exit_code == 0, again.output
    rerun = json.loads((out / "timings.json").read_text())["stages"]
    assert all(t["reused"] for t in rerun[:-1]) and not rerun[-1]["reused"]
    assert np.allclose([t["seconds"] for t in rerun[:-1]], [t["seconds"] for t in timings["stages"][:-1]])


def test_demo_learning_rate_decay_and_ego_weight_reach_the_training_run(tmp_path):
    from gendrive.demo.config import DemoPaths
    from gendrive.demo.pipeline import train_args

    config = DemoConfig(lr=1e-3, lr_decay=0.5, lr_decay_every=300, ego_loss_weight=4.0)
    args = train_args(DemoPaths(tmp_path), config)
    assert (args.lr, args.lr_decay, args.lr_decay_every) == (1e-3, 0.5, 300)
    assert args.overrides == ("ego_loss_weight=4.0",)
    assert train_args(DemoPaths(tmp_path), DemoConfig(ego_loss_weight=1.0)).overrides == ()
    with pytest.raises(ValueError, match="lr_decay_every"):
        DemoConfig(lr_decay_every=0)

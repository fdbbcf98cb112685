import re

import numpy as np
import pytest

from gendrive.data import ReadError
from gendrive.report.curves import read_metrics, series, training_curves
from gendrive.report.html import Figure64, PlannerResult, ReportInputs, figure_png, report_html, score_table
from gendrive.sim.metrics import CLS_METRICS


def summary(score, scored=3, given=4):
    metrics = {m: 0.5 for m in CLS_METRICS}
    return {
        "scenarios_scored": scored,
        "scenarios_given": given,
        "score": score,
        "collision": 0.75,
        "progress": 0.625,
        **metrics,
    }


def test_score_table_has_a_row_per_planner_with_its_numbers():
    html = score_table(
        [PlannerResult("pdm_closed", "rules", summary(0.8125)), PlannerResult("gendrive", "ours", summary(None))]
    )
    rows = re.findall(r"<tr><td>(.*?)</tr>", html)
    assert len(rows) == 2 and rows[0].startswith("pdm_closed")
    assert "0.812" in rows[0] and "3 / 4" in rows[0] and "0.750" in rows[0] and "0.625" in rows[0]
    assert "–" in rows[1]  # no score: shown as missing, not as a number
    assert html.count("<th>") == 2 + 3 + len(CLS_METRICS) + 1


def test_reactive_runs_add_cls_r_columns_and_each_row_names_its_aggregations():
    reactive = summary(0.6875, scored=4) | {"collision": 0.5, "agents": "idm", "aggregation": "CLS-R"}
    html = score_table(
        [
            PlannerResult("pdm_closed", "rules", summary(0.8125) | {"aggregation": "CLS-NR"}, reactive),
            PlannerResult("gendrive_multi", "ours", summary(0.25)),
        ]
    )
    head = re.findall(r"<th>(.*?)</th>", html)
    assert head[:8] == [
        "planner",
        "scenarios",
        "score",
        "collision",
        "progress",
        "CLS-R score",
        "CLS-R collision",
        "aggregation",
    ]
    assert len(head) == 8 + len(CLS_METRICS) + 1
    first, second = (re.findall(r"<td>(.*?)</td>", row) for row in re.findall(r"<tr><td>.*?</tr>", html))
    assert first[2:8] == ["0.812", "0.750", "0.625", "0.688", "0.500", "CLS-NR, CLS-R (4 / 4)"]
    assert second[5:8] == ["–", "–", "CLS-NR"]  # no reactive run: no numbers; a summary without `aggregation` is CLS-NR
    assert "CLS-R" not in score_table([PlannerResult("idm", "IDM", summary(0.5))])


def test_the_page_is_self_contained_with_embedded_images():
    curves = training_curves([{"step": 10, "losses/denoise_smooth_l1": 2.0}, {"step": 20, "val/ego_ade": 1.5}])
    png = figure_png(curves)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    page = report_html(
        ReportInputs(
            title="t",
            command="gendrive demo --out x",
            planners=[PlannerResult("idm", "IDM", summary(0.5))],
            figures=[("Training", Figure64("curves", png))],
            timings=[{"stage": "train", "description": "d", "seconds": 12.5, "cpu_seconds": 11.0, "reused": False}],
            config={"demo": {"seed": 0}},
            notes=["a <b> note"],
        )
    )
    assert page.count("data:image/png;base64,") == 1
    assert not re.search(r'(src|href)="(?!data:)', page)  # nothing loaded from elsewhere
    assert "a &lt;b&gt; note" in page and "12.5" in page and "gendrive demo --out x" in page


def test_metrics_rows_are_read_and_bad_lines_named(tmp_path):
    path = tmp_path / "metrics.jsonl"
    path.write_text('{"step": 1, "losses/denoise_smooth_l1": 3.0}\n\n{"step": 2, "val/ade": 1.0}\n')
    rows = read_metrics(path)
    assert series(rows, "losses/denoise_smooth_l1") == ([1], [3.0]) and series(rows, "val/ade") == ([2], [1.0])
    path.write_text('{"step": 1}\n{"no_step": 2}\n')
    with pytest.raises(ReadError, match="line 2"):
        read_metrics(path)
    assert np.isfinite(len(series(rows, "missing")[0]))

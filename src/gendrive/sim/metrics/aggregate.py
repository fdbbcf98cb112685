"""nuPlan's closed-loop scores (CLS-NR, CLS-R) from the metric scores, and the paper's Table I columns.

From nuplan-devkit @e9241677, `nuplan/planning/script/config/simulation/metric_aggregator/
closed_loop_nonreactive_agents_weighted_average.yaml` and `nuplan/planning/metrics/aggregator/
weighted_average_metric_aggregator.py` (`_compute_scenario_score`): a scenario's score is the product of the
multiplier metrics times the weighted mean of the others (weights 5, 5, 4, 2); the benchmark score is the mean of
the scenario scores over all scenarios. The reactive challenge (CLS-R, agents driven by the IDM,
`gendrive.sim.agents`) aggregates the same metrics with the same weights (`closed_loop_reactive_agents_weighted_
average.yaml`, and `common/simulation_metric/simulation_closed_loop_reactive_agents.yaml` lists the same metrics as
the non-reactive file): only the agents the metrics score against differ.

Table I of the paper (Score, Collision, Progress) reports, over the scenarios, the mean scenario score, the mean
`no_ego_at_fault_collisions` score and the mean `ego_progress_along_expert_route` score (its progress ratio), which
are the columns of nuPlan's aggregated metric table that carry those names.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

MULTIPLIER_METRICS = (
    "no_ego_at_fault_collisions",
    "drivable_area_compliance",
    "ego_is_making_progress",
    "driving_direction_compliance",
)
WEIGHTED_METRICS = {
    "ego_progress_along_expert_route": 5.0,
    "time_to_collision_within_bound": 5.0,
    "speed_limit_compliance": 4.0,
    "ego_is_comfortable": 2.0,
}
CLS_METRICS = MULTIPLIER_METRICS + tuple(WEIGHTED_METRICS)
#: how the other agents move (`SimulationConfig.agents`) -> the name of the aggregation over such runs; SUMO's
#: agents are reactive too (same metrics and weights) but not the devkit's, hence a label of their own
AGGREGATIONS = {"log": "CLS-NR", "idm": "CLS-R", "sumo": "CLS-R (SUMO)"}
#: paper column -> nuPlan metric whose mean it is
TABLE_COLUMNS = {"collision": "no_ego_at_fault_collisions", "progress": "ego_progress_along_expert_route"}


def scenario_score(scores: Mapping[str, float]) -> float:
    """CLS-NR (or CLS-R) score of one scenario from its metric scores (metric name -> score in [0, 1])."""
    missing = [m for m in CLS_METRICS if m not in scores]
    if missing:
        raise KeyError(f"scenario score needs metrics {missing}")
    factor = float(np.prod([scores[m] for m in MULTIPLIER_METRICS]))
    weights = np.array(list(WEIGHTED_METRICS.values()))
    values = np.array([scores[m] for m in WEIGHTED_METRICS])
    return factor * float(weights @ values / weights.sum())


def summarize(rows: Sequence[Mapping[str, float]]) -> dict[str, float | None]:
    """Benchmark figures over scored scenarios: `score`, `collision`, `progress` and the mean of every metric."""
    if not rows:
        return {"score": None, **{k: None for k in TABLE_COLUMNS}, **{m: None for m in CLS_METRICS}}
    out: dict[str, float | None] = {"score": float(np.mean([r["score"] for r in rows]))}
    for column, metric in TABLE_COLUMNS.items():
        out[column] = float(np.mean([r[metric] for r in rows]))
    for metric in CLS_METRICS:
        out[metric] = float(np.mean([r[metric] for r in rows]))
    return out

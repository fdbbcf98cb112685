"""ego_is_comfortable (weight 2): accelerations, jerks and yaw rates stay within nuPlan's comfort bounds.

After nuplan-devkit @e9241677, `nuplan/planning/metrics/evaluation_metrics/common/ego_is_comfortable.py`: 1 when
all six signals stay within their bounds over the whole simulation, else 0. The signals, their extraction and the
bounds (with their devkit sources) are documented in `gendrive.control.comfort`, shared with the planners.
"""

from __future__ import annotations

import numpy as np

from gendrive.control.comfort import comfort_signals, within_bounds
from gendrive.sim.metrics.base import Metric, MetricContext, MetricResult, register_metric


class EgoIsComfortable(Metric):
    name = "ego_is_comfortable"

    def compute(self, context: MetricContext) -> MetricResult:
        signals = comfort_signals(context.history.ego, context.scenario.dt)
        inside = within_bounds(signals)
        return MetricResult(
            score=float(all(bool(v) for v in inside.values())),
            details={
                **{f"{k}_within_bounds": bool(v) for k, v in inside.items()},
                **{f"max_abs_{k}": float(np.abs(v).max()) for k, v in signals.items()},
            },
        )


register_metric(EgoIsComfortable())

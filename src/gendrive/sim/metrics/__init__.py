"""nuPlan's closed-loop metrics (CLS-NR, CLS-R), one module per family, registered by name; `aggregate` scores them."""

from gendrive.data.map_index import MapError, MapIndex
from gendrive.sim.metrics import (  # noqa: F401  (register the metrics)
    collision,
    comfort,
    drivable_area,
    driving_direction,
    progress,
    speed_limit,
    ttc,
)
from gendrive.sim.metrics.aggregate import AGGREGATIONS, CLS_METRICS, TABLE_COLUMNS, scenario_score, summarize
from gendrive.sim.metrics.base import (
    Metric,
    MetricContext,
    MetricResult,
    available_metrics,
    get_metric,
    register_metric,
    run_metrics,
)

__all__ = [
    "AGGREGATIONS",
    "CLS_METRICS",
    "TABLE_COLUMNS",
    "MapError",
    "MapIndex",
    "Metric",
    "MetricContext",
    "MetricResult",
    "available_metrics",
    "get_metric",
    "register_metric",
    "run_metrics",
    "scenario_score",
    "summarize",
]

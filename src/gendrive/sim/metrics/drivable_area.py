"""drivable_area_compliance: the ego never leaves the drivable area by 0.3 m or more (a multiplier).

After nuplan-devkit @e9241677, `nuplan/planning/metrics/evaluation_metrics/common/drivable_area_compliance.py`
(`DrivableAreaComplianceStatistics`, `max_violation_threshold: 0.3` in its yaml): the score is 0 when, at some
step, a footprint corner lies outside every lane and the drivable area and is at least 0.3 m from both the lanes
under the ego centre and the nearest drivable area. nuPlan's lanes lie inside its drivable layer, so this is the
corner's distance to the union of drivable areas and lanes (`MapIndex.drivable`) being >= 0.3 m; on maps whose
oriented road edges decide off-road (Waymo, `gendrive.data.off_road`), the corner's signed distance to the nearest
road edge being >= 0.3 m (`MapIndex.off_road_distance`).
"""

from __future__ import annotations

import numpy as np

from gendrive.data.map_index import MapIndex
from gendrive.sim.metrics.base import Metric, MetricContext, MetricResult, register_metric

MAX_VIOLATION_DISTANCE = 0.3  # [m]


def corner_distance_off_road(index: MapIndex, corners: np.ndarray) -> np.ndarray:
    """(..., 4) distance [m] of footprint corners (..., 4, 2) from the drivable area (0 inside), any batch shape."""
    corners = np.asarray(corners, np.float64)
    return index.off_road_distance(corners.reshape(-1, 2)).reshape(corners.shape[:-1])


class DrivableAreaCompliance(Metric):
    name = "drivable_area_compliance"

    def compute(self, context: MetricContext) -> MetricResult:
        distance = corner_distance_off_road(context.map_index, context.ego_corners)
        far = distance >= MAX_VIOLATION_DISTANCE
        return MetricResult(
            score=float(not far.any()),
            details={
                "max_corner_distance_off_road": float(distance.max()),
                "steps_with_corner_off_road": int((distance > 0).any(axis=-1).sum()),
            },
        )


register_metric(DrivableAreaCompliance())

"""The obvious failures of a generated scene (§III-D, the second filter): the ego's box hits another agent's box,
or leaves the road. Both are computed for all S samples of a scene at once, at the T_f generated steps.

* Collision: the ego's box (its logged length and width at t) overlaps the box of a real generated agent at some
  future step (`gendrive.geometry.boxes`, separating axes; touching counts). Agents whose box already overlaps the
  ego's at t are left out: such overlaps are annotation artefacts, not generated behaviour (as in
  `gendrive.train.scene_metrics`).
* Off-road: a corner of the ego's box lies `MAX_VIOLATION_DISTANCE` (0.3 m, nuPlan's drivable-area threshold) or
  more off the road at some future step, by the project's one off-road rule (`MapIndex.off_road_distance`: road
  edges on Waymo maps, drivable polygons elsewhere; the `drivable_area_compliance` metric's corner test).
"""

from __future__ import annotations

import numpy as np

from gendrive.data.map_index import MapIndex
from gendrive.features.frames import to_global
from gendrive.features.spec import FutureFeature
from gendrive.geometry.boxes import box_corners, boxes_overlap
from gendrive.prefs.scene import GeneratedScene
from gendrive.sim.metrics.drivable_area import MAX_VIOLATION_DISTANCE, corner_distance_off_road


def ego_collides(scene: GeneratedScene) -> np.ndarray:
    """(S,) bool: the ego's box overlaps a real generated agent's box at some future step (module docstring)."""
    corners = scene.boxes()  # (S, N_a, T_f, 4, 2)
    current = scene.current
    size = scene.sizes
    now = box_corners(current[:, 0], current[:, 1], current[:, FutureFeature.HEADING], size[:, 0], size[:, 1])
    apart_at_t = ~boxes_overlap(now[:1], now[1:])  # (N_a - 1,)
    others = scene.agent_valid[1:] & apart_at_t
    hit = boxes_overlap(corners[:, :1], corners[:, 1:])  # (S, N_a - 1, T_f)
    return (hit & others[None, :, None]).any(axis=(1, 2))


def ego_off_road(scene: GeneratedScene, index: MapIndex) -> np.ndarray:
    """(S,) bool: a corner of the ego's box is 0.3 m or more off the road at some future step."""
    corners = to_global(scene.boxes()[:, 0], scene.frame)  # (S, T_f, 4, 2)
    return (corner_distance_off_road(index, corners) >= MAX_VIOLATION_DISTANCE).any(axis=(1, 2))

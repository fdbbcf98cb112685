"""PDM-Closed's scoring stage: the PDM score of every simulated proposal.

After tuplan_garage @b51d5d04, `pdm_planner/scoring/pdm_scorer.py` (`PDMScorer`, "re-implements nuPlan's
closed-loop metrics"): the score is the product of the multiplicative metrics (no at-fault collision, drivable
area compliance, driving direction compliance) times the weighted mean of progress (weight 5), time to collision
(5) and comfort (2). Where the reference re-implements a nuPlan metric, the metric's own kernels are used here:

* ego areas (`_calculate_ego_area`): in several lanes (more than one lane polygon holds a corner and none holds all
  four), off the drivable area (a corner in no lane and no drivable polygon; on Waymo maps, on the off-road side
  of the nearest road edge: `MapIndex.on_drivable`), in oncoming traffic (the centre in no lane of the route's
  roadblocks; never when the map holds no route lane);
* no at-fault collision: nuPlan's classification (`gendrive.geometry.collision`), lateral collisions at fault when
  the ego is in several lanes or off the drivable area; an at-fault collision gives 0 with a vehicle, pedestrian or
  cyclist and 0.5 with anything else (the reference's rule);
* drivable area compliance: 0 when some step is off the drivable area;
* driving direction compliance: the largest distance driven in one stretch of oncoming traffic, 1 below 2 m, 0.5
  below 6 m, else 0;
* progress: the centre's advance along the centreline (>= 0), divided by the best proposal's among those with a
  non-zero multiplier when that exceeds 0.1 m (else 1, or 0 with a zero multiplier);
* time to collision: nuPlan's projection (`gendrive.geometry.ttc`, 0.1 .. 0.9 s ahead; the reference approximates
  it with 0, 0.3, 0.6 and 0.9 s projections): 1 when it stays above 0.95 s over the horizon, else 0;
* comfort: nuPlan's six comfort bounds on the simulated states (`gendrive.control.comfort`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gendrive.control.comfort import comfort_signals, within_bounds
from gendrive.control.state import EgoState
from gendrive.data.map_index import MapIndex
from gendrive.data.scenario import AgentType
from gendrive.geometry.collision import find_first_collisions
from gendrive.geometry.ttc import LEAST_MIN_TTC, time_to_collision
from gendrive.planning.forecast import AgentForecast
from gendrive.planning.path import Path

WEIGHTS = {"progress": 5.0, "ttc": 5.0, "comfort": 2.0}  # WEIGHTED_METRICS_WEIGHTS
DRIVING_DIRECTION_COMPLIANCE_THRESHOLD = 2.0  # [m]
DRIVING_DIRECTION_VIOLATION_THRESHOLD = 6.0  # [m]
PROGRESS_DISTANCE_THRESHOLD = 0.1  # [m]
#: TTC is only compared with 0.95 s: projecting 1 s ahead gives the same verdict as nuPlan's 3 s
TTC_HORIZON = 1.0  # [s]
#: an at-fault collision with one of these scores 0, with anything else 0.5 (the reference's AGENT_TYPES)
AGENT_TYPES = (AgentType.VEHICLE, AgentType.PEDESTRIAN, AgentType.CYCLIST)


@dataclass(frozen=True, eq=False)
class EgoAreas:
    """Where the simulated ego is, per proposal and step; arrays (B, N) bool.

    Attributes:
        multiple_lanes: corners in more than one lane and no lane holding all four.
        non_drivable: a corner outside the drivable area.
        oncoming: the centre outside the lanes of the route's roadblocks.
        intersection: the rear axle in an intersection.
    """

    multiple_lanes: np.ndarray
    non_drivable: np.ndarray
    oncoming: np.ndarray
    intersection: np.ndarray


@dataclass(frozen=True, eq=False)
class ProposalScores:
    """Per-proposal metrics, each (B,).

    Attributes:
        total: the PDM score.
        no_collision, drivable_area, driving_direction: multiplicative metrics.
        progress, ttc, comfort: weighted metrics (progress normalised).
        progress_m: raw progress [m].
        collision_step: step of the first at-fault collision (inf without).
        ttc_step: first step with a time to collision within the bound (inf without).
    """

    total: np.ndarray
    no_collision: np.ndarray
    drivable_area: np.ndarray
    driving_direction: np.ndarray
    progress: np.ndarray
    ttc: np.ndarray
    comfort: np.ndarray
    progress_m: np.ndarray
    collision_step: np.ndarray
    ttc_step: np.ndarray

    def best(self) -> int:
        return int(np.argmax(self.total))


def route_lane_mask(index: MapIndex, lane_indices: np.ndarray) -> np.ndarray:
    """(E,) bool over the indexed lanes: the lanes of the roadblocks holding the given `RoadMap` lanes (the
    reference's `route_lane_dict` holds every lane of the route's roadblocks)."""
    local = index.local(np.unique(lane_indices[lane_indices >= 0]))
    return np.isin(index.roadblock, index.roadblock[local[local >= 0]])


def ego_areas(index: MapIndex, on_route: np.ndarray, corners: np.ndarray, rear: np.ndarray) -> EgoAreas:
    """The areas of footprints corners (B, N, 4, 2) with rear axles (B, N, 2) (see `EgoAreas`)."""
    num_b, num_n = corners.shape[:2]
    centers = corners.mean(axis=-2)
    points = np.concatenate([corners, centers[:, :, None]], axis=2).reshape(-1, 2)  # (B N 5, 2): 4 corners, centre
    point, lane = index.lanes.containing(points)
    step, slot = point // 5, point % 5
    corner = slot < 4
    # corners per (step, lane): a lane holding all four makes the step single-lane
    key = step[corner] * max(len(index.lane_ids), 1) + lane[corner]
    pairs, count = np.unique(key, return_counts=True)
    pair_step = pairs // max(len(index.lane_ids), 1)
    lanes_touched = np.bincount(pair_step, minlength=num_b * num_n)
    single = np.zeros(num_b * num_n, dtype=bool)
    single[pair_step[count == 4]] = True
    covered = np.zeros(len(points), dtype=bool)
    if index.road_edges is None:
        covered[point] = True  # lanes lie in the drivable area: only the points outside every lane are looked up
    # (buffered Waymo centerlines may overhang a road edge: there the edges alone decide)
    outside = np.flatnonzero(~covered)
    covered[outside[index.on_drivable(points[outside])]] = True
    off = ~covered.reshape(num_b * num_n, 5)[:, :4]
    center_on_route = np.zeros(num_b * num_n, dtype=bool)
    center_on_route[step[~corner & on_route[lane]]] = True
    inter = np.zeros(num_b * num_n, dtype=bool)
    inter[index.intersections.containing(rear.reshape(-1, 2))[0]] = True
    shape = (num_b, num_n)
    return EgoAreas(
        multiple_lanes=((lanes_touched > 1) & ~single).reshape(shape),
        non_drivable=off.any(axis=-1).reshape(shape),
        oncoming=(~center_on_route & on_route.any()).reshape(shape),  # no route lane on the map: cannot tell
        intersection=inter.reshape(shape),
    )


def driving_direction_compliance(centers: np.ndarray, oncoming: np.ndarray) -> np.ndarray:
    """(B,) 1, 0.5 or 0 from the longest distance driven in one stretch of oncoming traffic.

    Args:
        centers: (B, N, 2) [m].
        oncoming: (B, N) bool.
    """
    step = np.zeros(oncoming.shape)
    step[:, 1:] = np.linalg.norm(np.diff(centers, axis=1), axis=-1)
    step = np.where(oncoming, step, 0.0)
    total = np.cumsum(step, axis=1)
    stretch_start = np.maximum.accumulate(np.where(oncoming, 0.0, total), axis=1)  # total at the last non-oncoming
    worst = (total - stretch_start).max(axis=1)
    return np.where(
        worst < DRIVING_DIRECTION_COMPLIANCE_THRESHOLD,
        1.0,
        np.where(worst < DRIVING_DIRECTION_VIOLATION_THRESHOLD, 0.5, 0.0),
    )


def aggregate(multiplicative: np.ndarray, progress_m: np.ndarray, ttc: np.ndarray, comfort: np.ndarray):
    """The PDM score (`PDMScorer._aggregate_scores`).

    Args:
        multiplicative: (B,) product of the multiplicative metrics.
        progress_m: (B,) raw progress [m]; ttc, comfort: (B,) in {0, 1}.

    Returns:
        (total (B,), normalised progress (B,)).
    """
    raw = progress_m * multiplicative
    best = raw.max()
    progress = raw / best if best > PROGRESS_DISTANCE_THRESHOLD else np.where(multiplicative == 0.0, 0.0, 1.0)
    weighted = (WEIGHTS["progress"] * progress + WEIGHTS["ttc"] * ttc + WEIGHTS["comfort"] * comfort) / sum(
        WEIGHTS.values()
    )
    return multiplicative * weighted, progress


class ProposalScorer:
    """See the module docstring.

    Args:
        index: the scenario's map.
        dt: step of the simulated states [s].
    """

    def __init__(self, index: MapIndex, dt: float) -> None:
        self.index, self.dt = index, dt

    def score(
        self, simulated: EgoState, forecast: AgentForecast, centerline: Path, on_route: np.ndarray
    ) -> ProposalScores:
        """Score B simulated proposals.

        Args:
            simulated: states with arrays (B, N), from now on every `dt`.
            forecast: the agents (at least N steps).
            centerline: the progress reference.
            on_route: (E,) bool over the indexed lanes, the lanes of the route's roadblocks.
        """
        num_b, num_n = simulated.shape
        corners = simulated.corners()  # (B, N, 4, 2)
        rear = np.stack([simulated.x, simulated.y], axis=-1)
        centers = np.stack([simulated.center_x, simulated.center_y], axis=-1)
        areas = ego_areas(self.index, on_route, corners, rear)
        # 1. multiplicative metrics
        agent_pose = forecast.pose()[:, :num_n]
        agent_speed = np.broadcast_to(forecast.speed[:, None], agent_pose.shape[:2])
        collisions = find_first_collisions(
            ego_corners=corners,
            ego_rear_axle=np.concatenate([rear, simulated.heading[..., None]], axis=-1),
            ego_speed=simulated.speed,
            agent_pose=agent_pose,
            agent_size=np.stack([forecast.length, forecast.width], axis=-1),
            agent_speed=agent_speed,
            agent_valid=np.ones(agent_pose.shape[:2], dtype=bool),
            agent_static=forecast.static,
            lateral_at_fault=areas.multiple_lanes | areas.non_drivable,
        )
        penalty = np.where(np.isin(forecast.types, AGENT_TYPES), 0.0, 0.5)
        no_collision = np.where(collisions.at_fault, penalty[None], 1.0).min(axis=1, initial=1.0)
        collision_step = np.where(collisions.at_fault, collisions.step, np.inf).min(axis=1, initial=np.inf)
        drivable_area = np.where(areas.non_drivable.any(axis=1), 0.0, 1.0)
        driving_direction = driving_direction_compliance(centers, areas.oncoming)
        multiplicative = no_collision * drivable_area * driving_direction
        # 2. weighted metrics
        s, _ = centerline.project(centers[:, [0, -1]])
        progress_m = np.maximum(s[:, 1] - s[:, 0], 0.0)
        collided_from = np.where(collisions.step >= 0, collisions.step, num_n)  # (B, A)
        at_fault_step = np.zeros((num_b, num_n), dtype=bool)
        b, a = np.nonzero(collisions.at_fault)
        at_fault_step[b, collisions.step[b, a]] = True
        ttc = time_to_collision(
            ego_center=np.concatenate([centers, simulated.heading[..., None]], axis=-1),
            ego_rear_axle=np.concatenate([rear, simulated.heading[..., None]], axis=-1),
            ego_speed=simulated.speed,
            ego_size=(simulated.vehicle.length, simulated.vehicle.width),
            agent_pose=agent_pose,
            agent_size=np.stack([forecast.length, forecast.width], axis=-1),
            agent_speed=agent_speed,
            considered=np.arange(num_n)[None, None] < collided_from[..., None],
            wide_view=areas.multiple_lanes | areas.non_drivable | areas.intersection,
            at_fault_step=at_fault_step,
            horizon=TTC_HORIZON,
        )
        within = ttc <= LEAST_MIN_TTC
        ttc_ok = np.where(within.any(axis=1), 0.0, 1.0)
        ttc_step = np.where(within.any(axis=1), np.argmax(within, axis=1), np.inf)
        inside = within_bounds(comfort_signals(simulated, self.dt))
        comfort = np.all(np.stack(list(inside.values())), axis=0).astype(np.float64)
        total, progress = aggregate(multiplicative, progress_m, ttc_ok, comfort)
        return ProposalScores(
            total=total,
            no_collision=no_collision,
            drivable_area=drivable_area,
            driving_direction=driving_direction,
            progress=progress,
            ttc=ttc_ok,
            comfort=comfort,
            progress_m=progress_m,
            collision_step=collision_step,
            ttc_step=ttc_step,
        )

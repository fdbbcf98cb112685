"""The Intelligent Driver Model (Treiber, Hennecke & Helbing 2000) and its rollout along paths, batched over policies.

The equation and its forward-Euler integration follow nuplan-devkit @e9241677,
`nuplan/planning/simulation/observation/idm/idm_policy.py` (`IDMPolicy.idm_model`,
`solve_forward_euler_idm_policy`) and tuplan_garage @b51d5d04, `pdm_planner/proposal/batch_idm_policy.py`
(`BatchIDMPolicy.propagate`): each step, s+ = s + dt v and v+ = max(0, v + dt clip(a, -b, a_max)), with a the IDM
acceleration towards the nearest obstacle ahead (`gendrive.planning.obstacles`).

The rollout is a recurrence over time: it runs in a numba-compiled kernel, one policy after the other, with the
leader search over obstacles inside (a numpy loop over 80 steps cost more in call overhead than the arithmetic).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from gendrive.planning.obstacles import PathObstacles


@dataclass(frozen=True)
class IDMConfig:
    """IDM parameters (defaults: nuPlan's `idm_planner.yaml`).

    Attributes:
        fallback_target_velocity: desired speed where the speed limit is unknown [m/s] (nuPlan: 10).
        min_gap_to_lead_agent: s0, minimum gap to the leader [m] (1.0).
        headway_time: T, desired time headway [s] (1.5).
        accel_max: a, maximum acceleration [m/s^2] (1.0).
        decel_max: b, comfortable (and maximum) deceleration, positive [m/s^2] (3.0).
        acceleration_exponent: delta of the free-road term (nuPlan: 4; tuplan_garage's BatchIDMPolicy: 10).
    """

    fallback_target_velocity: float = 10.0
    min_gap_to_lead_agent: float = 1.0
    headway_time: float = 1.5
    accel_max: float = 1.0
    decel_max: float = 3.0
    acceleration_exponent: float = 4.0

    def as_array(self) -> np.ndarray:
        """(5,) s0, T, a, b, delta, the order the kernel reads."""
        return np.array(
            [
                self.min_gap_to_lead_agent,
                self.headway_time,
                self.accel_max,
                self.decel_max,
                self.acceleration_exponent,
            ]
        )


@numba.njit(cache=True)
def idm_acceleration(
    v: float,
    v_target: float,
    gap: float,
    v_lead: float,
    min_gap: float,
    headway: float,
    accel_max: float,
    decel_max: float,
    exponent: float,
) -> float:
    """The IDM acceleration (Treiber et al. 2000, Eq. (1)-(2); nuPlan's `idm_model`), clipped to [-b, a]:

        s* = s0 + v T + v (v - v_lead) / (2 sqrt(a b))
        dv/dt = a (1 - (v / v0)^delta - (s* / max(gap, s0))^2)

    Scalars inside the rollout kernel; arrays of one shape (or broadcastable) when called from numpy code, e.g.
    every reactive agent of a simulation step at once (`gendrive.sim.agents`). An infinite gap is free road.

    Args:
        v: speed [m/s]; v_target: desired speed v0 [m/s] (> 0).
        gap: bumper-to-bumper distance to the leader [m]; v_lead: the leader's speed along the path [m/s].
        min_gap, headway, accel_max, decel_max, exponent: s0 [m], T [s], a, b [m/s^2], delta.

    Returns:
        acceleration [m/s^2] (of the arguments' shape).
    """
    s_star = min_gap + v * headway + v * (v - v_lead) / (2.0 * math.sqrt(accel_max * decel_max))
    s_alpha = np.maximum(gap, min_gap)
    accel = accel_max * (1.0 - (v / v_target) ** exponent - (s_star / s_alpha) ** 2)
    return np.minimum(np.maximum(accel, -decel_max), accel_max)


@numba.njit(cache=True)
def idm_euler_step(s, v, accel, dt):
    """One forward-Euler step of the IDM state (nuPlan's `solve_forward_euler_idm_policy`, the speed kept >= 0 as
    `IDMAgent.propagate` does): s+ = s + dt v, v+ = max(0, v + dt accel). Scalars or arrays, like `idm_acceleration`.

    Returns:
        (s+, v+): progress [m] and speed [m/s].
    """
    return s + dt * v, np.maximum(0.0, v + dt * accel)


@numba.njit(cache=True)
def _rollout(
    s0,
    v0,
    path_of,
    fraction,
    limit_s,
    limit_v,
    fallback,
    params,
    obs_near,
    obs_center,
    obs_speed,
    obs_block,
    end,
    front,
    dt,
    s_out,
    v_out,
):
    num_b, num_k = s_out.shape
    num_l = obs_near.shape[1]
    for b in range(num_b):
        p = path_of[b]
        s, v = s0[b], v0[b]
        s_out[b, 0], v_out[b, 0] = s, v
        for k in range(1, num_k):
            nose = s + front
            gap, v_lead = end[p] - nose, 0.0  # free road: the path's end
            for ell in range(num_l):
                if obs_block[p, ell, k] and obs_center[p, ell, k] > s:
                    g = obs_near[p, ell, k] - nose
                    if g < gap:
                        gap, v_lead = g, obs_speed[p, ell, k]
            seg = np.searchsorted(limit_s[p], nose, side="right") - 1
            seg = min(max(seg, 0), limit_s.shape[1] - 1)
            limit = limit_v[p, seg]
            v_target = max(fraction[b] * (limit if limit == limit else fallback), 0.1)  # NaN: unknown limit
            accel = idm_acceleration(v, v_target, gap, v_lead, params[0], params[1], params[2], params[3], params[4])
            s, v = idm_euler_step(s, v, accel, dt)
            s_out[b, k], v_out[b, k] = s, v


@dataclass(frozen=True)
class IDMRollout:
    """B rollouts over K + 1 steps.

    Attributes:
        progress: (B, K + 1) rear-axle arc length along each rollout's path [m].
        speed: (B, K + 1) [m/s].
    """

    progress: np.ndarray
    speed: np.ndarray


def idm_rollout(
    s0: np.ndarray,
    v0: np.ndarray,
    path_of: np.ndarray,
    fraction: np.ndarray,
    speed_limits: tuple[np.ndarray, np.ndarray],
    obstacles: PathObstacles,
    config: IDMConfig,
    front_length: float,
    dt: float,
) -> IDMRollout:
    """Integrate B IDM policies along their paths for K steps.

    Args:
        s0: (B,) initial rear-axle arc length on each policy's path [m].
        v0: (B,) initial speed [m/s].
        path_of: (B,) index of each policy's path in `obstacles`.
        fraction: (B,) desired speed as a fraction of the speed limit (1 for plain IDM).
        speed_limits: vertex arc lengths (P, M) [m] and speed limits (P, M) [m/s] (NaN unknown) of the paths.
        obstacles: what the paths hold over K + 1 steps.
        config: the IDM parameters.
        front_length: rear axle to front bumper [m] (gaps are measured from the bumper).
        dt: step [s].
    """
    num_b, num_k = len(s0), obstacles.near.shape[-1]
    s_out, v_out = np.empty((num_b, num_k)), np.empty((num_b, num_k))
    _rollout(
        np.asarray(s0, np.float64),
        np.asarray(v0, np.float64),
        np.asarray(path_of, np.int64),
        np.asarray(fraction, np.float64),
        np.ascontiguousarray(speed_limits[0], np.float64),
        np.ascontiguousarray(speed_limits[1], np.float64),
        float(config.fallback_target_velocity),
        config.as_array(),
        obstacles.near,
        obstacles.center,
        obstacles.speed,
        obstacles.blocking,
        np.asarray(obstacles.end, np.float64),
        float(front_length),
        float(dt),
        s_out,
        v_out,
    )
    return IDMRollout(progress=s_out, speed=v_out)

"""Reactive agents: every vehicle follows its logged path at a speed set by the IDM, reacting to what is ahead.

After nuplan-devkit @e9241677, `nuplan/planning/simulation/observation/idm_agents.py` (`IDMAgents`),
`observation/idm/idm_agent_manager.py` (`IDMAgentManager.propagate_agents`), `idm/idm_agent.py` (`IDMAgent`),
`idm/idm_policy.py` (`IDMPolicy`) and the parameters of `script/config/simulation/observation/
idm_agents_observation.yaml` (`IDMAgentsConfig`), the observation of nuPlan's reactive challenge (CLS-R):

* which agents: vehicles are IDM agents; every other agent (pedestrians, cyclists, static objects) replays its log
  open loop and is an obstacle to them (the devkit's `open_loop_detections_types`: pedestrians and static objects;
  it drops bicycles, which replay here);
* each IDM agent starts from its logged state at the simulation's first step (the devkit's `initial_tracked_objects`,
  speed = norm of the logged velocity); one that appears later in the log enters at its logged state when it appears
  (the devkit simulates only the agents of the first step);
* every step (0.1 s) it moves along its path by forward Euler (`gendrive.planning.idm_policy.idm_euler_step`) with
  the IDM acceleration (`idm_acceleration`, the same law as the IDM planner) towards the nearest obstacle whose box
  enters its corridor, the path ahead buffered by half its width (the devkit's `path_to_linestring(...).buffer(
  width / 2)`): the ego, another IDM agent's projected footprint (its box stretched ahead by speed x headway,
  `IDMAgent.projected_footprint`), an open-loop agent, or the stop point of a red light on the path (the devkit's
  stop lines of red lane connectors); the leader's speed is its velocity projected on the path (`rotate_angle` by
  the relative heading); with nothing ahead it accelerates towards its desired speed, the speed limit of the lane
  under it (`IDMAgent.propagate`: the route's speed limit), `target_velocity` = 10 m/s where unknown;
* agents react to the ego and to each other as they were at the start of the step (the devkit propagates the
  observation after the ego controller, from the history buffer's current state); the traffic lights are those of
  the step reached (`update_observation` reads the next iteration's lights);
* agents farther than `radius` from the ego are removed for good (`_filter_agents_out_of_range`).

Deviations from the devkit. The path is the agent's logged one (`gendrive.sim.agents.paths`), not lane baselines
chosen at junctions by lowest curvature (`IDMAgent.plan_route`): an agent goes where the log went, lane changes
included, and ignores no light the log obeyed. The corridor is searched `minimum_path_length` + v T + v^2 / (2 b)
ahead (the devkit's path to go is at least `minimum_path_length` + v0 T long and ends with the route). Where the log
ends with the agent standing (parked, queued), the end of its logged path holds it where the log left it (the
devkit's free-road leader at the path's end); otherwise the path goes straight on. An agent whose track ends before
the recording does leaves the simulation once the log has ended and it has reached its last logged position. All
agents move at once from the same state (the devkit moves them one after the other, each seeing those moved
before it), so the result does not depend on their order. Nothing here loops over agents in a step.

As with the devkit's agents, nothing makes them yield by right of way: two agents whose projected footprints reach
into each other's corridors (a left turner and the oncoming traffic) can hold each other up in a junction.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from gendrive.control.state import EgoState
from gendrive.data.roadmap import SignalState
from gendrive.data.scenario import AgentTracks, AgentType, Scenario
from gendrive.planning.idm_policy import IDMConfig, idm_acceleration, idm_euler_step
from gendrive.planning.obstacles import STOP_POINT_MAX_OFFSET, box_extent_on_path
from gendrive.sim.agents.paths import logged_paths

#: a lane's centre point this close to an agent's path puts the lane on it (signals of the lane apply) [m]
LANE_ON_PATH_TOLERANCE = 1.5
_STATE_FIELDS = ("x", "y", "heading", "vx", "vy")
#: an agent whose log has ended leaves once this close to its last logged position [m]
LEAVE_TOLERANCE = 0.5
#: the nearest lane centreline within this distance gives an agent's speed limit [m]
SPEED_LIMIT_RADIUS = 3.0


def _devkit_idm() -> IDMConfig:
    """`idm_agents_observation.yaml`: target_velocity 10, min_gap_to_lead_agent 1.0, headway_time 1.5,
    accel_max 1.0, decel_max 2.0; `IDMPolicy.idm_model`'s acceleration exponent 4."""
    return IDMConfig(
        fallback_target_velocity=10.0,
        min_gap_to_lead_agent=1.0,
        headway_time=1.5,
        accel_max=1.0,
        decel_max=2.0,
        acceleration_exponent=4.0,
    )


@dataclass(frozen=True)
class IDMAgentsConfig:
    """Reactive-agent settings (defaults: nuplan-devkit's `idm_agents_observation.yaml`).

    Attributes:
        idm: the IDM parameters; `fallback_target_velocity` is the devkit's `target_velocity` [m/s].
        minimum_path_length: path kept ahead of each agent [m] (20): the base of the corridor's length.
        radius: agents farther than this from the ego are removed [m] (100).
        reactive_types: agent types driven by the IDM (the devkit: vehicles).
        stopped_speed: a track ending slower than this ends standing at its last position [m/s].
        spacing: vertex spacing of the paths [m].
    """

    idm: IDMConfig = field(default_factory=_devkit_idm)
    minimum_path_length: float = 20.0
    radius: float = 100.0
    reactive_types: tuple[int, ...] = (int(AgentType.VEHICLE),)
    stopped_speed: float = 0.5
    spacing: float = 1.0


class IDMAgents:
    """The agents of one closed-loop run (module docstring): `step` moves them one simulation step on.

    Every per-step quantity is an array over the P IDM agents (inactive ones masked) and the O = P + Q + 1 obstacles
    (the IDM agents, the Q open-loop agents, the ego), so that a step costs a fixed number of numpy calls.

    Args:
        scenario: the recording; the simulation runs from its `current_index` to its last step.
        config: settings.
    """

    def __init__(self, scenario: Scenario, config: IDMAgentsConfig | None = None) -> None:
        self.config = cfg = config or IDMAgentsConfig()
        idm = cfg.idm
        tracks, start, self.dt = scenario.agents, scenario.current_index, scenario.dt
        self._tracks = tracks
        future = tracks.valid[:, start:]
        reactive = np.isin(tracks.types, cfg.reactive_types) & future.any(axis=1)
        reactive[scenario.ego_index] = False
        self.rows = np.flatnonzero(reactive)  # (P,) the IDM agents
        open_loop = np.flatnonzero(~reactive & (np.arange(tracks.num_agents) != scenario.ego_index))
        num_p = len(self.rows)
        self.entry = start + np.argmax(future[self.rows], axis=1)  # (P,) first valid step from the start on
        self.last = tracks.num_steps - 1 - np.argmax(tracks.valid[self.rows, ::-1], axis=1)  # (P,) last valid step
        speeds = tracks.speed
        limits = scenario.map.lanes.speed_limit
        fastest = max(float(np.nanmax(limits, initial=0.0)), float(speeds.max()), idm.fallback_target_velocity)
        extension = cfg.minimum_path_length + fastest * (tracks.num_steps - 1 - start) * self.dt
        self.paths = logged_paths(tracks, self.rows, self.entry, extension, cfg.spacing)
        self.length = tracks.length[self.rows].astype(np.float64)
        self.half_length = self.length / 2
        self.width = tracks.width[self.rows].astype(np.float64)
        self.stops_at_end = speeds[self.rows, self.last] < cfg.stopped_speed  # (P,) the log's end holds the agent
        # the box held where the log left it: the path's end as a leader standing s0 ahead of the front bumper
        self.end_stop = np.where(
            self.stops_at_end, self.paths.length + self.half_length + idm.min_gap_to_lead_agent, np.inf
        )
        self.target_speed = self._target_speeds(scenario)  # (P, V)
        self.light_stops = self._light_stops(scenario)  # (P, R)
        self.red = scenario.traffic_lights.state == SignalState.RED  # (R, T)
        self.progress = np.zeros(num_p)
        self.entry_speed = speeds[self.rows, self.entry].astype(np.float64)  # (P,) logged speed at entry
        self.speed = self.entry_speed.copy()
        self.gone = np.zeros(num_p, bool)
        self.active = self.entry == start
        # the IDM agents' states (x, y, heading, vx, vy) over the recording: the log up to the start, then simulated
        logged = np.stack([getattr(tracks, n)[self.rows].astype(np.float64) for n in _STATE_FIELDS])  # (5, P, T)
        self._states, self._valid = logged.copy(), tracks.valid[self.rows].copy()
        self._states[:, :, start + 1 :] = 0.0
        self._valid[:, start + 1 :] = False
        # obstacles: rows x, y, heading, length, width, vx, vy over (P IDM agents, Q open-loop agents, the ego);
        # the open-loop ones replay the log (invalid: infinitely far)
        far = ~tracks.valid[open_loop]
        self._open_loop = np.stack(
            [
                np.where(far, np.inf, tracks.x[open_loop]),
                np.where(far, np.inf, tracks.y[open_loop]),
                tracks.heading[open_loop],
                np.broadcast_to(tracks.length[open_loop, None], far.shape),
                np.broadcast_to(tracks.width[open_loop, None], far.shape),
                tracks.vx[open_loop],
                tracks.vy[open_loop],
            ]
        )  # (7, Q, T)
        self._obstacles = np.zeros((7, num_p + len(open_loop) + 1))
        self._obstacles[4, :num_p] = self.width
        self._not_self = np.ones((num_p, self._obstacles.shape[1]), bool)  # (P, O) an agent is not its own leader
        self._not_self[np.arange(num_p), np.arange(num_p)] = False
        self._all = np.arange(num_p)
        self._idm_parameters = tuple(float(x) for x in idm.as_array())

    def tracks(self) -> AgentTracks:
        """The recording with the IDM agents as simulated so far (steps after the current one: not yet valid)."""
        log = self._tracks
        fields = {n: getattr(log, n) for n in ("ids", "types", "length", "width", "height")}
        for k, name in enumerate(_STATE_FIELDS):
            fields[name] = getattr(log, name).astype(np.float64)
            fields[name][self.rows] = self._states[k]
        fields["valid"] = log.valid.copy()
        fields["valid"][self.rows] = self._valid
        return AgentTracks(**fields)

    def step(self, step: int, ego: EgoState, next_ego: EgoState | None = None) -> None:
        """Move the agents from `step` to `step + 1`, reacting to the ego state `ego` at `step` (`next_ego`, the
        ego at `step + 1`, is what SUMO's agents need and these do not: they only react to `ego`)."""
        on = self.active
        ego_xy = (float(ego.center_x), float(ego.center_y))
        gap, lead_speed = self._leaders(step, ego_xy, ego)
        v_target = self.paths.vertex_values(self.target_speed, self._all, self.progress)
        accel = idm_acceleration(self.speed, v_target, gap, lead_speed, *self._idm_parameters)
        progress, speed = idm_euler_step(self.progress, self.speed, accel, self.dt)
        nxt = step + 1
        entering = self.entry == nxt
        self.progress = np.where(on, progress, np.where(entering, 0.0, self.progress))
        self.speed = np.where(on, speed, np.where(entering, self.entry_speed, self.speed))
        x, y, heading = self.paths.pose(self._all, self.progress)
        left = (nxt > self.last) & (self.progress >= self.paths.length - LEAVE_TOLERANCE)
        far = np.hypot(x - ego_xy[0], y - ego_xy[1]) > self.config.radius
        self.gone |= (on | entering) & (left | far)
        self.active = on = (on | entering) & ~self.gone
        state = np.stack([x, y, heading, self.speed * np.cos(heading), self.speed * np.sin(heading)])
        self._states[:, :, nxt] = np.where(on, state, 0.0)
        self._valid[:, nxt] = on

    def _leaders(self, step: int, ego_xy: tuple[float, float], ego: EgoState) -> tuple[np.ndarray, np.ndarray]:
        """(P,) bumper gap [m] and speed along the path [m/s] of the nearest obstacle ahead of each agent (inf and 0
        with none): obstacle boxes in its corridor, red-light stops and a standing end of its log."""
        cfg, idm = self.config, self.config.idm
        p, v, half_l = self.progress, self.speed, self.half_length
        front = p + half_l
        corridor = cfg.minimum_path_length + v * idm.headway_time + v**2 / (2 * idm.decel_max)
        gap, lead = np.full(len(p), np.inf), np.zeros(len(p))
        if len(p) == 0:
            return gap, lead
        # 1. boxes: candidates are obstacles whose centre lies in the bounding box of an agent's path window,
        # widened by the two half sizes; their projections on the path decide
        ox, oy, oh, ol, ow, ovx, ovy = self._obstacle_boxes(step, ego_xy, ego)
        size = int(np.ceil(float((corridor + 2 * half_l).max()) / cfg.spacing)) + 1
        lo_x, hi_x, lo_y, hi_y = self.paths.window_bounds(p - half_l, size)[..., None]  # each (P, 1)
        margin = self.width[:, None] / 2 + np.hypot(ol, ow)[None] / 2  # (P, O)
        candidate = (ox >= lo_x - margin) & (ox <= hi_x + margin) & (oy >= lo_y - margin) & (oy <= hi_y + margin)
        candidate &= self._not_self & self.active[:, None]
        fi, oi = np.nonzero(candidate)
        if len(fi):
            points = np.stack([ox[oi], oy[oi]], axis=-1)
            s, lateral, path_heading = self.paths.project(fi, p[fi] - half_l[fi], size, points)
            along, across = box_extent_on_path(ol[oi], ow[oi], oh[oi] - path_heading)
            near = s - along
            blocking = (np.abs(lateral) <= across + self.width[fi] / 2) & (s > p[fi]) & (near <= p[fi] + corridor[fi])
            pair_gap = np.where(blocking, near - front[fi], np.inf)
            np.minimum.at(gap, fi, pair_gap)
            is_lead = blocking & (pair_gap == gap[fi])
            lead[fi[is_lead]] = (ovx[oi] * np.cos(path_heading) + ovy[oi] * np.sin(path_heading))[is_lead]
        # 2. standing obstacles on the path: red lights ahead of the front bumper, a standing end of the log
        stops = self.end_stop
        if self.light_stops.shape[1]:
            red = self.red[:, min(step + 1, self.red.shape[1] - 1)]
            ahead = np.where(red[None] & (self.light_stops >= front[:, None]), self.light_stops, np.inf)
            stops = np.minimum(stops, ahead.min(axis=1))
        stop_gap = stops - front
        closer = stop_gap < gap
        return np.where(closer, stop_gap, gap), np.where(closer, 0.0, lead)

    def _obstacle_boxes(self, step: int, ego_xy: tuple[float, float], ego: EgoState) -> np.ndarray:
        """(7, O) boxes at `step`: centre x, y, heading, length, width, velocity x, y; an IDM agent's box is its
        projected footprint, stretched ahead by speed x headway (inactive ones infinitely far)."""
        box, num_p, on = self._obstacles, len(self.rows), self.active
        stretch = self.speed * self.config.idm.headway_time
        x, y, heading, vx, vy = self._states[:, :, step]
        box[0, :num_p] = np.where(on, x + np.cos(heading) * stretch / 2, np.inf)
        box[1, :num_p] = np.where(on, y + np.sin(heading) * stretch / 2, np.inf)
        box[2, :num_p] = heading
        box[3, :num_p] = self.length + stretch
        box[5, :num_p] = vx
        box[6, :num_p] = vy
        box[:, num_p:-1] = self._open_loop[:, :, step]
        h, vx, vy = float(ego.heading), float(ego.vx), float(ego.vy)
        c, s = np.cos(h), np.sin(h)
        box[:, -1] = (*ego_xy, h, ego.vehicle.length, ego.vehicle.width, c * vx - s * vy, s * vx + c * vy)
        return box

    def _target_speeds(self, scenario: Scenario) -> np.ndarray:
        """(P, V) desired speed at each path vertex [m/s]: the speed limit of the nearest lane centreline, the
        devkit's `target_velocity` where none is near or its limit is unknown."""
        lanes, idm = scenario.map.lanes, self.config.idm
        shape = self.paths.x.shape
        if len(lanes) == 0 or len(self.rows) == 0:
            return np.full(shape, idm.fallback_target_velocity)
        tree = cKDTree(lanes.centerlines.points)
        dist, nearest = tree.query(self.paths.flat_vertices(), distance_upper_bound=SPEED_LIMIT_RADIUS)
        limits = np.append(lanes.speed_limit[lanes.centerlines.element_index()].astype(np.float64), np.nan)
        limit = limits[np.where(np.isfinite(dist), nearest, len(limits) - 1)].reshape(shape)
        return np.maximum(np.where(np.isfinite(limit), limit, idm.fallback_target_velocity), 0.1)

    def _light_stops(self, scenario: Scenario) -> np.ndarray:
        """(P, R) arc length where each of the R signals of `traffic_lights` stops each agent, inf where its lane is
        not on the agent's path (its centreline's middle and end points are near the path): the signal's stop point,
        or the lane's start when the source gives none (as `gendrive.planning.obstacles.red_light_stops`)."""
        lights, lanes = scenario.traffic_lights, scenario.map.lanes
        if len(lights) == 0 or len(self.rows) == 0:
            return np.zeros((len(self.rows), len(lights)))
        lines = [lanes.centerlines[i] for i in lights.lane_index]  # once per scenario
        first = np.array([line[0] for line in lines])
        given = np.isfinite(lights.stop_point).all(axis=1)
        points = [np.array([line[len(line) // 2] for line in lines]), np.array([line[-1] for line in lines]), first]
        points.append(np.where(given[:, None], lights.stop_point, first))
        reach = max(LANE_ON_PATH_TOLERANCE, STOP_POINT_MAX_OFFSET)
        dist, s = self.paths.nearest_logged_vertex(np.concatenate(points), reach)
        num_r = len(lights)
        d_middle, d_last, d_stop = dist[:, :num_r], dist[:, num_r : 2 * num_r], dist[:, 3 * num_r :]
        on_path = (d_middle <= LANE_ON_PATH_TOLERANCE) & (d_last <= LANE_ON_PATH_TOLERANCE)
        stop = np.where(given[None] & (d_stop <= STOP_POINT_MAX_OFFSET), s[:, 3 * num_r :], s[:, 2 * num_r : 3 * num_r])
        return np.where(on_path, stop, np.inf)

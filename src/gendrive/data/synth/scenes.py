"""Cutting a SUMO recording into `Scenario`s: windows of 2 s history + 15 s future at 10 Hz, several egos each.

Windows start every `window_stride` seconds. In each, the candidate egos are the cars (vClass passenger) seen at
every step of the window, not overlapping any vehicle. They are tagged (`gendrive.data.synth.tags`) and chosen
greedily, up to `egos_per_window` at least `min_ego_separation` apart, preferring the candidates whose scenario
types are the rarest among those chosen so far in the run (so every type gets represented), ties broken by a
seeded shuffle.

A scenario holds the agents the ego could observe: every agent is valid at the steps where it is within
`agent_radius` of the ego (like a sensor range), ego first, then by distance at the current step. SUMO checks
gaps along lanes, not 2-D footprints, so at merges and around vehicles waiting inside junctions two boxes can
overlap; of each overlapping pair (ego excluded, since overlapping candidates are never chosen) the agent seen
for fewer steps is dropped, and the count is kept in `metadata["dropped_overlapping_agents"]`. The map is the
town map cropped to the ego's path plus `map_margin`; traffic lights are the connectors' recorded signal states;
the route is the ego's SUMO route from the road it is on at the window's start: each road's vehicle lanes and the
connectors into the next road (`RouteSource.MISSION`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from gendrive.data.crop import crop_map, crop_route, crop_traffic_lights
from gendrive.data.roadmap import LaneType, Route, RouteSource, TrafficLights
from gendrive.data.scenario import AgentTracks, AgentType, Scenario
from gendrive.data.sources.assemble import EgoRule
from gendrive.data.synth.simulate import Recording
from gendrive.data.synth.tags import SCENARIO_TYPES, TagInputs, tag_candidates
from gendrive.data.synth.townmap import TownMap
from gendrive.data.synth.tracks import VehicleTypes, Window, window
from gendrive.geometry.boxes import box_corners, boxes_overlap


@dataclass(frozen=True)
class SceneConfig:
    """How scenarios are cut from a recording.

    Attributes:
        history_steps: steps before the current one (20 = 2 s at 10 Hz).
        future_steps: steps after it (150 = 15 s).
        window_stride: time between window starts [s].
        egos_per_window: most egos taken from one window.
        min_ego_separation: least distance between two egos of a window at the current step [m].
        agent_radius: agents farther than this from the ego are not observed at that step [m].
        map_margin: the map extends this far around the ego's path [m].
    """

    history_steps: int = 20
    future_steps: int = 150
    window_stride: float = 6.0
    egos_per_window: int = 4
    min_ego_separation: float = 30.0
    agent_radius: float = 80.0
    map_margin: float = 100.0

    @property
    def num_steps(self) -> int:
        return self.history_steps + 1 + self.future_steps


def window_starts(num_steps: int, config: SceneConfig, dt: float) -> list[int]:
    """First steps of the windows cut from a recording of `num_steps` steps of `dt` seconds."""
    stride = round(config.window_stride / dt)
    return list(range(0, num_steps - config.num_steps + 1, stride))


def window_times(recording_begin: float, start: int, config: SceneConfig, dt: float) -> tuple[float, float]:
    """Simulation times [s] of a window's first step and of its current step (the scenario's start), rounded to
    the millisecond as `metadata["sumo"]` records them."""
    begin = recording_begin + start * dt
    return round(begin, 3), round(begin + config.history_steps * dt, 3)


def overlapping_pairs(
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    valid: np.ndarray,
    subset: np.ndarray | None = None,
) -> np.ndarray:
    """Pairs of boxes that overlap at some step.

    Pairs whose trajectories' bounding boxes (grown by the box radii) are apart are skipped; the others are tested
    at the steps where their centres are closer than the sum of the box radii (separating-axis test).

    Args:
        x, y, heading, valid: (A, T) box centres [m], ENU headings [rad], validity.
        length, width: (A,) box sizes [m].
        subset: only pairs with at least one member among these indices (None: all pairs).

    Returns:
        (K, 3) int64 rows (i, j, step) with i < j, one per overlapping pair and step.
    """
    num = valid.shape[0]
    if num < 2:
        return np.zeros((0, 3), np.int64)
    radius = 0.5 * np.hypot(length, width)
    big = np.where(valid, 0.0, np.inf)
    lo = np.stack([(x + big).min(axis=1), (y + big).min(axis=1)], axis=1) - radius[:, None]
    hi = np.stack([(x - big).max(axis=1), (y - big).max(axis=1)], axis=1) + radius[:, None]
    i, j = np.triu_indices(num, 1)
    if subset is not None:
        member = np.zeros(num, bool)
        member[subset] = True
        sel = member[i] | member[j]
        i, j = i[sel], j[sel]
    meet = np.all((lo[i] <= hi[j]) & (lo[j] <= hi[i]), axis=1)
    i, j = i[meet], j[meet]
    close = valid[i] & valid[j] & (np.hypot(x[i] - x[j], y[i] - y[j]) < (radius[i] + radius[j])[:, None])
    p, t = np.nonzero(close)
    if len(p) == 0:
        return np.zeros((0, 3), np.int64)
    a, b = i[p], j[p]
    ca = box_corners(x[a, t], y[a, t], heading[a, t], length[a], width[a])
    cb = box_corners(x[b, t], y[b, t], heading[b, t], length[b], width[b])
    hit = boxes_overlap(ca, cb)
    return np.stack([a[hit], b[hit], t[hit]], axis=1).astype(np.int64)


class SceneCutter:
    """Cuts one recording of one town into scenarios (see the module docstring).

    Args:
        rec: the recording.
        types: the vehicle types and routes of the simulation.
        town: the town's map and lookups.
        config: window and ego settings.
        seed: for the tie-breaking shuffle.
        metadata: entries added to every scenario's metadata (files to reload the simulation, ...).
    """

    def __init__(
        self,
        rec: Recording,
        types: VehicleTypes,
        town: TownMap,
        config: SceneConfig = SceneConfig(),
        seed: int = 0,
        metadata: dict[str, Any] | None = None,
    ):
        self.rec, self.types, self.town, self.config = rec, types, town, config
        self.rng = np.random.default_rng(seed)
        self.metadata = metadata or {}
        self.agent_type = types.agent_types(rec.vtype)
        self.is_car = np.array([types.vclass.get(str(t)) == "passenger" for t in rec.vtype])
        self.place_lane = np.array([town.lane_index.get(str(p), -1) for p in rec.places], dtype=np.int64)
        crossing_ids = sorted(town.crossing_edges)
        self.crossing_ids = np.array(crossing_ids)
        crossing_code = {cid: k for k, cid in enumerate(crossing_ids)}
        self.place_crossing = np.array([crossing_code.get(str(p), -1) for p in rec.places], dtype=np.int64)
        connectors = town.roadmap.lanes.centerlines
        self.stop_points = np.array([connectors[int(k)][0] for k in town.tls_lane]).reshape(-1, 2)
        self.counts = dict.fromkeys(SCENARIO_TYPES, 0)

    def window_starts(self) -> list[int]:
        return window_starts(self.rec.num_steps, self.config, self.rec.dt)

    def cut(self, count: int, prefix: str) -> list[Scenario]:
        """Up to `count` scenarios, windows in order, ids `<prefix>-<k>`."""
        out: list[Scenario] = []
        for w_index, start in enumerate(self.window_starts()):
            if len(out) >= count:
                break
            w = window(self.rec, self.types, start, self.config.num_steps)
            for ego, tags in self._choose_egos(w)[: count - len(out)]:
                out.append(self._scenario(w, ego, tags, f"{prefix}-{len(out):03d}", w_index))
        return out

    # -- ego choice -------------------------------------------------------------------------------------------

    def _tag_inputs(self, w: Window) -> TagInputs:
        place = np.where(w.valid, w.place, -1)
        safe = np.where(place >= 0, place, 0)
        persons = self.rec.is_person[w.agents]
        return TagInputs(
            x=w.x,
            y=w.y,
            heading=w.heading,
            speed=w.speed,
            valid=w.valid,
            types=self.agent_type[w.agents],
            length=w.length,
            lane=np.where((place >= 0) & ~persons[:, None], self.place_lane[safe], -1),
            crossing=np.where((place >= 0) & persons[:, None], self.place_crossing[safe], -1),
            crossing_ids=self.crossing_ids,
            routes=[self.types.routes.get(str(self.rec.ids[a]), []) for a in w.agents],
            signals=self.town.signal_states(self.rec.tls, w.steps),
            current=self.config.history_steps,
        )

    def _choose_egos(self, w: Window) -> list[tuple[int, tuple[str, ...]]]:
        cfg = self.config
        vehicles = np.isin(self.agent_type[w.agents], [AgentType.VEHICLE, AgentType.CYCLIST])
        moved = np.hypot(w.x[:, -1] - w.x[:, 0], w.y[:, -1] - w.y[:, 0]) > 1.0
        cands = self.is_car[w.agents] & w.valid.all(axis=1) & moved
        idx = np.flatnonzero(vehicles)
        pairs = overlapping_pairs(
            w.x[idx], w.y[idx], w.heading[idx], w.length[idx], w.width[idx], w.valid[idx], np.flatnonzero(cands[idx])
        )
        cands[idx[pairs[:, :2].ravel()]] = False
        cands = np.flatnonzero(cands)
        if len(cands) == 0:
            return []
        tags = tag_candidates(self._tag_inputs(w), self.town, cands)
        order = self.rng.permutation(len(cands))
        chosen: list[tuple[int, tuple[str, ...]]] = []
        c = cfg.history_steps
        while len(chosen) < cfg.egos_per_window and len(order):
            score = np.array([sum(1.0 / (1 + self.counts[t]) for t in tags[k] if t in self.counts) for k in order])
            k = int(order[int(np.argmax(score))])
            order = order[order != k]
            ego = int(cands[k])
            if any(
                np.hypot(w.x[ego, c] - w.x[o, c], w.y[ego, c] - w.y[o, c]) < cfg.min_ego_separation for o, _ in chosen
            ):
                continue
            chosen.append((ego, tags[k]))
            for t in tags[k]:
                if t in self.counts:
                    self.counts[t] += 1
        return chosen

    # -- scenario assembly -------------------------------------------------------------------------------------

    def _scenario(self, w: Window, ego: int, tags: tuple[str, ...], scenario_id: str, w_index: int) -> Scenario:
        cfg, c = self.config, self.config.history_steps
        dist = np.hypot(w.x - w.x[ego], w.y - w.y[ego])
        observed = w.valid & (dist <= cfg.agent_radius)
        keep = np.flatnonzero(observed.any(axis=1))
        at_c = np.where(observed[keep, c], dist[keep, c], np.inf)
        keep = keep[np.lexsort((self.rec.ids[w.agents[keep]], at_c, keep != ego))]
        keep, dropped = self._drop_overlaps(w, keep, observed, ego)
        obs = observed[keep]
        ids = self.rec.ids[w.agents[keep]]
        tracks = AgentTracks(
            ids=ids,
            types=self.agent_type[w.agents[keep]],
            length=w.length[keep],
            width=w.width[keep],
            height=w.height[keep],
            x=w.x[keep],
            y=w.y[keep],
            heading=w.heading[keep],
            vx=w.vx[keep],
            vy=w.vy[keep],
            valid=obs,
        )
        path = np.stack([w.x[ego], w.y[ego]], axis=-1)
        box = np.concatenate([path.min(axis=0) - cfg.map_margin, path.max(axis=0) + cfg.map_margin])
        roadmap, lane_map = crop_map(self.town.roadmap, box)
        lights = TrafficLights(
            lane_index=self.town.tls_lane,
            state=self.town.signal_states(self.rec.tls, w.steps),
            stop_point=self.stop_points,
        )
        ego_id = str(self.rec.ids[w.agents[ego]])
        route = crop_route(self._route(w, ego, ego_id), lane_map)
        begin, current_time = window_times(self.rec.begin, w.start, cfg, self.rec.dt)
        meta = dict(self.metadata)
        meta["sumo"] = dict(
            meta.get("sumo", {}),
            ego_vehicle=ego_id,
            ego_vtype=str(self.rec.vtype[w.agents[ego]]),
            begin=begin,
            current_time=current_time,
        )
        meta |= {"window": w_index, "dropped_overlapping_agents": dropped}
        meta["ego_rule"] = EgoRule.TAG_BALANCED  # among the cars seen for the whole window
        return Scenario(
            scenario_id=scenario_id,
            source="sumo",
            agents=tracks,
            ego_index=0,
            current_index=c,
            map=roadmap,
            traffic_lights=crop_traffic_lights(lights, lane_map),
            route=route,
            dt=self.rec.dt,
            map_name=str(self.metadata.get("town", "")),
            tags=tags,
            metadata=meta,
        )

    def _drop_overlaps(self, w: Window, keep: np.ndarray, observed: np.ndarray, ego: int) -> tuple[np.ndarray, int]:
        vehicles = np.isin(self.agent_type[w.agents[keep]], [AgentType.VEHICLE, AgentType.CYCLIST])
        v = keep[vehicles]
        pairs = overlapping_pairs(w.x[v], w.y[v], w.heading[v], w.length[v], w.width[v], observed[v])
        drop: set[int] = set()
        seen = observed.sum(axis=1)
        for a, b, _ in pairs:
            a, b = int(v[a]), int(v[b])
            if a in drop or b in drop:
                continue
            loser = b if a == ego else a if b == ego else (a if (seen[a], -a) < (seen[b], -b) else b)
            drop.add(loser)
        return np.array([k for k in keep if int(k) not in drop], dtype=np.int64), len(drop)

    def _route(self, w: Window, ego: int, ego_id: str) -> Route:
        edges = self.types.routes.get(ego_id, [])
        lanes = self.place_lane[np.where(w.valid[ego], w.place[ego], 0)]
        seen = [str(self.town.lane_edge[k]) for k in lanes if k >= 0]
        first = next((e for e in seen if e in edges), None)
        if first is None:
            return Route.empty()
        k0 = edges.index(first)
        if lanes[0] >= 0 and self.town.roadmap.lanes.is_connector[lanes[0]]:
            k0 = max(k0 - 1, 0)
        vehicle = self.town.roadmap.lanes.lane_type == LaneType.VEHICLE
        out: list[int] = []
        for a, b in zip(edges[k0:], [*edges[k0 + 1 :], None], strict=True):
            out += [k for k in self.town.edge_lanes.get(a, []) if vehicle[k]]
            if b is not None:
                out += self.town.connectors.get((a, b), [])
        last = [k for k in self.town.edge_lanes.get(edges[-1], []) if vehicle[k]]
        goal = self.town.roadmap.lanes.centerlines[last[0]][-1] if last else np.full(2, np.nan)
        return Route(lane_indices=out, source=int(RouteSource.MISSION), goal=goal)

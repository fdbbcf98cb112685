"""Builders for synthetic scenes made in code, for tests and examples (no dataset needed).

>>> from gendrive.testing import straight_road, make_scenario, AgentSpec
>>> road = straight_road(num_lanes=2)
>>> s = make_scenario(road, [AgentSpec(x=10.0, speed=10.0), AgentSpec(x=40.0, speed=8.0)])
>>> s.num_agents, s.num_steps
(2, 171)
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from gendrive.data.polylines import Adjacency, Polygons
from gendrive.data.roadmap import (
    AreaType,
    DrivableSource,
    Lanes,
    MapAreas,
    MapLines,
    MapPoints,
    RoadEdgeType,
    RoadLineType,
    RoadMap,
    Route,
    RouteSource,
    SignalState,
    TrafficLights,
)
from gendrive.data.scenario import AgentTracks, AgentType, Scenario
from gendrive.geometry.polylines import cumulative_length

#: nuPlan's scenario shape at 10 Hz: 2 s of history before the current step, 15 s after it.
HISTORY_STEPS = 20
FUTURE_STEPS = 150


def straight_road(
    num_lanes: int = 2, length: float = 300.0, lane_width: float = 3.5, speed_limit: float = 15.0, spacing: float = 1.0
) -> RoadMap:
    """A straight one-way road along +x from x=0 to x=`length`; lane 0 is the rightmost (y=0 at its centre).

    Lanes carry boundaries and left/right neighbours; road edges and a drivable-area polygon bound the road.
    """
    xs = np.arange(0.0, length + 1e-9, spacing)
    half = lane_width / 2
    centers, lefts, rights = [], [], []
    for i in range(num_lanes):
        y = i * lane_width
        centers.append(np.stack([xs, np.full_like(xs, y)], -1))
        lefts.append(np.stack([xs, np.full_like(xs, y + half)], -1))
        rights.append(np.stack([xs, np.full_like(xs, y - half)], -1))
    lanes = Lanes.build(
        ids=[f"lane_{i}" for i in range(num_lanes)],
        centerlines=centers,
        left_boundaries=lefts,
        right_boundaries=rights,
        speed_limit=np.full(num_lanes, speed_limit),
        left_neighbors=[[i + 1] if i + 1 < num_lanes else [] for i in range(num_lanes)],
        right_neighbors=[[i - 1] if i > 0 else [] for i in range(num_lanes)],
    )
    y_lo, y_hi = -half, (num_lanes - 1) * lane_width + half
    edges = MapLines.build(
        ids=["edge_right", "edge_left"],
        polylines=[np.stack([xs, np.full_like(xs, y_lo)], -1), np.stack([xs, np.full_like(xs, y_hi)], -1)],
        kinds=[RoadEdgeType.BOUNDARY, RoadEdgeType.BOUNDARY],
    )
    lines = MapLines.build(
        ids=[f"line_{i}" for i in range(num_lanes - 1)],
        polylines=[lefts[i] for i in range(num_lanes - 1)],
        kinds=[RoadLineType.BROKEN_SINGLE_WHITE] * (num_lanes - 1),
    )
    drivable = MapAreas(
        ids=["road"],
        kinds=[0],
        polygons=Polygons.from_exteriors(
            [np.array([[0, y_lo], [length, y_lo], [length, y_hi], [0, y_hi]], dtype=float)]
        ),
    )
    return RoadMap(
        lanes=lanes,
        road_lines=lines,
        road_edges=edges,
        drivable_areas=drivable,
        drivable_source=int(DrivableSource.SOURCE),
    )


@dataclass
class AgentSpec:
    """One agent moving at constant velocity along a straight line (all units SI, heading in radians)."""

    x: float = 0.0
    y: float = 0.0
    heading: float = 0.0
    speed: float = 0.0
    length: float = 4.8
    width: float = 2.0
    type: AgentType = AgentType.VEHICLE
    valid_from: int = 0
    valid_to: int | None = None
    #: (n, 2) polyline to follow at `speed` instead of the straight line; the agent is at arc length `path_s` [m]
    #: at the current step (`x`, `y`, `heading` are then ignored), and goes straight on beyond either end.
    path: np.ndarray | None = None
    path_s: float = 0.0


def _along_path(path: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions (T, 2) and headings (T,) at arc lengths `s` (T,) along a polyline extended straight at both ends."""
    path = np.asarray(path, dtype=np.float64)[:, :2]
    path = path[np.concatenate([[True], np.linalg.norm(np.diff(path, axis=0), axis=1) > 1e-9])]
    u0, u1 = path[1] - path[0], path[-1] - path[-2]
    far = 1e4 + np.abs(s).max()
    ext = np.concatenate([[path[0] - far * u0 / np.linalg.norm(u0)], path, [path[-1] + far * u1 / np.linalg.norm(u1)]])
    cum = cumulative_length(ext) - far
    seg = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(ext) - 2)
    d = ext[seg + 1] - ext[seg]
    xy = np.stack([np.interp(s, cum, ext[:, 0]), np.interp(s, cum, ext[:, 1])], axis=-1)
    return xy, np.arctan2(d[:, 1], d[:, 0])


def make_scenario(
    road: RoadMap,
    agents: list[AgentSpec],
    history_steps: int = HISTORY_STEPS,
    future_steps: int = FUTURE_STEPS,
    dt: float = 0.1,
    ego_index: int = 0,
    route_lanes: list[int] | None = None,
    scenario_id: str = "synthetic",
    traffic_lights: TrafficLights | None = None,
    tags: tuple[str, ...] = (),
    map_name: str = "straight_road",
) -> Scenario:
    """A scenario with the given agents; `AgentSpec.x`/`y` (or `path_s`) give the positions at the current step."""
    num_steps = history_steps + 1 + future_steps
    t = (np.arange(num_steps) - history_steps) * dt
    n = len(agents)
    x, y = np.zeros((n, num_steps)), np.zeros((n, num_steps))
    vx, vy = np.zeros((n, num_steps)), np.zeros((n, num_steps))
    heading, valid = np.zeros((n, num_steps)), np.zeros((n, num_steps), bool)
    for i, a in enumerate(agents):
        if a.path is None:
            c, s = np.cos(a.heading), np.sin(a.heading)
            x[i], y[i] = a.x + a.speed * c * t, a.y + a.speed * s * t
            heading[i] = a.heading
        else:
            xy, heading[i] = _along_path(a.path, a.path_s + a.speed * t)
            x[i], y[i] = xy[:, 0], xy[:, 1]
            c, s = np.cos(heading[i]), np.sin(heading[i])
        vx[i], vy[i] = a.speed * c, a.speed * s
        valid[i, a.valid_from : num_steps if a.valid_to is None else a.valid_to] = True
    tracks = AgentTracks(
        ids=[f"agent_{i}" if i != ego_index else "ego" for i in range(n)],
        types=[a.type for a in agents],
        length=[a.length for a in agents],
        width=[a.width for a in agents],
        height=np.full(n, 1.6),
        x=x,
        y=y,
        heading=heading,
        vx=vx,
        vy=vy,
        valid=valid,
    )
    route = Route(lane_indices=[0] if route_lanes is None else route_lanes, source=int(RouteSource.MISSION))
    return Scenario(
        scenario_id=scenario_id,
        source="synthetic",
        agents=tracks,
        ego_index=ego_index,
        current_index=history_steps,
        map=road,
        traffic_lights=traffic_lights or TrafficLights.empty(num_steps),
        route=route,
        dt=dt,
        map_name=map_name,
        tags=tags,
    )


def set_track(
    scenario: Scenario, agent: int, x: np.ndarray, y: np.ndarray, heading: np.ndarray | None = None
) -> Scenario:
    """A copy of `scenario` where agent `agent` follows positions (T,) [m] over all steps; velocities come from
    finite differences and, unless given, headings from the direction of motion (the previous one when stopped)."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    vx, vy = np.gradient(x, scenario.dt), np.gradient(y, scenario.dt)
    if heading is None:
        moving = np.hypot(vx, vy) > 1e-6
        raw = np.arctan2(vy, vx)
        idx = np.maximum.accumulate(np.where(moving, np.arange(len(x)), 0))
        heading = np.where(moving[idx], raw[idx], scenario.agents.heading[agent, 0])
    fields = {n: getattr(scenario.agents, n).copy() for n in ("x", "y", "heading", "vx", "vy", "valid")}
    for name, value in (("x", x), ("y", y), ("heading", heading), ("vx", vx), ("vy", vy), ("valid", True)):
        fields[name][agent] = value
    tracks = AgentTracks(
        **{**{n: getattr(scenario.agents, n) for n in ("ids", "types", "length", "width", "height")}, **fields}
    )
    return replace(scenario, agents=tracks)


@dataclass(frozen=True)
class Intersection:
    """A four-way junction built by `four_way_intersection`, with the lane indices tests and examples need.

    Arms are numbered counter-clockwise from the west: 0 west, 1 south, 2 east, 3 north. Traffic keeps right.

    Attributes:
        map: the road map.
        incoming: (4, n) lanes entering the junction from arm k, lane 0 next to the centre line.
        outgoing: (4, n) lanes leaving the junction through arm k, lane 0 next to the centre line.
        straight: (4, n) connectors from incoming[k, i] straight on to outgoing[(k + 2) % 4, i].
        left: (4,) connectors from incoming[k, 0] to outgoing[(k + 3) % 4, 0].
        right: (4,) connectors from incoming[k, n - 1] to outgoing[(k + 1) % 4, n - 1].
        stop_points: (4, n, 2) ends of the incoming lanes, on the stop lines [m].
    """

    map: RoadMap
    incoming: np.ndarray
    outgoing: np.ndarray
    straight: np.ndarray
    left: np.ndarray
    right: np.ndarray
    stop_points: np.ndarray

    def path(self, *lanes: int) -> np.ndarray:
        """(n, 2) the centrelines of the given lanes joined end to end (for `AgentSpec.path`)."""
        return np.concatenate([self.map.lanes.centerlines[int(i)] for i in lanes])


def _bezier(p0: np.ndarray, h0: np.ndarray, p3: np.ndarray, h3: np.ndarray, num: int = 24) -> np.ndarray:
    """A cubic Bezier from p0 leaving along h0 to p3 arriving along h3 (unit vectors); control arms of 0.39 times
    the chord make a right-angle turn close to a circular arc."""
    d = 0.39 * np.linalg.norm(p3 - p0)
    p1, p2 = p0 + d * h0, p3 - d * h3
    u = np.linspace(0.0, 1.0, num)[:, None]
    return (1 - u) ** 3 * p0 + 3 * (1 - u) ** 2 * u * p1 + 3 * (1 - u) * u**2 * p2 + u**3 * p3


def four_way_intersection(
    lanes_per_direction: int = 2,
    lane_width: float = 3.5,
    arm_length: float = 80.0,
    curb_radius: float = 6.0,
    sidewalk_width: float = 3.0,
    speed_limit: float = 13.9,
    spacing: float = 1.0,
    stop_signs: bool = False,
) -> Intersection:
    """A junction of two two-way roads centred at the origin, arms `arm_length` metres long.

    Every map element kind is present: lanes with boundaries, junction connectors (straight on, left and right
    turns), double-yellow centre lines and broken white lane lines, curbs as road edges, a crosswalk and a stop
    line on every arm, sidewalks (walkway areas), the junction box (an intersection area), a drivable-area polygon
    with rounded corners and, with `stop_signs`, one stop sign per arm. Traffic lights change per step, so they
    belong to the scenario: see `intersection_lights`.

    Geometry is built for the west arm (traffic entering along +x south of the centre line) and rotated by
    k * 90 degrees for arm k.
    """
    n, w = lanes_per_direction, lane_width
    half = n * w  # road half-width [m]
    r_stop = half + 5.0  # stop lines; crosswalks span [half + 1, half + 4] from the centre
    xs = np.arange(-arm_length, -r_stop + 1e-9, spacing)  # along the west arm, from its outer end

    def arm(points: np.ndarray, k: int) -> np.ndarray:
        """West-arm coordinates -> arm k (a rotation by k * 90 degrees)."""
        c, s = np.cos(k * np.pi / 2), np.sin(k * np.pi / 2)
        return np.asarray(points) @ np.array([[c, s], [-s, c]])

    def along(y: float, inward: bool) -> np.ndarray:
        x = xs if inward else xs[::-1]
        return np.stack([x, np.full_like(x, y)], 1)

    centers, lefts, rights, ids = [], [], [], []
    incoming, outgoing = np.zeros((4, n), np.int64), np.zeros((4, n), np.int64)
    for k in range(4):
        for i in range(n):  # incoming: along +x at y < 0, its left towards +y
            y = -(i + 0.5) * w
            incoming[k, i] = len(centers)
            centers.append(arm(along(y, True), k))
            lefts.append(arm(along(y + w / 2, True), k))
            rights.append(arm(along(y - w / 2, True), k))
            ids.append(f"arm{k}_in_{i}")
        for i in range(n):  # outgoing: along -x at y > 0, its left towards -y
            y = (i + 0.5) * w
            outgoing[k, i] = len(centers)
            centers.append(arm(along(y, False), k))
            lefts.append(arm(along(y - w / 2, False), k))
            rights.append(arm(along(y + w / 2, False), k))
            ids.append(f"arm{k}_out_{i}")
    successors: list[list[int]] = [[] for _ in centers]

    def connect(src: int, dst: int, name: str) -> int:
        h0, h3 = centers[src][-1] - centers[src][-2], centers[dst][1] - centers[dst][0]
        centers.append(_bezier(centers[src][-1], h0 / np.linalg.norm(h0), centers[dst][0], h3 / np.linalg.norm(h3)))
        lefts.append(np.zeros((0, 2)))
        rights.append(np.zeros((0, 2)))
        ids.append(name)
        successors.append([int(dst)])
        successors[src].append(len(centers) - 1)
        return len(centers) - 1

    num_plain = len(centers)
    straight, left, right = np.zeros((4, n), np.int64), np.zeros(4, np.int64), np.zeros(4, np.int64)
    for k in range(4):
        for i in range(n):
            straight[k, i] = connect(incoming[k, i], outgoing[(k + 2) % 4, i], f"arm{k}_straight_{i}")
        left[k] = connect(incoming[k, 0], outgoing[(k + 3) % 4, 0], f"arm{k}_left")
        right[k] = connect(incoming[k, n - 1], outgoing[(k + 1) % 4, n - 1], f"arm{k}_right")
    num_lanes = len(centers)
    left_nb, right_nb = [[] for _ in range(num_lanes)], [[] for _ in range(num_lanes)]
    for table in (incoming, outgoing):  # in both directions lane i - 1 (nearer the centre line) is to the left
        for k in range(4):
            for i in range(n - 1):
                right_nb[table[k, i]].append(int(table[k, i + 1]))
                left_nb[table[k, i + 1]].append(int(table[k, i]))
    connector = np.arange(num_lanes) >= num_plain
    lanes = Lanes.build(
        ids=ids,
        centerlines=centers,
        left_boundaries=lefts,
        right_boundaries=rights,
        speed_limit=np.full(num_lanes, speed_limit),
        is_intersection=connector,
        is_connector=connector,
        successors=successors,
        left_neighbors=left_nb,
        right_neighbors=right_nb,
    )

    marks = [(0.0, RoadLineType.SOLID_DOUBLE_YELLOW, "centre")]
    marks += [(s * i * w, RoadLineType.BROKEN_SINGLE_WHITE, f"lane{s * i:+d}") for i in range(1, n) for s in (-1, 1)]
    road_lines = MapLines.build(
        ids=[f"arm{k}_{name}" for k in range(4) for _, _, name in marks],
        polylines=[arm(along(y, True), k) for k in range(4) for y, _, _ in marks],
        kinds=[kind for _ in range(4) for _, kind, _ in marks],
    )

    # the curb of the corner between the west and the south arm: along the west arm, a quarter circle, down the
    # south arm; its offset by the sidewalk width bounds the sidewalk
    r = curb_radius
    run = np.arange(-arm_length, -half - r, spacing)
    theta = np.linspace(np.pi / 2, 0.0, 13)[:, None]
    centre = np.array([-half - r, -half - r])

    def corner(offset: float) -> np.ndarray:
        fillet = centre + max(r - offset, 0.5) * np.concatenate([np.cos(theta), np.sin(theta)], 1)
        first = np.stack([run, np.full_like(run, -half - offset)], 1)
        last = np.stack([np.full_like(run, -half - offset), run[::-1]], 1)
        return np.concatenate([first, fillet, last])

    curb, outer = corner(0.0), corner(sidewalk_width)
    road_edges = MapLines.build(
        ids=[f"curb_{k}" for k in range(4)],
        polylines=[arm(curb, k) for k in range(4)],
        kinds=[RoadEdgeType.BOUNDARY] * 4,
    )
    drivable = MapAreas(  # the four curbs in turn run counter-clockwise; the arm ends close the ring
        ids=["junction"],
        kinds=[0],
        polygons=Polygons.from_exteriors([np.concatenate([arm(curb, k) for k in range(4)])]),
    )
    crosswalk = np.array([[-half - 4.0, -half], [-half - 1.0, -half], [-half - 1.0, half], [-half - 4.0, half]])
    sidewalk = np.concatenate([curb, outer[::-1]])
    box = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    areas = MapAreas.build(
        ids=["junction_box"] + [f"sidewalk_{k}" for k in range(4)],
        exteriors=[box] + [arm(sidewalk, k) for k in range(4)],
        kinds=[AreaType.INTERSECTION] + [AreaType.WALKWAY] * 4,
    )
    stop_line = np.array([[-r_stop, -half], [-r_stop, 0.0]])
    signs = MapPoints.empty()
    if stop_signs:
        signs = MapPoints(  # each controls its arm's incoming lanes
            ids=[f"stop_sign_{k}" for k in range(4)],
            xy=np.stack([arm(np.array([-r_stop, -half - 1.5]), k) for k in range(4)]),
            lanes=Adjacency.from_lists(incoming.tolist()),
        )
    roadmap = RoadMap(
        lanes=lanes,
        road_lines=road_lines,
        road_edges=road_edges,
        stop_lines=MapLines.build(ids=[f"stop_{k}" for k in range(4)], polylines=[arm(stop_line, k) for k in range(4)]),
        crosswalks=MapAreas.build(
            ids=[f"crosswalk_{k}" for k in range(4)], exteriors=[arm(crosswalk, k) for k in range(4)]
        ),
        drivable_areas=drivable,
        areas=areas,
        stop_signs=signs,
        drivable_source=int(DrivableSource.SOURCE),
    )
    stops = lanes.centerlines.points[lanes.centerlines.offsets[1:][incoming] - 1]  # (4, n, 2) incoming lane ends
    return Intersection(roadmap, incoming, outgoing, straight, left, right, stops)


def intersection_lights(
    junction: Intersection, num_steps: int, green: int = 60, yellow: int = 20, all_red: int = 10, start: int = 0
) -> TrafficLights:
    """Fixed-time signals on every incoming lane: the east-west arms (0, 2) and the north-south arms (1, 3) take
    turns, each phase `green`, then `yellow`, then `all_red` steps; step 0 is `start` steps into the east-west
    green."""
    phase = green + yellow + all_red
    t = np.arange(num_steps) + start

    def states(offset: int) -> np.ndarray:
        u = (t - offset) % (2 * phase)
        return np.where(u < green, SignalState.GREEN, np.where(u < green + yellow, SignalState.YELLOW, SignalState.RED))

    east_west, north_south = states(0), states(phase)
    n = junction.incoming.shape[1]
    per_arm = np.stack([east_west, north_south, east_west, north_south])  # (4, T)
    return TrafficLights(
        lane_index=junction.incoming.reshape(-1),
        state=np.repeat(per_arm, n, axis=0),
        stop_point=junction.stop_points.reshape(-1, 2),
    )


def highway_scene(scenario_id: str = "highway") -> Scenario:
    """A four-lane one-way road with traffic: the ego in lane 1 at 11 m/s, a car ahead changing from lane 1 to 2,
    another merging from lane 0 into lane 1 ahead of a lane closure (cones, static objects), and a truck."""
    lane_width = 3.5
    road = straight_road(num_lanes=4, length=400.0, lane_width=lane_width, speed_limit=27.0)
    xs = np.arange(0.0, 400.0, 1.0)

    def lane_change(start: float, from_lane: int, to_lane: int, length: float = 50.0) -> np.ndarray:
        u = np.clip((xs - start) / length, 0.0, 1.0)
        return np.stack([xs, lane_width * (from_lane + (to_lane - from_lane) * (3 * u**2 - 2 * u**3))], 1)

    cones = [
        AgentSpec(x=x, y=y, type=AgentType.STATIC, length=0.4, width=0.4)
        for x, y in zip(np.linspace(150.0, 180.0, 7), np.linspace(-1.6, 1.6, 7), strict=True)
    ]
    agents = [
        AgentSpec(x=60.0, y=lane_width, speed=11.0),  # ego
        AgentSpec(path=lane_change(90.0, 1, 2), path_s=82.0, speed=13.0),
        AgentSpec(path=lane_change(105.0, 0, 1), path_s=95.0, speed=11.0),
        AgentSpec(x=30.0, y=lane_width, speed=11.0),
        AgentSpec(x=40.0, y=2 * lane_width, speed=12.0, length=12.0, width=2.5),  # a truck
        AgentSpec(x=12.0, y=2 * lane_width, speed=12.0),
        AgentSpec(x=112.0, y=2 * lane_width, speed=13.0, length=5.2, width=2.1),
        AgentSpec(x=50.0, y=3 * lane_width, speed=18.0),
        AgentSpec(x=88.0, y=3 * lane_width, speed=17.5),
        *cones,
    ]
    return make_scenario(road, agents, route_lanes=[1], scenario_id=scenario_id, map_name="highway")


def intersection_scene(scenario_id: str = "intersection") -> Scenario:
    """A signalised four-way junction: the ego turns left from the west arm on green while oncoming traffic goes
    straight on, cross traffic waits at red, pedestrians cross, a cyclist leaves eastwards."""
    junction = four_way_intersection()

    def end_of(lane: int) -> float:  # length of a lane's centreline [m]
        return float(cumulative_length(junction.map.lanes.centerlines[int(lane)])[-1])

    inc, out = junction.incoming, junction.outgoing
    pedestrian = {"type": AgentType.PEDESTRIAN, "length": 0.6, "width": 0.6}
    ego_route = [inc[0, 0], junction.left[0], out[3, 0]]
    agents = [
        AgentSpec(path=junction.path(*ego_route), path_s=end_of(inc[0, 0]) - 4.0, speed=6.0),  # ego
        AgentSpec(path=junction.path(inc[2, 1], junction.straight[2, 1], out[0, 1]), path_s=25.0, speed=9.0),
        AgentSpec(path=junction.path(inc[2, 0], junction.straight[2, 0], out[0, 0]), path_s=20.0, speed=9.5),
        AgentSpec(path=junction.path(inc[1, 0]), path_s=end_of(inc[1, 0]) - 3.0),
        AgentSpec(path=junction.path(inc[1, 1]), path_s=end_of(inc[1, 1]) - 3.0),
        AgentSpec(path=junction.path(inc[1, 1]), path_s=end_of(inc[1, 1]) - 10.5),
        AgentSpec(path=junction.path(inc[3, 1]), path_s=end_of(inc[3, 1]) - 3.0),
        AgentSpec(path=junction.path(out[1, 0]), path_s=5.0, speed=8.0, length=5.0),
        AgentSpec(x=-1.0, y=9.5, heading=np.pi, speed=1.4, **pedestrian),
        AgentSpec(x=-8.5, y=-9.5, heading=0.0, speed=1.2, **pedestrian),
        AgentSpec(x=9.5, y=-12.0, heading=np.pi / 2, **pedestrian),
        AgentSpec(path=junction.path(out[2, 1]), path_s=8.0, speed=5.0, type=AgentType.CYCLIST, length=1.8, width=0.7),
    ]
    lights = intersection_lights(junction, HISTORY_STEPS + 1 + FUTURE_STEPS, start=20)
    return make_scenario(
        junction.map, agents, traffic_lights=lights, route_lanes=ego_route, scenario_id=scenario_id, map_name="four_way"
    )


def example_scenarios() -> list[Scenario]:
    """The synthetic scenes the README's pictures are rendered from."""
    return [highway_scene(), intersection_scene()]


def random_sample(config=None, seed: int = 0, num_agents: int | None = None, num_polylines: int | None = None):
    """A random but valid training sample (the `gendrive.features.spec` contract), for model tests and benchmarks.

    A few gently curving parallel lanes along +x in the ego frame carry the agents (ego first, at the origin),
    at least 9 m apart along a lane so that no two boxes overlap at t; histories and futures follow a constant
    acceleration and yaw rate per agent, integrated at 0.01 s (independently of `gendrive.models.dynamics`).
    Some agents miss early history steps or late future steps; padding slots are zeros with valid False.

    Args:
        config: `gendrive.features.FeatureConfig` (the paper's sizes when None).
        seed: random seed.
        num_agents: valid agents (random in [2, N] when None).
        num_polylines: valid map polylines (random in [M/2, M] when None).

    Returns:
        dict of numpy arrays with the shapes of `config.shapes()`.
    """
    from gendrive.features.spec import AgentFeature, FeatureConfig, MapElement

    cfg = config or FeatureConfig()
    rng = np.random.default_rng(seed)
    shapes = cfg.shapes()
    out = {key: np.zeros(shape, np.float32) for key, shape in shapes.items()}
    n = num_agents if num_agents is not None else int(rng.integers(2, cfg.num_agents + 1))
    m = (
        num_polylines
        if num_polylines is not None
        else int(rng.integers(cfg.num_map_polylines // 2, cfg.num_map_polylines + 1))
    )
    num_lanes, lane_width, curvature = int(rng.integers(2, 5)), 3.5, rng.uniform(-0.004, 0.004)

    def lane_pose(offset, s):  # a point of the centreline `offset` lanes left of the ego's, s metres along it
        return s, offset * lane_width + 0.5 * curvature * s**2, np.arctan(curvature * s)

    # agents: the ego on lane 0 at s = 0; the others in random lanes, spaced along each lane
    lane = np.concatenate([[0], rng.integers(0, num_lanes, n - 1)])
    order = np.argsort(lane, kind="stable")
    rank = np.zeros(n, int)
    rank[order] = np.arange(n) - np.searchsorted(lane[order], lane[order])  # position within its lane
    side = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    s0 = np.where(np.arange(n) == 0, 0.0, side * ((rank + (lane != 0)) * 12.0 + rng.uniform(-1.5, 1.5, n)))
    x0, y0, h0 = lane_pose(lane, s0)
    speed0 = rng.uniform(0.0, 15.0, n)
    is_ped = (rng.random(n) < 0.1) & (np.arange(n) > 0)
    accel = rng.normal(0.0, 0.6, n)
    yaw_rate = rng.normal(0.0, 0.04, n) + curvature * speed0
    length = np.where(is_ped, 0.6, rng.uniform(4.0, 5.5, n))
    width = np.where(is_ped, 0.6, rng.uniform(1.8, 2.2, n))

    def motion(t):  # (n, T) x, y, heading, speed at times t (all >= 0 or all <= 0) relative to now
        direction = -1.0 if np.any(t < 0) else 1.0
        fine = np.arange(0.0, np.abs(t).max() + 1e-9, 0.01)
        v = np.maximum(speed0[:, None] + direction * accel[:, None] * fine, 0.0)
        h = h0[:, None] + direction * yaw_rate[:, None] * fine
        step = direction * v[:, :-1] * 0.01
        px = np.concatenate([x0[:, None], x0[:, None] + np.cumsum(step * np.cos(h[:, :-1]), 1)], 1)
        py = np.concatenate([y0[:, None], y0[:, None] + np.cumsum(step * np.sin(h[:, :-1]), 1)], 1)
        idx = np.round(np.abs(t) / 0.01).astype(int)
        return px[:, idx], py[:, idx], (h[:, idx] + np.pi) % (2 * np.pi) - np.pi, v[:, idx]

    hx, hy, hh, hv = motion(-np.arange(cfg.history_steps - 1, -1, -1) * cfg.history_interval)
    history = np.zeros((n, cfg.history_steps, len(AgentFeature)))
    history[..., AgentFeature.X], history[..., AgentFeature.Y], history[..., AgentFeature.HEADING] = hx, hy, hh
    history[..., AgentFeature.VX], history[..., AgentFeature.VY] = hv * np.cos(hh), hv * np.sin(hh)
    history[..., AgentFeature.LENGTH], history[..., AgentFeature.WIDTH] = length[:, None], width[:, None]
    first_seen = np.where((rng.random(n) < 0.2) & (np.arange(n) > 0), rng.integers(1, cfg.history_steps, n), 0)
    seen = np.arange(cfg.history_steps)[None] >= first_seen[:, None]
    out["agents"][:n] = history * seen[..., None]
    out["agents_valid"] = np.zeros(shapes["agents_valid"], bool)
    out["agents_valid"][:n] = seen
    out["agents_type"] = np.zeros(shapes["agents_type"], np.int64)
    out["agents_type"][:n] = np.where(is_ped, int(AgentType.PEDESTRIAN), int(AgentType.VEHICLE))

    na = min(n, cfg.num_predicted)
    fx, fy, fh, fv = (a[:na] for a in motion(np.arange(1, cfg.future_steps + 1) * cfg.future_interval))
    last = np.where(
        (rng.random(na) < 0.2) & (np.arange(na) > 0), rng.integers(1, cfg.future_steps, na), cfg.future_steps
    )
    observed = np.arange(cfg.future_steps)[None] < last[:, None]
    out["future"][:na] = np.stack([fx, fy, fh, fv], -1) * observed[..., None]
    out["future_valid"] = np.zeros(shapes["future_valid"], bool)
    out["future_valid"][:na] = observed

    # map: pieces of lane centrelines and of the road edges between and beside them
    def pieces(offsets, starts):  # (P,), (P,) -> (P, N_p, 3)
        s = starts[:, None] + np.linspace(0.0, cfg.polyline_length, cfg.points_per_polyline)[None]
        return np.stack(lane_pose(offsets[:, None], s), -1)

    offsets = rng.integers(0, num_lanes + 1, m) - np.where(rng.random(m) < 0.3, 0.5, 0.0)
    out["map_points"][:m] = pieces(offsets, rng.uniform(-cfg.map_radius, cfg.map_radius, m))
    points_seen = np.where(rng.random(m) < 0.2, rng.integers(2, cfg.points_per_polyline, m), cfg.points_per_polyline)
    out["map_valid"] = np.zeros(shapes["map_valid"], bool)
    out["map_valid"][:m] = np.arange(cfg.points_per_polyline)[None] < points_seen[:, None]
    out["map_points"] *= out["map_valid"][..., None]
    out["map_type"] = np.zeros(shapes["map_type"], np.int64)
    out["map_type"][:m] = np.where(offsets % 1 == 0, int(MapElement.LANE), int(MapElement.ROAD_EDGE))
    out["map_signal"] = np.zeros(shapes["map_signal"], np.int64)
    out["map_signal"][:m] = rng.integers(0, len(SignalState), m)
    out["map_speed_limit"][:m] = rng.choice([0.0, 13.9, 22.2], m)

    r = int(rng.integers(1, cfg.num_route_polylines + 1))
    out["route_points"][:r] = pieces(np.zeros(r), -10.0 + cfg.polyline_length * np.arange(r))
    out["route_valid"] = np.zeros(shapes["route_valid"], bool)
    out["route_valid"][:r] = True
    out["frame"] = np.array([rng.uniform(-1e3, 1e3), rng.uniform(-1e3, 1e3), rng.uniform(-np.pi, np.pi)])
    return out


def random_batch(config=None, batch_size: int = 2, seed: int = 0, **kwargs):
    """`batch_size` `random_sample`s (seeds seed, seed + 1, ...) collated into a dict of torch tensors."""
    from torch.utils.data import default_collate

    return default_collate([random_sample(config, seed + i, **kwargs) for i in range(batch_size)])


def move_sample(sample: dict, angle: float, shift: tuple[float, float]) -> dict:
    """The same scene under a global rotation by `angle` [rad] then a translation by `shift` [m].

    Positions, headings and velocities of agents, futures, map and route points move; padding stays zero.
    Works on numpy arrays or torch tensors (batched or not), returns the same kind.
    """
    from gendrive.features.spec import AgentFeature, FutureFeature, MapFeature

    c, s = np.cos(angle), np.sin(angle)
    out = dict(sample)

    def pose(arr, valid, x, y, h, vx=None, vy=None):
        arr = arr.clone() if hasattr(arr, "clone") else arr.copy()
        px, py = arr[..., x] * 1.0, arr[..., y] * 1.0
        arr[..., x], arr[..., y] = c * px - s * py + shift[0], s * px + c * py + shift[1]
        arr[..., h] = (arr[..., h] + angle + np.pi) % (2 * np.pi) - np.pi
        if vx is not None:
            qx, qy = arr[..., vx] * 1.0, arr[..., vy] * 1.0
            arr[..., vx], arr[..., vy] = c * qx - s * qy, s * qx + c * qy
        return arr * valid[..., None]

    A, M, Fu = AgentFeature, MapFeature, FutureFeature
    out["agents"] = pose(sample["agents"], sample["agents_valid"], A.X, A.Y, A.HEADING, A.VX, A.VY)
    out["map_points"] = pose(sample["map_points"], sample["map_valid"], M.X, M.Y, M.HEADING)
    out["route_points"] = pose(sample["route_points"], sample["route_valid"], M.X, M.Y, M.HEADING)
    out["future"] = pose(sample["future"], sample["future_valid"], Fu.X, Fu.Y, Fu.HEADING)
    return out


if __name__ == "__main__":  # python -m gendrive.testing DIR: write the example scenes as a gendrive dataset
    import argparse
    from pathlib import Path

    from gendrive.data.shards import write_shard

    parser = argparse.ArgumentParser(
        prog="python -m gendrive.testing",
        description="Write the example scenes built in code (example_scenarios) as a gendrive dataset.",
        epilog="example: python -m gendrive.testing runs/synthetic && gendrive data info runs/synthetic",
    )
    parser.add_argument("out_dir", type=Path, help="the dataset folder to write (one shard)")
    out_dir = parser.parse_args().out_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    count = write_shard(out_dir / "shard-00000.arrow", example_scenarios())
    print(f"wrote {count} scenarios to {out_dir}")

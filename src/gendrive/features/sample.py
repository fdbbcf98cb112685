"""`build_sample`: a `Scenario` at one step -> the fixed-size, ego-centric arrays of `gendrive.features.spec`.

Per sample (paper §III-A, sizes of §III-F):

- the frame: the ego's box centre and heading at the sample step (`frame`, to map back: `features.frames`);
- N agents, ego first then by distance (`features.agents`), T_h history samples every `history_interval` ending
  at the step, and the N_a first agents' T_f future states every `future_interval` after it, with validity;
- the M map pieces nearest the ego within `map_radius` (`features.map_pieces`), nearest first, with their kind,
  the traffic-light state of their lane at the step and its speed limit;
- R route pieces from the ego onwards, along the lanes it drives (`features.route`).

The intervals must be whole multiples of the scenario's `dt` (10 Hz sources: 0.5 s = 5 steps; OpenScene at 2 Hz:
1 step). `SampleBuilder` cuts the map once per scenario and then builds any number of sample steps.
"""

from __future__ import annotations

import copy

import numpy as np

from gendrive.data.scenario import Scenario
from gendrive.features.agents import agent_future, agent_history, select_agents
from gendrive.features.frames import ego_frame
from gendrive.features.map_pieces import MapPieces, map_pieces, nearest_pieces
from gendrive.features.route import RouteSelector
from gendrive.features.spec import FeatureConfig, MapFeature
from gendrive.geometry.angles import wrap_angle
from gendrive.geometry.frames import to_local


def interval_steps(interval: float, dt: float, what: str) -> int:
    """Number of scenario steps in `interval` seconds; raises ValueError unless it is a whole number >= 1."""
    steps = interval / dt
    if round(steps) < 1 or abs(steps - round(steps)) > 1e-6:
        raise ValueError(f"{what} = {interval} s is not a whole multiple of the scenario step dt = {dt} s")
    return round(steps)


def _polylines(pieces: MapPieces, ids: np.ndarray, frame: np.ndarray, rows: int) -> tuple[np.ndarray, np.ndarray]:
    """(rows, N_p, D_p) float32 local points + headings of the selected pieces, and (rows, N_p) validity."""
    num_points = pieces.pieces.points.shape[1]
    out = np.zeros((rows, num_points, len(MapFeature)), dtype=np.float32)
    xy = to_local(pieces.pieces.points[ids], frame[:2], frame[2])
    out[: len(ids), :, MapFeature.X], out[: len(ids), :, MapFeature.Y] = xy[..., 0], xy[..., 1]
    out[: len(ids), :, MapFeature.HEADING] = wrap_angle(pieces.pieces.heading[ids] - frame[2])
    valid = np.zeros((rows, num_points), dtype=bool)
    valid[: len(ids)] = True
    return out, valid


def _pad(values: np.ndarray, rows: int, dtype) -> np.ndarray:
    out = np.zeros(rows, dtype=dtype)
    out[: len(values)] = values
    return out


class SampleBuilder:
    """Builds the samples of one scenario (the map is cut and resampled once, at construction).

    Args:
        scenario: the scenario.
        config: sample sizes (the paper's by default).

    Raises:
        ValueError: an interval is not a whole multiple of the scenario's `dt`.
    """

    def __init__(self, scenario: Scenario, config: FeatureConfig | None = None):
        self.scenario = scenario
        self.config = config or FeatureConfig()
        self.history_stride = interval_steps(self.config.history_interval, scenario.dt, "history_interval")
        self.future_stride = interval_steps(self.config.future_interval, scenario.dt, "future_interval")
        self.map = map_pieces(scenario.map, self.config.polyline_length, self.config.points_per_polyline)
        self.route = RouteSelector(self.map, scenario.map.lanes, scenario.route.lane_indices, self.config)

    def for_scenario(self, scenario: Scenario) -> SampleBuilder:
        """A builder for another cut of the same scene (e.g. a planner's observation at each step: the same map
        and route, other agent tracks), reusing this builder's cut map.

        Raises:
            ValueError: `scenario` has another map, route or `dt`.
        """
        s = self.scenario
        if scenario.map is not s.map or scenario.route is not s.route or scenario.dt != s.dt:
            raise ValueError(
                f"scenario {scenario.scenario_id!r} does not share the map, route and dt of {s.scenario_id!r}"
            )
        builder = copy.copy(self)
        builder.scenario = scenario
        return builder

    def valid_steps(self, stride: float | None = None) -> np.ndarray:
        """The valid sample steps of the scenario (`sample_steps`)."""
        return sample_steps(self.scenario, self.config, stride)

    def build(self, step: int) -> dict[str, np.ndarray]:
        """The sample at `step`, exactly per `gendrive.features.spec` (keys, shapes, dtypes).

        Raises:
            ValueError: the ego is not tracked at `step`, or `step` is outside the log.
        """
        return self.build_steps(np.array([step]))[0]

    def build_steps(self, steps: np.ndarray) -> list[dict[str, np.ndarray]]:
        """The samples at `steps` ((S,) int), each as `build` gives it; the route's starting lanes are searched in
        one batch (`RouteSelector.select`).

        Raises:
            ValueError: the ego is not tracked at a step, or a step is outside the log.
        """
        s = self.scenario
        steps = np.asarray(steps, dtype=np.int64).reshape(-1)
        for step in steps.tolist():
            if not 0 <= step < s.num_steps:
                raise ValueError(f"step {step} outside the log of {s.num_steps} steps of scenario {s.scenario_id!r}")
            if not s.agents.valid[s.ego_index, step]:
                raise ValueError(f"the ego of scenario {s.scenario_id!r} is not tracked at step {step}")
        frames = ego_frame(s, steps)
        routes = self.route.select(frames)
        return [
            self._sample(step, frame, route) for step, frame, route in zip(steps.tolist(), frames, routes, strict=True)
        ]

    def _sample(self, step: int, frame: np.ndarray, route: np.ndarray) -> dict[str, np.ndarray]:
        """The sample at a valid `step` with ego frame `frame` (3,) and route pieces `route` (`RouteSelector`)."""
        cfg, s = self.config, self.scenario
        order = select_agents(s.agents, s.ego_index, step, cfg.num_agents)
        history = step - self.history_stride * np.arange(cfg.history_steps - 1, -1, -1)
        future = step + self.future_stride * np.arange(1, cfg.future_steps + 1)
        agents, agents_valid, agents_type = agent_history(s.agents, order, history, frame, cfg.num_agents)
        future_states, future_valid = agent_future(s.agents, order, future, frame, cfg.num_predicted)

        ids = nearest_pieces(self.map, frame[:2], cfg.map_radius, cfg.num_map_polylines)
        map_points, map_valid = _polylines(self.map, ids, frame, cfg.num_map_polylines)
        lane = self.map.lane[ids]
        signal = np.where(lane >= 0, s.traffic_lights.lane_states(len(s.map.lanes), step)[np.maximum(lane, 0)], 0)
        route_points, route_valid = _polylines(self.map, route, frame, cfg.num_route_polylines)
        return {
            "agents": agents,
            "agents_valid": agents_valid,
            "agents_type": agents_type,
            "map_points": map_points,
            "map_valid": map_valid,
            "map_type": _pad(self.map.kind[ids], cfg.num_map_polylines, np.int64),
            "map_signal": _pad(signal, cfg.num_map_polylines, np.int64),
            "map_speed_limit": _pad(self.map.speed_limit[ids], cfg.num_map_polylines, np.float32),
            "route_points": route_points,
            "route_valid": route_valid,
            "future": future_states,
            "future_valid": future_valid,
            "frame": frame,
        }


def build_sample(scenario: Scenario, step: int, config: FeatureConfig | None = None) -> dict[str, np.ndarray]:
    """The training sample of `scenario` at `step` (see `SampleBuilder.build`; for many steps of one scenario,
    make one `SampleBuilder` and call `build` per step, which cuts the map only once).

    Example:
        >>> from gendrive.testing import straight_road, make_scenario, AgentSpec
        >>> from gendrive.features import SMALL, build_sample
        >>> s = make_scenario(straight_road(), [AgentSpec(x=10.0, speed=10.0), AgentSpec(x=40.0, speed=8.0)])
        >>> sample = build_sample(s, s.current_index, SMALL)
        >>> sample["agents"].shape, sample["map_points"].shape
        ((32, 4, 7), (96, 10, 3))
    """
    return SampleBuilder(scenario, config).build(step)


def sample_steps(scenario: Scenario, config: FeatureConfig | None = None, stride: float | None = None) -> np.ndarray:
    """The steps of a scenario at which a sample can be built, optionally thinned to a grid.

    A step t is valid when the whole history window t - (T_h - 1) * interval ... t lies in the log, at least the
    first future sample t + interval does, and the ego is tracked at t and at one future sample at least. History
    and future may be partially valid (masked).

    Args:
        scenario: the scenario.
        config: sample sizes (the paper's by default).
        stride: None for every valid step; 0 for the scenario's `current_index` only; otherwise [s], a multiple
            of `dt`, on the grid current_index + k * stride (k any integer), so the source's own "now" is always
            among them when it is valid. When a grid (or the current step) misses every valid step of a short
            log, the valid step nearest the current one is used, so that no usable scenario is left out.

    Returns:
        (S,) int64 steps, increasing.
    """
    cfg, s = config or FeatureConfig(), scenario
    history_stride = interval_steps(cfg.history_interval, s.dt, "history_interval")
    future_stride = interval_steps(cfg.future_interval, s.dt, "future_interval")
    t = np.arange(s.num_steps)
    ego_valid = s.agents.valid[s.ego_index]
    ok = (t - (cfg.history_steps - 1) * history_stride >= 0) & (t + future_stride < s.num_steps) & ego_valid
    future = t[:, None] + future_stride * np.arange(1, cfg.future_steps + 1)[None, :]
    ok &= np.any(ego_valid[np.minimum(future, s.num_steps - 1)] & (future < s.num_steps), axis=1)
    valid = t[ok]
    if stride is not None:
        k = 0 if stride == 0 else interval_steps(stride, s.dt, "stride")
        on_grid = valid == s.current_index if k == 0 else (valid - s.current_index) % k == 0
        if on_grid.any() or not len(valid):
            return valid[on_grid].astype(np.int64)
        return valid[[np.argmin(np.abs(valid - s.current_index))]].astype(np.int64)
    return valid.astype(np.int64)

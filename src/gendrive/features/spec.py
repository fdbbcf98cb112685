"""The training-sample contract between `features` and `models` (paper §III-A and §III-F).

A sample is the scene around the ego at one time t, in the ego frame at t (origin at the ego's box centre, x
forward), as a dict of fixed-size arrays. `FeatureConfig` holds the sizes, with the paper's as defaults. Agents are
ordered ego first, then by distance to the ego at t; the first N_a agents are the ones whose futures are
generated. Channels are indexed by the IntEnums below, never by bare integers.

| key | shape | dtype | meaning |
|---|---|---|---|
| agents | (N, T_h, D_o) | float32 | history at t - (T_h-1)*interval ... t, channels `AgentFeature` |
| agents_valid | (N, T_h) | bool | |
| agents_type | (N,) | int64 | `gendrive.data.AgentType`; padding 0 |
| map_points | (M, N_p, D_p) | float32 | map polylines, channels `MapFeature` |
| map_valid | (M, N_p) | bool | |
| map_type | (M,) | int64 | `MapElement` |
| map_signal | (M,) | int64 | `gendrive.data.SignalState` of the polyline's lane at t (0 elsewhere) |
| map_speed_limit | (M,) | float32 | [m/s], 0 when unknown |
| route_points | (R, N_p, D_p) | float32 | the ego route's lane centerlines, same channels |
| route_valid | (R, N_p) | bool | |
| future | (N_a, T_f, D_f) | float32 | targets at t + interval ... t + T_f*interval, channels `FutureFeature` |
| future_valid | (N_a, T_f) | bool | |
| frame | (3,) | float64 | global x, y [m] and heading [rad] of the ego frame, to map back |

Batching stacks every key along a new leading axis B.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from enum import IntEnum
from typing import Any


class AgentFeature(IntEnum):
    """Channels of `agents` (D_o = 7), in the ego frame at t."""

    X = 0  # [m]
    Y = 1  # [m]
    HEADING = 2  # [rad]
    VX = 3  # [m/s]
    VY = 4  # [m/s]
    LENGTH = 5  # [m]
    WIDTH = 6  # [m]


class MapFeature(IntEnum):
    """Channels of `map_points` and `route_points` (D_p = 3), in the ego frame at t."""

    X = 0  # [m]
    Y = 1  # [m]
    HEADING = 2  # [rad], direction of the polyline at the point


class FutureFeature(IntEnum):
    """Channels of `future` (D_f = 4): the state the dynamics model f produces, in the ego frame at t."""

    X = 0  # [m]
    Y = 1  # [m]
    HEADING = 2  # [rad]
    SPEED = 3  # [m/s]


class MapElement(IntEnum):
    """Kinds of map polyline in `map_type`."""

    PAD = 0
    LANE = 1
    LANE_CONNECTOR = 2
    ROAD_LINE = 3
    ROAD_EDGE = 4
    CROSSWALK = 5
    STOP_LINE = 6


#: how the R route pieces of a sample are chosen (`FeatureConfig.route_order`)
ROUTE_ORDERS = ("driven", "lanes")
#: the value of each field added after configs were first saved, for a saved config that lacks it (it was built
#: before the field existed, so with this behaviour)
UNSAVED_FIELDS: dict[str, Any] = {"route_order": "lanes"}


@dataclass(frozen=True)
class FeatureConfig:
    """Sample sizes. Defaults are the paper's (§III-F "Model Parameters").

    Attributes:
        num_agents: N, agents in the scene context (ego included).
        history_steps: T_h, history samples ending at t (2 s at 0.5 s in the paper).
        history_interval: spacing of history samples [s].
        num_map_polylines: M, map polylines nearest the ego.
        points_per_polyline: N_p, points per polyline.
        polyline_length: map polylines are cut into pieces at most this long [m] before resampling.
        map_radius: polylines farther than this from the ego are dropped [m].
        num_route_polylines: R, route polylines.
        num_predicted: N_a, agents whose futures are generated (the N_a nearest, ego first).
        future_steps: T_f, future samples (5 s at 0.5 s).
        future_interval: spacing of future samples [s].
        route_order: how the R route pieces are chosen (`gendrive.features.route`): `driven` (the default), the
            pieces of the lane sequence the ego drives from where it is (its starting lane, the route's lanes
            along successors, then the straightest successors); `lanes` (the behaviour before this option; a saved
            config without it means this), every route lane's pieces lane by lane in route order, from the piece
            nearest the ego on.
    """

    num_agents: int = 100
    history_steps: int = 4
    history_interval: float = 0.5
    num_map_polylines: int = 350
    points_per_polyline: int = 20
    polyline_length: float = 30.0
    map_radius: float = 120.0
    num_route_polylines: int = 30
    num_predicted: int = 50
    future_steps: int = 10
    future_interval: float = 0.5
    route_order: str = "driven"

    def __post_init__(self) -> None:
        if self.route_order not in ROUTE_ORDERS:
            raise ValueError(f"route_order must be one of {', '.join(ROUTE_ORDERS)}, got {self.route_order!r}")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FeatureConfig:
        """The config saved as `data` (`dataclasses.asdict`); a field it lacks takes its `UNSAVED_FIELDS` value,
        so an old cache or checkpoint is featurised as it was built.

        Raises:
            ValueError: `data` has a key that is no field.
        """
        names = {f.name for f in fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ValueError(f"{cls.__name__} has no field(s) {sorted(unknown)}")
        return cls(**{**UNSAVED_FIELDS, **data})

    @property
    def agent_dim(self) -> int:
        return len(AgentFeature)

    @property
    def map_dim(self) -> int:
        return len(MapFeature)

    @property
    def future_dim(self) -> int:
        return len(FutureFeature)

    def shapes(self) -> dict[str, tuple[int, ...]]:
        """The shape of every sample key (without the batch axis)."""
        return {
            "agents": (self.num_agents, self.history_steps, self.agent_dim),
            "agents_valid": (self.num_agents, self.history_steps),
            "agents_type": (self.num_agents,),
            "map_points": (self.num_map_polylines, self.points_per_polyline, self.map_dim),
            "map_valid": (self.num_map_polylines, self.points_per_polyline),
            "map_type": (self.num_map_polylines,),
            "map_signal": (self.num_map_polylines,),
            "map_speed_limit": (self.num_map_polylines,),
            "route_points": (self.num_route_polylines, self.points_per_polyline, self.map_dim),
            "route_valid": (self.num_route_polylines, self.points_per_polyline),
            "future": (self.num_predicted, self.future_steps, self.future_dim),
            "future_valid": (self.num_predicted, self.future_steps),
            "frame": (3,),
        }


#: A small config for CPU training in minutes (the demo and the tests).
SMALL = FeatureConfig(
    num_agents=32, num_map_polylines=96, points_per_polyline=10, num_route_polylines=8, num_predicted=16
)

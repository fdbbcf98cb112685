"""The look of gendrive's figures: one palette and one set of line widths for every bird's-eye view.

Agent colours follow the Okabe-Ito colour-blind-safe palette (Okabe & Ito, "Color Universal Design", 2008) where
they can; the map is drawn in greys so that agents, plans and signals carry the colour.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from matplotlib.colors import to_rgba

from gendrive.data.roadmap import AreaType, SignalState
from gendrive.data.scenario import AgentType

#: Drawing order (matplotlib zorder) of every layer of a bird's-eye view, bottom to top.
Z = {
    "walkway": 0.5,
    "drivable": 1.0,
    "area": 1.1,
    "crosswalk": 1.5,
    "route": 1.8,
    "lane": 2.0,
    "road_line": 2.2,
    "edge": 2.4,
    "stop_line": 2.5,
    "signal": 2.6,
    "stop_sign": 2.7,
    "trail": 3.0,
    "plan": 3.5,
    "scene": 3.6,
    "agent": 4.0,
    "ego": 4.5,
    "heading": 4.6,
    "text": 6.0,
}


@dataclass(frozen=True)
class BevStyle:
    """Colours (any matplotlib colour spec) and sizes of a bird's-eye view. Widths are in points, sizes in metres.

    Attributes:
        background: off-road colour.
        road: drivable-area fill.
        area_colors: fill of other map areas by `AreaType` value (missing kinds are not drawn).
        lane: lane centrelines and their direction chevrons.
        lane_width: centreline width [pt].
        lane_style: centreline line style (a matplotlib linestyle: "solid", "dotted", ...).
        connector_alpha: opacity of junction connectors' centrelines.
        chevron_spacing: distance between direction chevrons along a lane [m].
        chevron_size: chevron half-length along the lane [m].
        white_line, yellow_line: painted road-line colours.
        line_width: road-line width [pt] (double lines are drawn 2.6 times as wide with a gap).
        edge: road-edge colour; edge_width [pt].
        crosswalk: crosswalk stripe (hatch) colour.
        stop_line: stop-line colour; stop_line_width [pt].
        stop_sign: stop-sign fill; stop_sign_radius [m].
        signal_colors: traffic-light colours by `SignalState` value.
        signal_size: (along, across) the lane [m] of a traffic-light bar.
        agent_colors: box fill by `AgentType` value.
        ego: the ego's highlight colour.
        agent_edge_darken: edge colour = fill times this factor.
        default_sizes: (length, width) [m] by `AgentType` value for agents whose size is unknown (0).
        history_width, future_width: trail widths [pt]; history_alpha, future_alpha: trail opacity at the
            current step (history fades in towards it, the future fades out from it).
        route: colour of the ego-route band; route_width [pt]; route_alpha.
        plan_width: width of overlaid ego plans [pt]; scene_width for generated scenes' agents.
        text: annotation colour; font_size [pt].
    """

    background: str = "#ffffff"
    road: str = "#dfe1e5"
    area_colors: dict[int, str] = field(
        default_factory=lambda: {
            int(AreaType.WALKWAY): "#eef0f2",
            int(AreaType.CARPARK): "#e8e9ec",
            int(AreaType.DRIVEWAY): "#e6e8eb",
            int(AreaType.SPEED_BUMP): "#c9ccd2",
            int(AreaType.INTERSECTION): "#d9dbe0",
        }
    )
    lane: str = "#aeb3bc"
    lane_width: float = 0.6
    lane_style: str = "solid"
    connector_alpha: float = 0.55
    chevron_spacing: float = 12.0
    chevron_size: float = 0.7
    white_line: str = "#ffffff"
    yellow_line: str = "#e3b505"
    line_width: float = 1.0
    edge: str = "#5f6670"
    edge_width: float = 1.2
    crosswalk: str = "#ffffff"
    stop_line: str = "#ffffff"
    stop_line_width: float = 2.4
    stop_sign: str = "#c62828"
    stop_sign_radius: float = 0.9
    signal_colors: dict[int, str] = field(
        default_factory=lambda: {
            int(SignalState.UNKNOWN): "#9e9e9e",
            int(SignalState.GREEN): "#2e9d4a",
            int(SignalState.YELLOW): "#f2b600",
            int(SignalState.RED): "#d32f2f",
        }
    )
    signal_size: tuple[float, float] = (1.0, 3.0)
    agent_colors: dict[int, str] = field(
        default_factory=lambda: {
            int(AgentType.VEHICLE): "#5b84b1",
            int(AgentType.PEDESTRIAN): "#cc79a7",
            int(AgentType.CYCLIST): "#009e73",
            int(AgentType.STATIC): "#8c8c8c",
            int(AgentType.OTHER): "#b3a58b",
        }
    )
    ego: str = "#d55e00"
    agent_edge_darken: float = 0.6
    default_sizes: dict[int, tuple[float, float]] = field(
        default_factory=lambda: {
            int(AgentType.VEHICLE): (4.5, 2.0),
            int(AgentType.PEDESTRIAN): (0.6, 0.6),
            int(AgentType.CYCLIST): (1.8, 0.7),
            int(AgentType.STATIC): (0.5, 0.5),
            int(AgentType.OTHER): (1.0, 1.0),
        }
    )
    history_width: float = 2.0
    future_width: float = 1.0
    history_alpha: float = 0.6
    future_alpha: float = 0.45
    route: str = "#d55e00"
    route_width: float = 7.0
    route_alpha: float = 0.12
    plan_width: float = 1.8
    scene_width: float = 0.9
    text: str = "#4a4f57"
    font_size: float = 8.0

    def agent_rgba(self, types: np.ndarray) -> np.ndarray:
        """(A, 4) fill colours of agents of the given `AgentType` values (unknown values get OTHER's)."""
        table = self._type_table({k: to_rgba(v) for k, v in self.agent_colors.items()}, to_rgba("#b3a58b"))
        return table[np.clip(np.asarray(types, dtype=np.int64), 0, len(table) - 1)]

    def agent_sizes(self, types: np.ndarray, length: np.ndarray, width: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(A,) box length and width [m], the type's default where the source gives 0."""
        table = self._type_table({k: v for k, v in self.default_sizes.items()}, (1.0, 1.0))
        defaults = table[np.clip(np.asarray(types, dtype=np.int64), 0, len(table) - 1)]
        length = np.where(np.asarray(length) > 0, length, defaults[:, 0])
        width = np.where(np.asarray(width) > 0, width, defaults[:, 1])
        return length, width

    def signal_rgba(self, states: np.ndarray) -> np.ndarray:
        """(L, 4) colours of the given `SignalState` values."""
        table = self._type_table({k: to_rgba(v) for k, v in self.signal_colors.items()}, to_rgba("#9e9e9e"))
        return table[np.clip(np.asarray(states, dtype=np.int64), 0, len(table) - 1)]

    def darker(self, rgba: np.ndarray) -> np.ndarray:
        """Edge colours: fills (..., 4) darkened by `agent_edge_darken`, alpha kept."""
        out = np.array(rgba, dtype=np.float64, copy=True)
        out[..., :3] *= self.agent_edge_darken
        return out

    @staticmethod
    def _type_table(colors: dict[int, tuple], fallback: tuple) -> np.ndarray:
        size = max(colors, default=0) + 1
        table = np.array([colors.get(k, fallback) for k in range(size)], dtype=np.float64)
        return table


DEFAULT_STYLE = BevStyle()

"""The static half of a bird's-eye view: drivable area, areas, crosswalks, lanes, lines, edges, stop lines and signs.

Every element kind is one collection (or one compound path), never one artist per element, and elements whose
bounding box misses the drawn region are culled before anything reaches matplotlib.

The drivable area drawn is the one the metrics judge by (`gendrive.data.off_road`): the map's drivable polygons,
or, on maps whose oriented road edges decide off-road (Waymo), the region where the signed distance to the road
edges is <= 0, contoured on a grid of `ROAD_GRID_CELL` m cells (at most `ROAD_GRID_CELLS` a side) over the view.
"""

from __future__ import annotations

import contourpy
import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.patches import PathPatch
from matplotlib.path import Path
from matplotlib.transforms import Transform

from gendrive.data.off_road import decided_by_road_edges, road_edge_set
from gendrive.data.polylines import Polylines
from gendrive.data.roadmap import AreaType, RoadLineType, RoadMap
from gendrive.report.packing import (
    arc_marks,
    element_bounds,
    in_region,
    polygon_bounds,
    polygons_path,
    split_polylines,
)
from gendrive.report.style import BevStyle, Z

# RoadLineType -> (yellow?, broken?, double?). PASSING_DOUBLE_YELLOW (one solid, one broken line) is drawn as a
# solid double yellow line: the conservative reading of it.
_ROAD_LINE_LOOK = {
    RoadLineType.UNKNOWN: (False, False, False),
    RoadLineType.BROKEN_SINGLE_WHITE: (False, True, False),
    RoadLineType.SOLID_SINGLE_WHITE: (False, False, False),
    RoadLineType.SOLID_DOUBLE_WHITE: (False, False, True),
    RoadLineType.BROKEN_SINGLE_YELLOW: (True, True, False),
    RoadLineType.BROKEN_DOUBLE_YELLOW: (True, True, True),
    RoadLineType.SOLID_SINGLE_YELLOW: (True, False, False),
    RoadLineType.SOLID_DOUBLE_YELLOW: (True, False, True),
    RoadLineType.PASSING_DOUBLE_YELLOW: (True, False, True),
}
_DOUBLE_SCALE = 2.6  # a double line is this many single widths wide, its middle third painted road-coloured
_DASH = (4.0, 4.0)  # [pt] on, off of a broken line
ROAD_GRID_CELL = 0.5  # [m] finest grid the road-edge drivable area is contoured on (linear interpolation between)
ROAD_GRID_CELLS = 300  # at most this many cells along a side of that grid


def _dashes(broken: bool, width: float):
    # matplotlib scales dash patterns by the line width; divide so that every broken line has the same dashes
    return (0, (_DASH[0] / width, _DASH[1] / width)) if broken else "solid"


def draw_map(
    ax: Axes, roadmap: RoadMap, *, transform: Transform, style: BevStyle, region: np.ndarray | None = None
) -> list[Artist]:
    """Draw a road map's static elements.

    Args:
        ax: the axes to draw on.
        roadmap: the map, in the scenario's global frame.
        transform: global frame -> display (the view's frame change followed by `ax.transData`).
        style: colours and widths.
        region: (4,) min_x, min_y, max_x, max_y [m] of the area that can be seen; elements entirely outside
            are not drawn. None draws everything.

    Returns:
        The artists added, bottom to top.
    """
    artists = [
        *_areas(roadmap, style, region, transform),
        *_lanes(roadmap, style, region, transform),
        *_road_lines(roadmap, style, region, transform),
        *_lines_of(roadmap.road_edges.polylines, style.edge, style.edge_width, "edge", region, transform),
        *_lines_of(
            roadmap.stop_lines.polylines, style.stop_line, style.stop_line_width, "stop_line", region, transform
        ),
        *_stop_signs(roadmap, style, region, transform),
    ]
    for artist in artists:
        if isinstance(artist, PathPatch):
            ax.add_artist(artist)
        else:
            ax.add_collection(artist, autolim=False)
    return sorted(artists, key=lambda a: a.get_zorder())


def _areas(roadmap: RoadMap, style: BevStyle, region, transform: Transform) -> list[Artist]:
    """Other areas (walkways, car parks, ...: beside the road; speed bumps: on it), the drivable area, crosswalks."""
    out: list[Artist] = []
    areas = roadmap.areas
    if len(areas):
        keep = in_region(polygon_bounds(areas.polygons), region)
        for kind, color in style.area_colors.items():
            path = polygons_path(areas.polygons, keep & (areas.kinds == kind))
            if path is not None:
                z = Z["area"] if kind == AreaType.SPEED_BUMP else Z["walkway"]
                out.append(PathPatch(path, facecolor=color, edgecolor="none", zorder=z, transform=transform))
    if decided_by_road_edges(roadmap):
        path = road_edge_surface(roadmap, region)
    else:
        drivable = roadmap.drivable_areas.polygons
        path = polygons_path(drivable, in_region(polygon_bounds(drivable), region))
    if path is not None:
        out.append(PathPatch(path, facecolor=style.road, edgecolor="none", zorder=Z["drivable"], transform=transform))
    crosswalks = roadmap.crosswalks.polygons
    path = polygons_path(crosswalks, in_region(polygon_bounds(crosswalks), region))
    if path is not None:
        # the hatch takes the edge colour: white zebra stripes, outlined
        out.append(
            PathPatch(
                path,
                facecolor="none",
                edgecolor=style.crosswalk,
                hatch="/////",
                linewidth=0.6,
                zorder=Z["crosswalk"],
                transform=transform,
            )
        )
    return out


def road_edge_surface(roadmap: RoadMap, region: np.ndarray | None) -> Path | None:
    """The region on the road side of the road edges (signed distance <= 0) within `region`, as one compound path."""
    box = roadmap.bounds() if region is None else np.asarray(region, np.float64)
    if box is None:
        return None
    span = float(max(box[2] - box[0], box[3] - box[1]))
    cell = max(ROAD_GRID_CELL, span / ROAD_GRID_CELLS)
    xs = np.arange(box[0], box[2] + cell, cell)
    ys = np.arange(box[1], box[3] + cell, cell)
    gx, gy = np.meshgrid(xs, ys)
    distance = road_edge_set(roadmap).signed_distance(np.stack([gx.ravel(), gy.ravel()], axis=-1))
    field = np.minimum(distance, 1e6).reshape(gx.shape)
    generator = contourpy.contour_generator(xs, ys, field, fill_type=contourpy.FillType.ChunkCombinedCode)
    points, codes = generator.filled(-np.inf, 0.0)
    if not points or points[0] is None:
        return None
    return Path(points[0], codes[0])


def _lanes(roadmap: RoadMap, style: BevStyle, region, transform: Transform) -> list[Artist]:
    """Lane centrelines (thin) with direction chevrons on ordinary lanes (junction connectors get none)."""
    lanes = roadmap.lanes
    keep = in_region(element_bounds(lanes.centerlines), region)
    out: list[Artist] = []
    for connectors, alpha in ((False, 1.0), (True, style.connector_alpha)):
        segments = split_polylines(lanes.centerlines, keep & (lanes.is_connector == connectors))
        if segments:
            lines = _lines(segments, style.lane, style.lane_width, style.lane_style, Z["lane"], transform)
            lines.set_alpha(alpha)
            out.append(lines)
    xy, heading = arc_marks(lanes.centerlines, keep & ~lanes.is_connector, style.chevron_spacing)
    if len(xy):
        a = style.chevron_size
        shape = np.array([[-a, 0.9 * a], [0.0, 0.0], [-a, -0.9 * a]])  # a ">" pointing along the lane
        c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
        chevrons = np.stack(
            [xy[:, None, 0] + c * shape[:, 0] - s * shape[:, 1], xy[:, None, 1] + s * shape[:, 0] + c * shape[:, 1]],
            axis=-1,
        )
        out.append(_lines(chevrons, style.lane, style.lane_width * 1.4, "solid", Z["lane"] + 0.01, transform))
    return out


def _road_lines(roadmap: RoadMap, style: BevStyle, region, transform: Transform) -> list[Artist]:
    """Painted lines, one collection per `RoadLineType` present (two for double lines: paint, then the gap)."""
    out: list[Artist] = []
    lines = roadmap.road_lines
    keep = in_region(element_bounds(lines.polylines), region)
    for kind, (yellow, broken, double) in _ROAD_LINE_LOOK.items():
        segments = split_polylines(lines.polylines, keep & (lines.kinds == kind))
        if not segments:
            continue
        color = style.yellow_line if yellow else style.white_line
        width = style.line_width * (_DOUBLE_SCALE if double else 1.0)
        out.append(_lines(segments, color, width, _dashes(broken, width), Z["road_line"], transform))
        if double:
            gap = style.line_width * (_DOUBLE_SCALE - 2.0)
            out.append(_lines(segments, style.road, gap, _dashes(broken, gap), Z["road_line"] + 0.01, transform))
    return out


def _lines_of(polylines: Polylines, color: str, width: float, layer: str, region, transform) -> list[Artist]:
    segments = split_polylines(polylines, in_region(element_bounds(polylines), region))
    return [_lines(segments, color, width, "solid", Z[layer], transform)] if segments else []


def _stop_signs(roadmap: RoadMap, style: BevStyle, region, transform: Transform) -> list[Artist]:
    """Stop signs as red octagons of `style.stop_sign_radius` metres."""
    xy = roadmap.stop_signs.xy
    keep = in_region(np.concatenate([xy, xy], axis=1), region)
    if not keep.any():
        return []
    angles = np.pi / 8 + np.arange(8) * np.pi / 4
    octagon = style.stop_sign_radius * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    return [
        PolyCollection(
            xy[keep][:, None, :] + octagon[None],
            facecolors=style.stop_sign,
            edgecolors="white",
            linewidths=0.8,
            zorder=Z["stop_sign"],
            transform=transform,
        )
    ]


def _lines(segments, color, width: float, linestyle, zorder: float, transform: Transform) -> LineCollection:
    return LineCollection(
        segments,
        colors=color,
        linewidths=width,
        linestyles=linestyle,
        capstyle="butt",
        joinstyle="round",
        zorder=zorder,
        transform=transform,
    )

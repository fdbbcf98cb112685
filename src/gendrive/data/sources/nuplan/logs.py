"""The nuPlan log source: a `.db` log and its city map -> nuPlan-style 10 Hz scenarios.

A log (20 Hz) is sliced into scenarios of `history_s` (2 s) before the current frame and `future_s` (15 s) after
it, at 10 Hz (171 steps). nuplan-devkit extracts 15 s per tagged event (`scenario_mapping/
nuplan_scenario_mapping.yaml`: `[15.0, -3.0]`, i.e. from 3 s before the tag) and planners look 2 s back from the
first iteration; gendrive's current frame is the tagged frame shifted by `tag_offset_s` (0 by default, -3 for the
devkit's extraction):

- by default one scenario per tagged frame: every `lidar_pc` that has `scenario_tag` rows gives a current frame,
  its tags (all types at that frame, sorted) become `Scenario.tags`. Where the devkit makes one scenario per
  (tag type, frame) pair, gendrive makes one per frame with all its types. `min_tag_interval_s` thins current
  frames that follow the previous kept one too closely (the devkit's `timestamp_threshold_s`, across types);
- with `stride_s`, current frames every `stride_s` seconds instead, each with the tags within half a stride.

Only frames whose whole window lies inside the log become scenarios (the devkit, too, requires the history and
future to exist); how many tagged frames that rule set aside is logged. Scenarios that fail validation (e.g. a NaN
ego pose at the current frame) are reported together in one `ReadError` after the good ones were yielded.

The map is found as `locate` describes (`maps_root`, `NUPLAN_MAPS_ROOT`, `<dataset>/maps`, `~/nuplan/dataset/maps`);
without it the log cannot be read unless `require_map=False`, which yields map-less scenarios. These readers are
tested on fixture files that follow the published schemas (tests/data/nuplan_fixtures.py), not on real nuPlan
data, which is not available here.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gendrive.data.errors import ReadError
from gendrive.data.options import replace_fields
from gendrive.data.scenario import Scenario
from gendrive.data.sources.assemble import EgoRule
from gendrive.data.sources.base import Source
from gendrive.data.sources.nuplan.assemble import FrameInfo, WindowedLogConfig, build_scenarios, nearest, stride_frames
from gendrive.data.sources.nuplan.db import read_log
from gendrive.data.sources.nuplan.locate import find_map
from gendrive.data.sources.nuplan.map import CityMap, load_city_map

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class NuPlanConfig(WindowedLogConfig):
    """How the nuPlan log reader slices logs and finds maps.

    Attributes:
        maps_root: folder holding `nuplan-maps-v1.0.json` and `<location>/<version>/map.gpkg`; None looks it up
            (see `gendrive.data.sources.nuplan.locate`).
        history_s: history before the current frame [s] (nuPlan: 2).
        future_s: future after the current frame [s] (nuPlan: 15).
        stride_s: None to cut one scenario per tagged frame; a number to cut one every `stride_s` seconds [s].
        tag_offset_s: with tags, the current frame is the tagged one shifted by this [s] (-3 is the devkit's
            extraction offset).
        min_tag_interval_s: with tags, the least time between two kept tagged frames [s]; None keeps them all.
        map_margin_m: the map crop keeps this much around the ego's positions in the window [m].
        max_gap_s: the largest gap between 20 Hz samples that is interpolated across [s].
        require_map: when False, a log whose map cannot be found still yields (map-less) scenarios.
    """

    maps_root: str | None = None
    history_s: float = 2.0
    future_s: float = 15.0
    stride_s: float | None = None
    tag_offset_s: float = 0.0
    min_tag_interval_s: float | None = None
    map_margin_m: float = 100.0
    max_gap_s: float = 0.25
    require_map: bool = True


def city_map_for(location: str, path: Path, maps_root: str | None, require_map: bool) -> CityMap | None:
    """The loaded city map of a log, or None when it is missing and not required."""
    try:
        return load_city_map(find_map(location, path, maps_root))
    except ReadError:
        if require_map:
            raise
        log.warning("%s: no map for %r, reading without a map", path, location)
        return None


def thin(times: np.ndarray, frames: np.ndarray, min_interval: float | None) -> np.ndarray:
    """Frames (sorted) with those closer than `min_interval` seconds to the previous kept one removed."""
    if min_interval is None or len(frames) == 0:
        return frames
    kept = [int(frames[0])]
    for f in frames[1:]:
        if times[f] - times[kept[-1]] >= min_interval:
            kept.append(int(f))
    return np.asarray(kept, dtype=np.int64)


def read_nuplan_log(path: str | Path, config: NuPlanConfig | None = None) -> Iterator[Scenario]:
    """Yield the scenarios of one nuPlan `.db` log (see the module docstring).

    Raises:
        ReadError: the log or its map cannot be read, it yields no scenario, or some scenarios were invalid (after
            the valid ones were yielded).
    """
    config = config or NuPlanConfig()
    path = Path(path)
    nuplan_log = read_log(path)
    tracks = nuplan_log.tracks
    window = config.window
    city = city_map_for(nuplan_log.location, path, config.maps_root, config.require_map)
    if config.stride_s is not None:
        frames = stride_frames(tracks.times, window, config.stride_s)
        half = config.stride_s / 2
    else:
        tagged = np.unique(nuplan_log.tag_frame)
        if len(tagged) == 0:
            raise ReadError(path, "the log has no scenario tags; slice it at a fixed stride instead (stride_s)")
        current = nearest(tracks.times, tracks.times[tagged] + config.tag_offset_s)
        fits = window.fits(tracks.times, current)
        if not fits.all():
            log.info("%s: %d of %d tagged frames lack a full window, skipped", path, int((~fits).sum()), len(tagged))
        frames = thin(tracks.times, current[fits], config.min_tag_interval_s)
        tag_of = dict(zip(current[fits].tolist(), tagged[fits].tolist(), strict=True))
        half = 0.0
    tag_time = tracks.times[nuplan_log.tag_frame]

    def describe(frame: int) -> FrameInfo:
        near = np.abs(tag_time - tracks.times[frame]) <= half + 1e-9 if half else nuplan_log.tag_frame == tag_of[frame]
        scene = int(nuplan_log.frame_scene[frame])
        token = str(tracks.tokens[frame])
        roadblocks = nuplan_log.scene_roadblocks[scene] if scene >= 0 else []
        agents = zip(nuplan_log.tag_type[near].tolist(), nuplan_log.tag_agent[near].tolist(), strict=True)
        return FrameInfo(
            scenario_id=f"{nuplan_log.log_name}_{token}",
            roadblock_ids=roadblocks,
            goal=nuplan_log.scene_goal[scene] if scene >= 0 else np.full(2, np.nan),
            tags=tuple(sorted(set(nuplan_log.tag_type[near].tolist()))),
            metadata={
                "source_file": str(path),
                "log_name": nuplan_log.log_name,
                "token": token,
                "scene_token": str(nuplan_log.scene_tokens[scene]) if scene >= 0 else "",
                "vehicle": nuplan_log.vehicle,
                "route_roadblock_ids": roadblocks,
                "tag_agents": {k: v for k, v in agents if v},
                "ego_rule": EgoRule.LOGGED,  # ego_pose, moved from the rear axle to the box centre (db.py)
                "map_file": str(city.path) if city is not None else "",
                "reader_config": asdict(config),
            },
        )

    yield from build_scenarios(path, tracks, frames, window, city, "nuplan", nuplan_log.location, describe)


class NuPlanLogSource(Source):
    """nuPlan `.db` log files (SQLite), read with `read_nuplan_log`."""

    name = "nuplan"
    description = "nuPlan log databases (.db, SQLite) with their .gpkg city maps, sliced into 2 s + 15 s scenarios"

    def __init__(self, config: NuPlanConfig | None = None):
        self.config = config or NuPlanConfig()

    def with_options(self, **options: Any) -> NuPlanLogSource:
        """A copy reading with these fields of `NuPlanLogSource.config` replaced."""
        return NuPlanLogSource(replace_fields(self.config, options, f"format {self.name!r}"))

    def claims(self, path: Path) -> bool:
        return path.is_file() and path.suffix == ".db"

    def read(self, path: Path) -> Iterator[Scenario]:
        yield from read_nuplan_log(path, self.config)

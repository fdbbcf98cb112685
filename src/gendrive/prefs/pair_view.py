"""What a judge sees of a pair: each side's ego plan as waypoints, and each side as a bird's-eye picture.

The format is the one of the paper's GPT-4o prompt (Gen-Drive §III-D and its project page): the ego plan as T_f = 10
waypoints (x, y, heading, vx, vy) at 2 Hz in the ego frame at t, and one picture per generated scene, 100 m x 100 m
with the ego at the centre: the ego's box orange, its generated plan green, the other agents as blue boxes with their
generated futures orange, lane centrelines black dotted, the drivable area grey. The pictures are drawn by the report
layer's bird's-eye renderer (`gendrive.report.bev.render_scene`) with `PAIR_STYLE`, in the ego frame at t (the ego
drives towards +x, to the right; +y is up), so that the waypoints' coordinates read straight off the picture. The
`vlm` judge and the labelling page show the same pictures.
"""

from __future__ import annotations

import io

import numpy as np

from gendrive.data.scenario import AgentType
from gendrive.features.frames import to_global
from gendrive.features.spec import FutureFeature
from gendrive.prefs.scene import GeneratedScene
from gendrive.report.bev import View, make_figure, render_scene
from gendrive.report.overlays import Plans, Scenes
from gendrive.report.style import BevStyle

#: half the side of the pictured square [m] (the paper's 100 m x 100 m around the ego)
HALF_SIZE = 50.0
#: dots per inch of the pictures (only the font and line sizes depend on it: the size is given in pixels)
DPI = 100
#: the colours of the paper's prompt
EGO_ORANGE, PLAN_GREEN, AGENT_BLUE = "#ff7f0e", "#2ca02c", "#1f77b4"
#: the pictures' look: every other agent blue, the ego orange, dotted black centrelines on a grey drivable area
PAIR_STYLE = BevStyle(
    road="#c8c8c8",
    lane="#000000",
    lane_style="dotted",
    lane_width=0.9,
    agent_colors={int(t): AGENT_BLUE for t in AgentType},
    ego=EGO_ORANGE,
    plan_width=2.2,
    scene_width=1.2,
    font_size=11.0,
)
#: the columns of `plan_waypoints`
WAYPOINT_FIELDS = ("x", "y", "heading", "vx", "vy")


def _check_sample(scene: GeneratedScene, sample: int) -> int:
    if not 0 <= int(sample) < scene.num_samples:
        raise ValueError(f"scene {scene.key!r}: sample {sample} outside its {scene.num_samples} samples")
    return int(sample)


def plan_waypoints(scene: GeneratedScene, sample: int) -> np.ndarray:
    """The ego plan of one sample as the paper's prompt gives it.

    Args:
        scene: the generated scene.
        sample: which of its S samples.

    Returns:
        (T_f, 5) float64 waypoints (x [m], y [m], heading [rad], vx [m/s], vy [m/s]) at the generator's future
        interval (T_f = 10 at 2 Hz for 5 s), in the ego frame at t; vx, vy are the velocity's components in that
        frame (speed times cos / sin of the heading).
    """
    ego = scene.states[_check_sample(scene, sample), 0]  # (T_f, 4)
    heading, speed = ego[:, FutureFeature.HEADING], ego[:, FutureFeature.SPEED]
    return np.stack(
        [ego[:, FutureFeature.X], ego[:, FutureFeature.Y], heading, speed * np.cos(heading), speed * np.sin(heading)],
        axis=-1,
    )


def pair_view(scene: GeneratedScene) -> View:
    """The pictured square: `HALF_SIZE` m to each side of the ego at t, the ego frame's x axis to the right."""
    x, y, heading = scene.frame
    return View((float(x), float(y)), HALF_SIZE, HALF_SIZE, rotation=-float(heading))


def render_sample(scene: GeneratedScene, sample: int, caption: str | None = None, size_px: int = 512) -> bytes:
    """One sample of a scene as a PNG of `size_px` x `size_px` pixels (module docstring); the same input gives the
    same bytes (matplotlib's Agg renderer, no time stamp or version in the file)."""
    sample = _check_sample(scene, sample)
    if size_px < 16:
        raise ValueError(f"size_px must be >= 16, got {size_px}")
    frame, current = scene.frame, scene.current
    ego_path = np.concatenate([current[None, 0, :2], scene.arrays["ego_dense"][sample, :, :2]], axis=0)
    others = np.flatnonzero(scene.agent_valid[1:]) + 1
    futures = np.concatenate([current[others, None, :2], scene.states[sample, others, :, :2]], axis=1)
    view = pair_view(scene)
    fig, ax = make_figure(view, size_px, DPI, PAIR_STYLE)
    render_scene(
        ax,
        scene.history(sample).scenario,  # the logged ego (the ego at t) and the generated agents, from t on
        scene.step,
        view=view,
        plans=Plans(to_global(ego_path, frame), colors=PLAN_GREEN),
        scenes=Scenes(to_global(futures, frame)[None], colors=EGO_ORANGE, alphas=1.0, ego_row=None),
        history=0.0,
        future=0.0,
        show_route=False,
        caption=caption,
        style=PAIR_STYLE,
    )
    out = io.BytesIO()
    fig.savefig(out, format="png", dpi=DPI, metadata={"Software": None})
    return out.getvalue()


def render_pair_images(scene: GeneratedScene, a: int, b: int, size_px: int = 512) -> tuple[bytes, bytes]:
    """The two sides of a pair as PNGs (bytes) of `size_px` x `size_px` pixels, captioned "A" and "B"."""
    return render_sample(scene, a, "A", size_px), render_sample(scene, b, "B", size_px)

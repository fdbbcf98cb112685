"""The Gen-Drive system diagram for the README, drawn with matplotlib from the paper's description.

Top row, planning (paper §III-A, §III-B): the scene at time t is encoded by a query-centric Transformer, a diffusion
generator denoises S joint future scenes from Gaussian noise, the scene evaluator scores them and the best scene's
ego plan is executed. Bottom row, the three training stages (§III-C to §III-E): the base diffusion model on driving
logs (Eq. 3), the reward model on pairwise preferences (Eq. 4), and DDPO fine-tuning of the denoiser with that
reward (Eq. 5-6, Algorithm 1).

Regenerate the committed picture with:

    python -m gendrive.report.diagram docs/img/system.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

from gendrive.report.overlays import SCENE_COLORS
from gendrive.report.style import DEFAULT_STYLE

WIDTH, HEIGHT = 120.0, 47.0  # canvas units; the figure keeps this aspect
_INK = "#33373d"
_MUTED = "#6b7079"
_PLAN_FILL, _PLAN_EDGE = "#e8f0f8", "#5b84b1"  # planning modules
_TRAIN_FILL, _TRAIN_EDGE = "#fbeee6", DEFAULT_STYLE.ego  # training stages
_DATA_FILL, _DATA_EDGE = "#f3f4f6", "#9aa0a8"  # data


def _box(ax: Axes, x: float, y: float, w: float, h: float, title: str, body: str, fill: str, edge: str) -> None:
    """A rounded box with a bold title line and smaller body text; (x, y) is the lower-left corner."""
    ax.add_patch(
        FancyBboxPatch(
            (x, y), w, h, boxstyle="round,pad=0.3,rounding_size=1.2", facecolor=fill, edgecolor=edge, linewidth=1.1
        )
    )
    ax.text(x + w / 2, y + h - 1.6, title, ha="center", va="top", fontsize=8.6, weight="bold", color=_INK)
    ax.text(x + w / 2, y + h - 5.2, body, ha="center", va="top", fontsize=7.2, color=_INK, linespacing=1.45)


def _arrow(ax: Axes, start, end, label: str = "", dashed: bool = False, rad: float = 0.0, color: str = _INK) -> None:
    ax.add_patch(
        FancyArrowPatch(
            start,
            end,
            arrowstyle="-|>,head_length=4,head_width=2.2",
            connectionstyle=f"arc3,rad={rad}",
            linestyle=(0, (3, 2)) if dashed else "solid",
            linewidth=1.0,
            color=color,
            shrinkA=1.5,
            shrinkB=1.5,
        )
    )
    if label:
        mid = ((start[0] + end[0]) / 2, (start[1] + end[1]) / 2)
        ax.text(mid[0] + 0.8, mid[1], label, ha="left", va="center", fontsize=6.8, color=_MUTED, style="italic")


def _scene_cards(ax: Axes, x: float, y: float, w: float, h: float) -> None:
    """Three stacked cards, each a tiny schematic of one generated scene (an ego path and two agents' paths)."""
    for i in range(3):
        cx, cy = x + 1.2 * (2 - i), y + 1.1 * i
        ax.add_patch(
            FancyBboxPatch(
                (cx, cy),
                w - 2.4,
                h - 2.2,
                boxstyle="round,pad=0.2,rounding_size=0.8",
                facecolor="white",
                edgecolor=_DATA_EDGE,
                linewidth=0.9,
            )
        )
    # the front card: a road, the ego's path bending by scene, two other agents
    fx, fy, fw, fh = x, y + 2.2, w - 2.4, h - 2.2
    ax.fill_between([fx + 0.6, fx + fw - 0.6], fy + fh * 0.32, fy + fh * 0.68, color=DEFAULT_STYLE.road, lw=0)
    for k, bend in enumerate((-0.22, 0.0, 0.2)):
        xs = [fx + 1.2, fx + fw * 0.45, fx + fw - 1.2]
        ys = [fy + fh * 0.42, fy + fh * 0.42, fy + fh * (0.42 + bend)]
        ax.plot(xs, ys, color=SCENE_COLORS[k], lw=1.2, solid_capstyle="round")
    ax.add_patch(
        FancyBboxPatch((fx + 1.0, fy + fh * 0.38), 1.6, 0.9, boxstyle="square,pad=0", facecolor=DEFAULT_STYLE.ego, lw=0)
    )
    for ox, oy in ((0.55, 0.58), (0.8, 0.42)):
        ax.add_patch(
            FancyBboxPatch(
                (fx + fw * ox, fy + fh * oy - 0.45),
                1.6,
                0.9,
                boxstyle="square,pad=0",
                facecolor=DEFAULT_STYLE.agent_colors[1],
                lw=0,
            )
        )


def draw_system_diagram() -> Figure:
    """The Gen-Drive system: planning with generate-evaluate-select on top, the three training stages below."""
    fig = Figure(figsize=(11.0, 11.0 * HEIGHT / WIDTH), dpi=150, facecolor="white")
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_xlim(0, WIDTH)
    ax.set_ylim(0, HEIGHT)
    ax.set_axis_off()

    ax.text(1.0, 44.6, "Planning at every step: generate, evaluate, select", fontsize=9.5, weight="bold", color=_INK)
    top, th = 25.0, 17.0
    _box(
        ax, 1, top, 17, th, "Scene at time t",
        "agent histories $\\mathcal{O}$\n$N \\times T_h \\times D_o$\nmap polylines $\\mathcal{M}$\n"
        "$M \\times N_p \\times D_p$\nego route",
        _DATA_FILL, _DATA_EDGE,
    )  # fmt: skip
    _box(
        ax, 22, top, 18, th, "Scene encoder",
        "query-centric\nTransformer\n\ncondition $\\mathcal{C}$\n$(N + M) \\times D$",
        _PLAN_FILL, _PLAN_EDGE,
    )  # fmt: skip
    _box(
        ax, 44, top, 21, th, "Diffusion generator $\\mathcal{G}_\\theta$",
        "$\\mathbf{a}_K \\sim \\mathcal{N}(0, \\mathbf{I})$, joint actions\n$N_a \\times T_f \\times 2$\n"
        "K reverse steps (Eq. 1-2)\n$\\mathbf{a}_0 \\rightarrow$ dynamics $f \\rightarrow \\mathbf{x}_0$",
        _PLAN_FILL, _PLAN_EDGE,
    )  # fmt: skip
    ax.text(76.0, top + th - 1.6, "S joint futures", ha="center", va="top", fontsize=8.6, weight="bold", color=_INK)
    _scene_cards(ax, 69.5, top + 0.8, 14.0, 11.5)
    _box(
        ax, 87, top, 16, th, "Scene evaluator $\\mathcal{R}$",
        "Transformer\nencoder-decoder\n\none score per scene\n(+ ego-plan head)",
        _PLAN_FILL, _PLAN_EDGE,
    )  # fmt: skip
    _box(
        ax, 107, top, 12, th, "Select",
        "$s^* = \\arg\\max_s\\ r_s$\n\nego plan of $s^*$\n$\\rightarrow$ tracker",
        _DATA_FILL, _DATA_EDGE,
    )  # fmt: skip
    mid = top + th / 2
    for x0, x1 in ((18.6, 21.4), (40.6, 43.4), (65.6, 68.8), (84.0, 86.4), (103.6, 106.4)):
        _arrow(ax, (x0, mid), (x1, mid))

    ax.text(1.0, 20.4, "Training, in three stages", fontsize=9.5, weight="bold", color=_INK)
    low, lh = 1.0, 15.5
    _box(
        ax, 1, low, 37, lh, "Stage 1: base diffusion model",
        "driving logs: scenes with their recorded futures $\\mathbf{x}$\n"
        "noise level $k \\sim \\mathcal{U}(0, K)$, noised actions $\\mathbf{a}_k$\n"
        "Smooth-L1 between $f(\\mathcal{G}(\\mathcal{O}, \\mathcal{M}, \\mathbf{a}_k, k))$ and $\\mathbf{x}$ (Eq. 3)\n"
        "trains encoder and generator",
        _TRAIN_FILL, _TRAIN_EDGE,
    )  # fmt: skip
    _box(
        ax, 42, low, 37, lh, "Stage 3: DDPO fine-tuning (Alg. 1)",
        "sample m scenes with $\\mathcal{G}_\\theta$, score them with $\\mathcal{R}$\n"
        "normalise rewards; clipped likelihood-ratio loss\n"
        "over the K denoising steps $+ \\alpha\\,$Smooth-L1 (Eq. 5-6)\n"
        "updates the denoiser only (encoder frozen)",
        _TRAIN_FILL, _TRAIN_EDGE,
    )  # fmt: skip
    _box(
        ax, 83, low, 36, lh, "Stage 2: reward model from preferences",
        "32 goal-guided samples per scene, compared in pairs:\n"
        "collision / off-road rules, else a VLM judge\n"
        "$\\rightarrow$ preference set $\\mathcal{D}_r$ of (accepted, rejected)\n"
        "$-\\log \\sigma(\\mathcal{R}(\\mathcal{S}_a) - \\mathcal{R}(\\mathcal{S}_r))$ (Eq. 4)",
        _TRAIN_FILL, _TRAIN_EDGE,
    )  # fmt: skip
    _arrow(ax, (19.5, low + lh + 0.4), (30.0, top - 0.4), "trains", dashed=True, color=_TRAIN_EDGE)
    _arrow(ax, (30.0, low + lh + 0.4), (48.0, top - 0.4), dashed=True, color=_TRAIN_EDGE)
    _arrow(ax, (60.0, low + lh + 0.4), (59.0, top - 0.4), "updates $\\theta$", dashed=True, color=_TRAIN_EDGE)
    _arrow(ax, (101.0, low + lh + 0.4), (95.0, top - 0.4), "trains", dashed=True, color=_TRAIN_EDGE)
    _arrow(ax, (82.6, low + lh / 2), (79.4, low + lh / 2), color=_TRAIN_EDGE)
    ax.text(81.0, low + lh / 2 + 1.4, "$r$", ha="center", fontsize=7.5, color=_TRAIN_EDGE)
    return fig


def main(argv: list[str] | None = None) -> None:
    """`python -m gendrive.report.diagram OUT.png`: write the diagram (png, pdf or svg by suffix)."""
    parser = argparse.ArgumentParser(
        prog="python -m gendrive.report.diagram",
        description="Draw the Gen-Drive system diagram (the README's picture).",
        epilog="example: python -m gendrive.report.diagram docs/img/system.png",
    )
    parser.add_argument("out", type=Path, help="the image to write (.png, .pdf or .svg)")
    out = parser.parse_args(argv).out
    out.parent.mkdir(parents=True, exist_ok=True)
    draw_system_diagram().savefig(out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()

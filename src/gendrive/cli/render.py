"""`gendrive render`: a bird's-eye view of one scenario as a still image or a GIF."""

from __future__ import annotations

from itertools import islice
from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from gendrive.data import ReadError, Scenario, read_scenarios

console = Console(stderr=True)

STILL_FORMATS = (".png", ".pdf", ".svg", ".jpg", ".jpeg")
SHOWN_IDS = 8  # ids listed when the requested one is not found


def find_scenario(path: Path, scenario_id: str | None, format: str | None) -> Scenario:
    """The scenario `scenario_id` under `path` (the only one there when `scenario_id` is None).

    Raises:
        typer.BadParameter: the id is not there (a few available ids are listed), or no id was given and
            there are several scenarios.
        ReadError: nothing under `path` could be read.
    """
    failures: list[ReadError] = []
    scenarios = read_scenarios(path, format=format, on_error=failures.append)
    seen: list[str] = []
    if scenario_id is None:
        first = list(islice(scenarios, 2))
        if len(first) == 1:
            return first[0]
        seen = [s.scenario_id for s in first]
    else:
        for scenario in scenarios:
            if scenario.scenario_id == scenario_id:
                return scenario
            seen.append(scenario.scenario_id)
    for failure in failures:
        console.print(f"[yellow]skipped[/yellow] {failure.path}: {failure.reason}")
    if not seen:
        reason = failures[0].reason if failures else "no scenarios found"
        raise ReadError(path, reason)
    shown = ", ".join(seen[:SHOWN_IDS]) + (", ..." if len(seen) > SHOWN_IDS else "")
    if scenario_id is None:
        raise typer.BadParameter(f"{path} holds several scenarios; choose one, e.g. {shown}", param_hint="--scenario")
    raise typer.BadParameter(
        f"scenario {scenario_id!r} not found in {path}; {len(seen)} scenarios there, e.g. {shown}",
        param_hint="--scenario",
    )


def render(
    path: Path = typer.Argument(..., help="A scenario file, a folder of them, or a converted dataset.", exists=True),
    out: Path = typer.Option(..., "--out", "-o", help="Output file: .png/.pdf/.svg/.jpg for a still, .gif."),
    scenario_id: str = typer.Option(
        None, "--scenario", "-s", help="Scenario id (optional when PATH holds a single scenario)."
    ),
    step: int = typer.Option(None, "--t", help="Step to draw (default: the scenario's current step); stills only."),
    radius: float = typer.Option(50.0, "--radius", "-r", min=1.0, help="Half-width of the view around the ego [m]."),
    aspect: float = typer.Option(1.0, "--aspect", min=0.2, max=5.0, help="Width over height of the view."),
    format: str = typer.Option(None, "--format", "-f", help="Force an input format instead of detecting it."),
    stride: int = typer.Option(1, "--stride", min=1, help="GIF: steps between frames."),
    follow: bool = typer.Option(False, "--follow", help="GIF: move the camera with the ego (default: fixed view)."),
    heading_up: bool = typer.Option(False, "--heading-up", help="Rotate the view so that the ego points up."),
    size: int = typer.Option(None, "--size", min=64, help="Long side in pixels (default 800 still, 640 GIF)."),
    dpi: int = typer.Option(None, "--dpi", min=20, help="Resolution: text and lines scale with it (150 / 100)."),
    history: float = typer.Option(2.0, "--history", min=0.0, help="Trail behind each agent [s]."),
    future: float = typer.Option(8.0, "--future", min=0.0, help="Logged future trail ahead of each agent [s]."),
    legend: bool = typer.Option(True, "--legend/--no-legend", help="Legend of the agent types present."),
    caption: bool = typer.Option(True, "--caption/--no-caption", help="Scenario id in the upper-left corner."),
) -> None:
    """Draw a bird's-eye view of one scenario: map, agents coloured by type, the ego highlighted, trails and
    traffic lights; a GIF animates the whole scenario.

    Examples:

        gendrive render ../shared/data/nuscenes_scenarionet_pkl/sd_nuscenes_v1.0-mini_scene-0061.pkl --out bev.png

        gendrive render runs/synthetic --scenario intersection --t 60 --radius 35 --out docs/img/intersection.png

        gendrive render runs/synthetic --scenario highway --out highway.gif --stride 2 --follow --aspect 2
    """
    # imported here so that `gendrive --help` and the other commands do not pay for matplotlib
    from gendrive.report.animate import render_gif
    from gendrive.report.bev import render_figure

    suffix = out.suffix.lower()
    if suffix not in (*STILL_FORMATS, ".gif"):
        raise typer.BadParameter(
            f"unsupported output type {suffix or '(none)'!r}; use one of {', '.join((*STILL_FORMATS, '.gif'))}"
        )
    try:
        scenario = find_scenario(path, scenario_id, format)
    except ReadError as exc:
        console.print(f"[red]error[/red] {exc.path}: {exc.reason}")
        raise typer.Exit(code=1) from exc
    if step is not None and not 0 <= step < scenario.num_steps:
        raise typer.BadParameter(f"step {step} outside [0, {scenario.num_steps})", param_hint="--t")
    options = {
        "history": history,
        "future": future,
        "legend": legend,
        "caption": scenario.scenario_id if caption else None,
        "heading_up": heading_up,
        "radius": radius,
        "aspect": aspect,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gif":
        if step is not None:
            console.print("[yellow]note[/yellow] --t is ignored for a GIF: it covers the whole scenario")
        with Progress(
            TextColumn("rendering"),
            BarColumn(),
            TextColumn("{task.completed}/{task.total} frames"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=console,
            transient=True,
        ) as bar:
            task = bar.add_task("gif", total=None)
            stats = render_gif(
                scenario,
                out,
                stride=stride,
                follow=follow,
                size_px=size or 640,
                dpi=dpi or 100,
                progress=lambda done, total: bar.update(task, completed=done, total=total),
                **options,
            )
        console.print(
            f"wrote {out}: {stats.frames} frames of {stats.size_px[0]}x{stats.size_px[1]} px, "
            f"{stats.seconds_per_frame * 1000:.0f} ms per frame"
        )
    else:
        fig, _ = render_figure(scenario, step, size_px=size or 800, dpi=dpi or 150, **options)
        fig.savefig(out, facecolor=fig.get_facecolor())
        console.print(f"wrote {out}")

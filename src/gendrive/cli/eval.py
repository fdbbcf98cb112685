"""`gendrive eval`: closed-loop evaluation of a planner with nuPlan's CLS-NR metrics."""

from __future__ import annotations

import json
import os
from pathlib import Path

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from gendrive.cli.data import source_option_flag, source_options
from gendrive.sim.evaluate import EvalConfig, evaluate

console = Console()


def eval_command(
    data: Path = typer.Option(..., "--data", help="A converted dataset or raw scenario files.", exists=True),
    planner: str = typer.Option(..., "--planner", help="Planner name (log_replay, constant_velocity, idm, ...)."),
    out: Path = typer.Option(..., "--out", help="Output folder (summary.json, scenarios.csv, config.json)."),
    checkpoint: str = typer.Option(None, "--checkpoint", help="Run folder or checkpoint for learned planners."),
    samples: int = typer.Option(
        None, "--samples", min=1, help="Scenes generated per plan (gendrive; 1 is the paper's single)."
    ),
    planner_option: list[str] = typer.Option(
        [], "--planner-option", "-p", help="A planner option key=value (repeatable), saved in config.json."
    ),
    replan_hz: float = typer.Option(1.0, "--replan-hz", help="Planner calls per second (1 as in the paper)."),
    tracker: str = typer.Option("ilqr", "--tracker", help="Trajectory tracker: ilqr (the paper's) or lqr."),
    workers: int = typer.Option(
        None, "--workers", "-j", min=1, help="Local worker processes [default: one per core]; 1 runs inline."
    ),
    ray: str = typer.Option(None, "--ray", help="Ray cluster address (needs pip install 'gendrive[ray]')."),
    limit: int = typer.Option(None, "--limit", help="Evaluate only the first K scenarios."),
    format: str = typer.Option(None, "--format", "-f", help="Force the input format."),
    source_option: list[str] = source_option_flag(),
    render_worst: int = typer.Option(
        0, "--render-worst", min=0, help="Write BEV GIFs of the K lowest-scoring scenarios into OUT/worst."
    ),
) -> None:
    """Simulate a planner closed loop on every scenario of a dataset and score it like nuPlan (CLS-NR).

    Examples:

        gendrive eval --data runs/synth --planner log_replay --out runs/eval/log_replay

        gendrive eval --data runs/synth --planner idm -j 2 --render-worst 3 --out runs/eval/idm

        gendrive eval --data runs/synth --planner constant_velocity --tracker lqr -j 2 --limit 20 --out runs/eval/cv

        gendrive eval --data runs/demo/data/eval --planner gendrive --checkpoint runs/demo/train --samples 16
        --planner-option select=pdm --planner-option threads=1 -j 2 --out runs/eval/gendrive16

        gendrive eval --data ../shared/data/av2_sensor_logs --planner idm -s av2_sensor.future=15 --out runs/eval/av2
    """
    if tracker not in ("ilqr", "lqr"):
        raise typer.BadParameter("choose ilqr or lqr", param_hint="--tracker")
    if ray and workers is not None:
        raise typer.BadParameter("give either --workers or --ray", param_hint="--ray")
    workers = 1 if ray else workers or os.cpu_count() or 1
    source_options(source_option)  # a usage error before any work
    config = EvalConfig(
        data=str(data),
        planner=planner,
        checkpoint=checkpoint,
        samples=samples,
        options=tuple(planner_option),
        replan_hz=replan_hz,
        tracker=tracker,
        workers=workers,
        ray_address=ray,
        limit=limit,
        format=format,
        source_options=tuple(source_option),
    )
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=console) as bar:
        task = bar.add_task(f"eval {planner}", total=limit)

        def update(done: int, total: int | None) -> None:
            bar.update(task, completed=done, total=total if total is not None else limit)

        try:
            summary = evaluate(config, out, progress=update)
        except (ValueError, RuntimeError) as exc:
            console.print(f"[red]error:[/red] {escape(str(exc))}")
            raise typer.Exit(code=1) from exc
    keys = ("scenarios_given", "scenarios_scored", "scenarios_errored", "score", "collision", "progress")
    console.print(json.dumps({k: summary[k] for k in keys}, indent=2))
    if summary["scenarios_given"] == 0:
        console.print(
            f"[red]error:[/red] no scenarios in {escape(str(data))}: no reader claims its files (a sample cache "
            "holds training samples, not scenarios: give the dataset it was built from)"
        )
    if summary["scenarios_scored"] == 0:
        raise typer.Exit(code=1)
    if render_worst > 0:
        from gendrive.report.worst_cases import render_worst as write_worst_gifs  # matplotlib only when asked

        with console.status(f"rendering the {render_worst} lowest-scoring scenarios"):
            gifs = write_worst_gifs(config, out, render_worst)
        console.print(f"wrote {len(gifs)} GIFs to {out / 'worst'}")

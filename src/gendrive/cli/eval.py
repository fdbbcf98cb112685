"""`gendrive eval`: closed-loop evaluation of a planner with nuPlan's CLS-NR (reactive agents: CLS-R, CLS-R (SUMO))
metrics."""

from __future__ import annotations

import os
from pathlib import Path

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from gendrive.cli.bench import build_benchmark
from gendrive.cli.data import source_option_flag, source_options
from gendrive.cli.tables import print_table, summary_table
from gendrive.sim.bench import BENCHMARKS, SumoBenchmark, locate, read_benchmark
from gendrive.sim.bench.manifest import MANIFEST_FILE
from gendrive.sim.evaluate import EvalConfig, evaluate
from gendrive.sim.simulator import AGENT_MODELS

console = Console()


def eval_command(
    data: Path = typer.Option(None, "--data", help="A converted dataset or raw scenario files.", exists=True),
    bench: str = typer.Option(
        None,
        "--bench",
        help="A benchmark instead of --data: a name (sumo-300, real; built into the default folder on first use, "
        "see `gendrive bench list`) or a built benchmark's folder.",
    ),
    planner: str = typer.Option(..., "--planner", help="Planner name (log_replay, constant_velocity, idm, ...)."),
    out: Path = typer.Option(..., "--out", help="Output folder (summary.json, scenarios.csv, config.json)."),
    checkpoint: str = typer.Option(
        None,
        "--checkpoint",
        help="Run folder, checkpoint or pretrained:NAME (a published checkpoint) for learned planners.",
    ),
    samples: int = typer.Option(
        None, "--samples", min=1, help="Scenes generated per plan (gendrive; 1 is the paper's single)."
    ),
    planner_option: list[str] = typer.Option(
        [], "--planner-option", "-p", help="A planner option key=value (repeatable), saved in config.json."
    ),
    replan_hz: float = typer.Option(1.0, "--replan-hz", help="Planner calls per second (1 as in the paper)."),
    tracker: str = typer.Option("ilqr", "--tracker", help="Trajectory tracker: ilqr (the paper's) or lqr."),
    agents: str = typer.Option(
        "log",
        "--agents",
        help="The other agents: log (replay the recording: CLS-NR), idm (vehicles are nuPlan's reactive IDM "
        "agents: CLS-R) or sumo (SUMO drives the vehicles and pedestrians of `gendrive data synth` scenarios, the ego "
        "one of its vehicles: CLS-R (SUMO); other scenarios are failed rows).",
    ),
    workers: int = typer.Option(
        None, "--workers", "-j", min=1, help="Local worker processes [default: one per core]; 1 runs inline."
    ),
    ray: str = typer.Option(None, "--ray", help="Ray cluster address (needs pip install 'gendrive[ray]')."),
    limit: int = typer.Option(None, "--limit", help="Evaluate only the first K scenarios."),
    horizon: float = typer.Option(
        None,
        "--horizon",
        min=0.1,
        help="Simulate at most this many seconds after each scenario's current time, the log cut there too "
        "[default: to each scenario's end]; e.g. 8 to score a 15 s suite like 8 s WOMD scenes.",
    ),
    format: str = typer.Option(None, "--format", "-f", help="Force the input format."),
    source_option: list[str] = source_option_flag(),
    render_worst: int = typer.Option(
        0, "--render-worst", min=0, help="Write BEV GIFs of the K lowest-scoring scenarios into OUT/worst."
    ),
) -> None:
    """Simulate a planner closed loop on every scenario of a dataset or benchmark and score it like nuPlan
    (CLS-NR; with --agents idm the vehicles react to the ego as nuPlan's IDM agents: CLS-R; with --agents sumo SUMO
    drives the agents of synthetic scenarios: CLS-R (SUMO)). The table gives
    score, collision and progress with bootstrap 95 % intervals, overall, per scenario type and per source (all in
    summary.json); `gendrive compare` tells two runs apart.

    Examples:

        gendrive eval --bench sumo-300 --planner idm -j 2 --out runs/eval/sumo-300/idm

        gendrive eval --bench real --planner pdm_closed -j 2 --out runs/eval/real/pdm_closed

        gendrive eval --bench sumo-300 --planner pdm_closed --agents idm -j 2 --out runs/eval/sumo-300/pdm_closed-r

        gendrive eval --data runs/synth --planner pdm_closed --agents sumo -j 2 --out runs/eval/pdm_closed-sumo

        gendrive eval --data runs/synth --planner log_replay --out runs/eval/log_replay

        gendrive eval --data runs/synth --planner idm -j 2 --render-worst 3 --out runs/eval/idm

        gendrive eval --data runs/synth --planner constant_velocity --tracker lqr -j 2 --limit 20 --out runs/eval/cv

        gendrive eval --bench sumo-300 --planner idm --horizon 8 -j 2 --out runs/eval/sumo-300/idm-8s

        gendrive eval --data runs/demo/data/eval --planner gendrive --checkpoint runs/demo/train --samples 16
        --planner-option select=pdm --planner-option threads=1 -j 2 --out runs/eval/gendrive16

        gendrive eval --data ../shared/data/av2_sensor_logs --planner idm -s av2_sensor.future=15 --out runs/eval/av2
    """
    if tracker not in ("ilqr", "lqr"):
        raise typer.BadParameter("choose ilqr or lqr", param_hint="--tracker")
    if agents not in AGENT_MODELS:
        raise typer.BadParameter(f"choose {' or '.join(AGENT_MODELS)}", param_hint="--agents")
    if ray and workers is not None:
        raise typer.BadParameter("give either --workers or --ray", param_hint="--ray")
    workers = 1 if ray else workers or os.cpu_count() or 1
    source_options(source_option)  # a usage error before any work
    if (data is None) == (bench is None):
        raise typer.BadParameter("give either --data or --bench", param_hint="--data / --bench")
    folder = bench_folder(bench, workers) if bench is not None else None
    config = EvalConfig(
        data=str(folder or data),
        planner=planner,
        checkpoint=checkpoint,
        samples=samples,
        options=tuple(planner_option),
        replan_hz=replan_hz,
        tracker=tracker,
        agents=agents,
        workers=workers,
        ray_address=ray,
        limit=limit,
        horizon_s=horizon,
        format=format,
        source_options=tuple(source_option),
        bench=folder is not None,
    )
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )
    expected = limit
    if folder is not None:
        listed = read_benchmark(folder).num_scenarios
        expected = listed if limit is None else min(limit, listed)
    with Progress(*columns, console=console) as bar:
        task = bar.add_task(f"eval {planner}", total=expected)

        def update(done: int, total: int | None) -> None:
            bar.update(task, completed=done, total=total if total is not None else expected)

        try:
            summary = evaluate(config, out, progress=update)
        except (ValueError, RuntimeError) as exc:
            console.print(f"[red]error:[/red] {escape(str(exc))}")
            raise typer.Exit(code=1) from exc
    print_table(console, summary_table(summary))
    if summary["scenarios_given"] == 0:
        console.print(
            f"[red]error:[/red] no scenarios in {escape(config.data)}: no reader claims its files (a sample cache "
            "holds training samples, not scenarios: give the dataset it was built from)"
        )
    if summary["scenarios_scored"] == 0:
        raise typer.Exit(code=1)
    if render_worst > 0:
        from gendrive.report.worst_cases import render_worst as write_worst_gifs  # matplotlib only when asked

        with console.status(f"rendering the {render_worst} lowest-scoring scenarios"):
            gifs = write_worst_gifs(config, out, render_worst)
        console.print(f"wrote {len(gifs)} GIFs to {out / 'worst'}")


def bench_folder(bench: str, workers: int) -> Path:
    """The folder of `--bench`; a SUMO benchmark named but not built yet is built there first (once)."""
    folder = locate(bench)
    if (folder / MANIFEST_FILE).exists():
        return folder
    if not isinstance(BENCHMARKS.get(bench), SumoBenchmark):
        hint = f"gendrive bench build {bench} --data DATA" if bench in BENCHMARKS else "gendrive bench build NAME --out"
        raise typer.BadParameter(f"no benchmark in {folder}: build it first ({hint})", param_hint="--bench")
    console.print(f"{bench} is not built yet: building it into {escape(str(folder))} (once)")
    try:
        build_benchmark(bench, folder, workers=workers)
    except (ValueError, RuntimeError) as exc:
        console.print(f"[red]error:[/red] {escape(str(exc))}")
        raise typer.Exit(code=1) from exc
    return folder

"""`gendrive data ...`: inspect, convert, synthesise and cache datasets."""

from __future__ import annotations

import json
import os
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from gendrive.data import ReadError, read_scenarios
from gendrive.data.options import parse_source_options
from gendrive.data.reader import configure_sources
from gendrive.data.shards import is_dataset_dir, read_manifest

app = typer.Typer(
    help="Inspect, convert, synthesise and cache driving datasets.\n\n"
    "Examples:\n\n"
    "    gendrive data convert ../shared/data --out data/converted -j 2\n\n"
    "    gendrive data cache data/converted --out data/cache --config paper\n\n"
    "    gendrive data synth --out data/synth --scenarios 200 --seed 0",
    no_args_is_help=True,
)
console = Console()
_SHOW_IGNORED = 10


def source_option_flag() -> typer.models.OptionInfo:
    """The `--source-option` / `-s FORMAT.KEY=VALUE` option of every command that reads raw files."""
    return typer.Option(
        [], "--source-option", "-s", help="A reader option FORMAT.KEY=VALUE (repeatable), e.g. av2_sensor.future=15."
    )


def source_options(items: list[str]) -> dict:
    """The parsed `--source-option`s, each checked against its format's options (a usage error otherwise)."""
    try:
        options = parse_source_options(items)
        configure_sources(options)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--source-option") from exc
    return options


@app.command("info")
def info(
    path: Path = typer.Argument(
        ..., help="A scenario file, a folder of them, a converted dataset or a sample cache.", exists=True
    ),
    format: str = typer.Option(None, "--format", "-f", help="Force a format instead of detecting it."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object per scenario instead of a table."),
    source_option: list[str] = source_option_flag(),
) -> None:
    """Print per-scenario agents, steps, ego and map element counts by type.

    Examples:

        gendrive data info ../shared/data/womd_gpudrive_json

        gendrive data info ../shared/data/nuscenes_scenarionet_pkl --json

        gendrive data info data/cache   # a sample cache: its config, source and samples per split
    """
    if _print_sample_cache(path, as_json):
        return
    options = source_options(source_option)
    if is_dataset_dir(path) and not as_json:
        _print_dataset_manifest(path)
    failures: list[ReadError] = []

    def summaries(progress: Callable[[int, int], None] | None = None) -> list[dict]:
        scenarios = read_scenarios(path, format, failures.append, progress, source_options=options)
        return [s.summary() for s in scenarios]

    if as_json:
        rows = summaries()  # stdout carries JSON lines only
    else:
        with progress_bar("reading") as update:
            rows = summaries(update)
    if as_json:
        for row in rows:
            typer.echo(json.dumps(row))
        for failure in failures:
            typer.echo(json.dumps({"error": failure.reason, "path": failure.path}))
    else:
        table = Table(title=f"{path}: {len(rows)} scenarios")
        for col in ("scenario", "source", "agents", "steps", "ego", "map elements", "tags"):
            table.add_column(col)
        for row in rows:
            elements = ", ".join(f"{k} {v}" for k, v in row["map"].items() if v)
            types = ", ".join(f"{k} {v}" for k, v in row["agents_by_type"].items())
            table.add_row(
                row["scenario_id"],
                row["source"],
                f"{row['agents']} ({types})",
                str(row["steps"]),
                escape(f"{row['ego']} [{row['ego_rule']}]" if row["ego_rule"] else row["ego"]),
                elements,
                ", ".join(row["tags"]),
            )
        console.print(table)
        tag_counts = Counter(tag for row in rows for tag in row["tags"])
        if tag_counts:
            console.print("scenario types: " + ", ".join(f"{k} {v}" for k, v in sorted(tag_counts.items())))
        for failure in failures:
            console.print(f"[red]failed[/red] {escape(failure.path)}: {escape(failure.reason)}")
    if failures and not rows:
        raise typer.Exit(code=1)


def _print_sample_cache(path: Path, as_json: bool) -> bool:
    """Print the summary of a sample cache (`gendrive data cache` output); False when `path` is not one."""
    from gendrive.features.cache import KIND

    manifest = read_manifest(path) if path.is_dir() else {}
    if manifest.get("kind") != KIND:
        return False
    samples = {split: len(columns["step"]) for split, columns in manifest["samples"].items()}
    if as_json:
        keys = ("kind", "config_name", "config", "options", "source", "counts", "bytes_per_sample")
        typer.echo(json.dumps({**{k: manifest.get(k) for k in keys}, "samples": samples}))
        return True
    source = manifest.get("source", {})
    console.print(
        f"[bold]{path}[/bold]: sample cache (config {manifest.get('config_name', '?')}, "
        f"gendrive {manifest.get('gendrive_version', '?')}, created {manifest.get('created', '?')})\n"
        f"  source: {escape(str(source.get('path', '?')))}\n"
        f"  {manifest.get('summary', '')}"
    )
    return True


def _print_dataset_manifest(path: Path) -> None:
    """The manifest summary and failure count of a converted (or synthesised) dataset."""
    manifest = read_manifest(path)
    if not manifest:
        console.print(f"{path}: shards without a manifest (not written by `gendrive data convert`)")
        return
    if manifest.get("source") == "sumo":
        console.print(
            f"[bold]{path}[/bold]: {escape(manifest.get('kind', ''))}\n  {escape(manifest.get('summary', ''))}"
        )
        return
    failures = path / manifest.get("files", {}).get("failures", "failures.jsonl")
    num_failures = len(failures.read_text().splitlines()) if failures.exists() else 0
    options = manifest.get("options", {})
    inputs = manifest.get("inputs", {})
    console.print(
        f"[bold]{path}[/bold]: converted dataset (gendrive {manifest.get('gendrive_version', '?')}, "
        f"updated {manifest.get('updated', '?')})\n"
        f"  sources: {', '.join(options.get('sources', []))}\n"
        f"  inputs: {inputs.get('items', 0)} items by format {inputs.get('by_format', {})}, "
        f"{len(inputs.get('ignored', []))} ignored files\n"
        f"  {manifest.get('summary', '')}\n"
        f"  {len(manifest.get('shards', []))} shards; {num_failures} failures listed in {failures}"
    )


@contextmanager
def progress_bar(description: str) -> Iterator[Callable[[int, int], None]]:
    """A rich progress bar with ETA, driven by a `progress(done, total)` callback."""
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=console, transient=False) as bar:
        task = bar.add_task(description, total=None)

        def update(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        yield update


@app.command("convert")
def convert(
    sources: list[Path] = typer.Argument(..., help="Files or folders to convert (formats detected).", exists=True),
    out: Path = typer.Option(..., "--out", "-o", help="Output dataset folder (a previous run there is resumed)."),
    workers: int = typer.Option(
        os.cpu_count() or 1, "--workers", "-j", min=1, help="Reader processes; 1 reads inline."
    ),
    format: str = typer.Option(None, "--format", "-f", help="Force one format for every input."),
    shard_size: int = typer.Option(256, "--shard-size", min=1, help="Target scenarios per shard."),
    source_option: list[str] = source_option_flag(),
) -> None:
    """Convert raw dataset files into a gendrive dataset: shards, manifest.json and failures.jsonl.

    Resumable: rerun the same command after an interruption and it skips the inputs already done. The last line
    states read = written + failed for input items and scenarios; files no reader claims are listed as ignored.

    Examples:

        gendrive data convert ../shared/data --out data/converted --workers 2

        gendrive data convert waymo/*.tfrecord --out data/womd --format womd --shard-size 512

        gendrive data convert av2/sensor/val --out data/av2-17s -s av2_sensor.future=15 -s av2_sensor.stride=10

    Reader options (-s FORMAT.KEY=VALUE): av2_sensor history, future, stride [s] (how a log is cut; defaults 2, 8,
    5); nuplan and openscene: the fields of NuPlanConfig / OpenSceneConfig (history_s, future_s, stride_s, ...).
    """
    from gendrive.data.convert import FAILURES
    from gendrive.data.convert import convert as run_convert

    try:
        with progress_bar("converting") as update:
            summary = run_convert(
                sources,
                out,
                workers,
                format,
                shard_size,
                progress=update,
                source_options=source_options(source_option),
            )
    except ValueError as exc:  # bad source options, or the output folder holds something else
        console.print(f"[red]error[/red]: {escape(str(exc))}")
        raise typer.Exit(code=2) from exc
    if summary.skipped_done:
        console.print(f"resumed: {summary.skipped_done} items were already done")
    if summary.ignored:
        console.print(f"ignored {len(summary.ignored)} files no reader claims (not data; all in manifest.json):")
        for path in summary.ignored[:_SHOW_IGNORED]:
            console.print(f"  {path}")
        if len(summary.ignored) > _SHOW_IGNORED:
            console.print(f"  ... and {len(summary.ignored) - _SHOW_IGNORED} more")
    if summary.duplicate_ids:
        console.print(f"[yellow]warning[/yellow]: {summary.duplicate_ids} scenario ids occur more than once")
    if summary.scenarios_failed:
        console.print(f"failures listed in {out / FAILURES}")
    console.print(f"{summary.line()} ({summary.shards} shards in {out})")
    if summary.items_read and not summary.items_written:
        raise typer.Exit(code=1)


@app.command("cache")
def cache(
    dataset: Path = typer.Argument(..., help="A converted dataset (or raw files any reader claims).", exists=True),
    out: Path = typer.Option(..., "--out", "-o", help="Cache folder (an unfinished build there is resumed)."),
    stride: float = typer.Option(
        1.0, "--stride", help="Seconds between sample times of a scenario; 0: each scenario's current step only."
    ),
    config: str = typer.Option("paper", "--config", help="Sample sizes: paper (the paper's) or small (CPU demo)."),
    val_fraction: float = typer.Option(
        0.05, "--val-fraction", min=0.0, max=1.0, help="Share of scenario ids in the val split (stable hash)."
    ),
    workers: int = typer.Option(os.cpu_count() or 1, "--workers", "-j", min=1, help="Processes; 1 runs inline."),
    source_option: list[str] = source_option_flag(),
    route_order: str = typer.Option(
        "driven",
        "--route-order",
        help="Route pieces: driven (the lanes the ego drives from where it is) or lanes (every route lane in turn, "
        "the older ordering).",
    ),
) -> None:
    """Build training samples into memory-mappable arrays (one .npy per stored array per split) + manifest.json.

    Scenarios without any valid sample time are listed in CACHE/failures.jsonl; the last line states
    read = sampled + failed. Read the result with `gendrive.features.dataset.make_dataloader(CACHE)`. Reader
    options (-s FORMAT.KEY=VALUE, as for `data convert`) apply to raw files and are saved in the manifest.

    Examples:

        gendrive data cache data/converted --out data/cache --stride 1.0 --config paper

        gendrive data cache data/converted --out data/cache-small --config small --val-fraction 0.1 --workers 2

        gendrive data cache ../shared/data/av2_sensor_logs --out data/cache-av2 -s av2_sensor.future=15

        gendrive data cache data/converted --out data/cache-lanes --config small --route-order lanes
    """
    from dataclasses import replace

    from gendrive.features.cache import CONFIGS, CacheOptions, build_cache
    from gendrive.features.spec import ROUTE_ORDERS

    if config not in CONFIGS:
        raise typer.BadParameter(f"unknown config {config!r}; choose from {', '.join(CONFIGS)}", param_hint="--config")
    if route_order not in ROUTE_ORDERS:
        raise typer.BadParameter(
            f"unknown route order {route_order!r}; choose from {', '.join(ROUTE_ORDERS)}", param_hint="--route-order"
        )
    options = CacheOptions(
        config=replace(CONFIGS[config], route_order=route_order),
        config_name=config,
        stride=stride,
        val_fraction=val_fraction,
        source_options=source_options(source_option),
    )
    try:
        with progress_bar("caching") as update:
            summary = build_cache(dataset, out, options, workers=workers, progress=update)
    except ValueError as exc:
        console.print(f"[red]error[/red]: {escape(str(exc))}")
        raise typer.Exit(code=2) from exc
    if summary.units_skipped:
        console.print(f"resumed: {summary.units_skipped} of {summary.units} work units were already done")
    if summary.scenarios_failed:
        console.print(f"failures listed in {out / 'failures.jsonl'}")
    console.print(summary.line())


@app.command("synth")
def synth(
    out: Path = typer.Option(..., "--out", "-o", help="Dataset directory to write (resumed if it exists)."),
    scenarios: int = typer.Option(1000, "--scenarios", "-n", min=1, help="Number of scenarios to generate."),
    seed: int = typer.Option(0, "--seed", "-s", help="Master seed: the same seed gives byte-identical output."),
    workers: int = typer.Option(
        os.cpu_count() or 1, "--workers", "-j", "-w", min=1, help="SUMO runs in parallel (processes); 1 runs inline."
    ),
    per_run: int = typer.Option(50, "--per-run", min=1, help="Scenarios cut from one simulated town."),
) -> None:
    """Generate synthetic driving scenarios with Eclipse SUMO: seeded towns (grids with traffic lights, priority
    and all-way-stop junctions, arterials, an expressway with ramps, curved roads), mixed traffic (cars, vans,
    trucks, buses, cyclists, pedestrians, roadside stops) and 2 s + 15 s scenarios at 10 Hz whose egos cover
    nuPlan-like scenario types. Writes `shard-*.arrow` files, `manifest.json` and the SUMO files of every town
    (`networks/run-*/`) for reloading the traffic later.

    Examples:

        gendrive data synth --out data/synth --scenarios 1000 --seed 0 --workers 2

        gendrive data synth -o /tmp/tiny -n 20 --per-run 10
    """
    from gendrive.data.synth import SynthConfig, synthesize

    config = SynthConfig(scenarios_per_run=per_run)
    with progress_bar("synth") as update:
        done = 0

        def advance(result) -> None:
            nonlocal done
            done += result.requested
            update(done, scenarios)
            if result.error:
                console.print(f"[red]run {result.run} failed[/red]: {escape(result.error.splitlines()[0])}")

        try:
            report = synthesize(out, scenarios, seed=seed, workers=workers, config=config, on_run=advance)
        except ReadError as exc:
            console.print(f"[red]error[/red] {escape(str(exc))}")
            raise typer.Exit(code=1) from exc
    console.print(
        f"{report.written} scenarios in {out} ({report.resumed} runs resumed); "
        f"{len(report.failures)} runs failed, {report.shortfall} scenarios short"
    )
    console.print("scenario types: " + ", ".join(f"{k} {v}" for k, v in sorted(report.tags.items())))
    if report.written < report.requested:
        raise typer.Exit(code=1)

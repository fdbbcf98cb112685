"""`gendrive bench ...`: build and list the named benchmarks (`gendrive.sim.bench`)."""

from __future__ import annotations

import os
import time
from pathlib import Path

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from gendrive.cli.data import progress_bar
from gendrive.sim.bench import (
    BENCHMARKS,
    Benchmark,
    RealSuite,
    SumoBenchmark,
    build_real,
    build_sumo,
    default_root,
    get_benchmark,
    read_benchmark,
)
from gendrive.sim.bench.manifest import MANIFEST_FILE, ROOT_ENV

app = typer.Typer(
    help="Build and list the named benchmarks that `gendrive eval --bench` runs on.\n\n"
    "Examples:\n\n"
    "    gendrive bench build sumo-300\n\n"
    "    gendrive bench build real --data ../shared/data\n\n"
    "    gendrive bench list",
    no_args_is_help=True,
)
console = Console()


def build_benchmark(
    name: str, out: Path, data: Path | None = None, scenarios: int | None = None, workers: int = 1
) -> Benchmark:
    """Build benchmark `name` into `out` with a progress bar, and print what was built (also `eval --bench`'s
    first-use build).

    Raises:
        ValueError, RuntimeError: a bad name or option, an occupied `out`, failed SUMO runs.
    """
    definition = get_benchmark(name)
    start = time.perf_counter()
    if isinstance(definition, RealSuite):
        if data is None:
            raise ValueError(f"the {name} suite lists the scenes of a data folder: give --data (e.g. ../shared/data)")
        with progress_bar(f"reading {data}") as update:
            bench = build_real(data, out, progress=update, suite=definition)
    else:
        if data is not None:
            raise ValueError(f"{name} is synthesised from its seed and takes no --data")
        towns, _ = definition.reduced(scenarios) if scenarios is not None else (definition.towns, 0)
        with progress_bar(f"synthesising {name}'s pool ({towns} SUMO towns)") as update:
            done = 0

            def advance(result) -> None:
                nonlocal done
                done += 1
                update(done, towns)

            bench = build_sumo(definition, out, scenarios=scenarios, workers=workers, on_town=advance)
    console.print(
        f"[bold]{bench.name}[/bold] v{bench.version}: {bench.num_scenarios} scenarios in {escape(str(out))} "
        f"({time.perf_counter() - start:.1f} s)\n  content hash {bench.content_hash}"
    )
    console.print(f"  per {bench.group_by}: " + ", ".join(f"{g} {len(ids)}" for g, ids in bench.groups.items()))
    short = bench.details.get("selection", {}).get("short")
    if short:
        console.print(
            "  [yellow]short of the target per type[/yellow]: " + ", ".join(f"{t} {n}" for t, n in short.items())
        )
    for failure in bench.details.get("failures", []):
        console.print(f"  [yellow]not read[/yellow] {escape(failure['path'])}: {escape(failure['reason'])}")
    return bench


@app.command("build")
def build(
    name: str = typer.Argument(..., help=f"The benchmark: {', '.join(BENCHMARKS)}."),
    out: Path = typer.Option(
        None, "--out", "-o", help=f"Benchmark folder [default: {default_root()}/NAME, or ${ROOT_ENV}/NAME]."
    ),
    data: Path = typer.Option(
        None, "--data", help="The data folder whose real scenes the real suite lists.", exists=True
    ),
    scenarios: int = typer.Option(
        None, "--scenarios", "-n", min=1, help="Build a reduced version of about N scenarios (tests, quick checks)."
    ),
    workers: int = typer.Option(os.cpu_count() or 1, "--workers", "-j", min=1, help="SUMO runs in parallel."),
) -> None:
    """Build a benchmark: sumo-300 synthesises its pool of SUMO towns from its own seeds and selects 34 scenarios
    of each of the nine scenario types; real lists every real scene readable under --data, per source. Writes
    OUT/bench.json (name, version, seeds, scenario ids per group, file hashes and a content hash) that
    `gendrive eval --bench` verifies. A finished build in OUT is verified and kept; an interrupted one resumes.

    Examples:

        gendrive bench build sumo-300

        gendrive bench build sumo-300 --out runs/bench/sumo-300 -j 2

        gendrive bench build sumo-300 --out /tmp/sumo-18 --scenarios 18

        gendrive bench build real --data ../shared/data
    """
    try:
        build_benchmark(name, out or default_root() / name, data, scenarios, workers)
    except (ValueError, RuntimeError) as exc:
        console.print(f"[red]error:[/red] {escape(str(exc))}")
        raise typer.Exit(code=1) from exc


@app.command("list")
def list_benchmarks() -> None:
    """List the defined benchmarks, what each holds, and whether it is built in the default folder.

    Examples:

        gendrive bench list

        GENDRIVE_BENCH_DIR=runs/bench gendrive bench list
    """
    table = Table(title=f"benchmarks (default folder {default_root()})")
    for column in ("name", "version", "definition", "built"):
        table.add_column(column)
    for name, definition in BENCHMARKS.items():
        if isinstance(definition, SumoBenchmark):
            text = (
                f"{definition.size} SUMO scenarios, {definition.per_type} per type, from {definition.towns} towns "
                f"x {definition.scenarios_per_town} of seed {definition.seed}"
            )
        else:
            text = "every real scene under a data folder, per source"
        folder = default_root() / name
        built = "-"
        if (folder / MANIFEST_FILE).exists():
            found = read_benchmark(folder)
            built = f"v{found.version}, {found.num_scenarios} scenarios, {found.content_hash[:12]}"
        table.add_row(name, str(definition.version), text, built)
    console.print(table)

"""`gendrive table1`: the paper's Table I on a benchmark, every row evaluated (or reused) in one folder."""

from __future__ import annotations

import os
from pathlib import Path

import typer
from rich import box
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from gendrive.cli.eval import bench_folder
from gendrive.cli.tables import _with_interval, print_table
from gendrive.demo.stages import progress_bar
from gendrive.models.hub import DEFAULT_PRETRAINED, PREFIX
from gendrive.sim.results import FIGURES

console = Console()


def table1_rich(table: dict) -> Table:
    """Every row: scenarios scored, score / collision / progress with their intervals, the score's paired
    difference from the base single with its sign-flip p-value, the paper's score (rows not run are marked)."""
    bench = table["bench"]
    out = Table(title=f"Table I on {bench['name']} v{bench['version']}", box=box.SIMPLE_HEAD)
    out.add_column("row", no_wrap=True)
    out.add_column("n", justify="right", no_wrap=True, min_width=3)
    for name in FIGURES:
        out.add_column(name, justify="right", no_wrap=True, min_width=18)
    out.add_column("score - base single", justify="right", no_wrap=True, min_width=16)
    out.add_column("paper", justify="right", no_wrap=True, min_width=5)
    for r in table["rows"]:
        paper = f"{r['paper']['score']:.3f}" if r.get("paper") else "-"
        if r["status"] == "not run":
            out.add_row(r["name"], "-", "not run", "-", "-", "-", paper, style="dim")
            continue
        cells = [_with_interval(r.get(f), r.get("ci", {}).get(f)) for f in FIGURES]
        vs = r.get("vs_base_single", {}).get("overall", {}).get("score")
        diff = f"{vs['difference']:+.3f} (p {vs['p_value']:.3f})" if vs else ""
        out.add_row(r["name"], str(r["scenarios_scored"]), *cells, diff, paper)
    return out


def table1_command(
    bench: str = typer.Option(
        "sumo-300", "--bench", help="A benchmark: a name (built on first use) or a built benchmark's folder."
    ),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder: one result folder per row, table1.json."),
    base: str = typer.Option(
        f"{PREFIX}{DEFAULT_PRETRAINED}", "--base", help="The base generator: a run, checkpoint or pretrained:NAME."
    ),
    evaluator: str = typer.Option(
        None, "--evaluator", help="The scene evaluator (a `gendrive train reward` run) of the Learned rows."
    ),
    finetuned: str = typer.Option(None, "--finetuned", help="The generator fine-tuned with the learned reward."),
    pdm_finetuned: str = typer.Option(None, "--pdm-finetuned", help="The generator fine-tuned with --reward pdm."),
    samples: int = typer.Option(16, "--samples", min=2, help="S, scenes per plan of the Multiple rows."),
    limit: int = typer.Option(None, "--limit", min=1, help="Evaluate the first K scenarios of the benchmark only."),
    workers: int = typer.Option(None, "--workers", "-j", min=1, help="Processes per row [default: one per core]."),
    seed: int = typer.Option(0, "--seed", help="The Gen-Drive planner's noise seed."),
) -> None:
    """Table I of the paper on a benchmark: Gen-Drive single, Multiple + PDM and Multiple + Learned (base
    generator), fine-tuned single and Multiple (learned evaluator), PDM-fine-tuned single, next to PDM-Closed,
    IDM, constant velocity and log replay, each evaluated closed loop as `gendrive eval` does (CLS-NR, 1 Hz,
    iLQR). Rows whose inputs are not given are listed as not run. A rerun reuses the finished rows. Writes
    OUT/ROW/ (gendrive eval's files), OUT/table1.json (every metric, intervals, spread, each Gen-Drive row
    paired with the base single, the paper's orderings) and OUT/report.html.

    Examples:

        gendrive table1 --bench sumo-300 --out runs/table1 -j 2 --limit 60

        gendrive table1 --bench sumo-300 --base runs/base --evaluator runs/reward --finetuned runs/ddpo
        --pdm-finetuned runs/ddpo-pdm -j 2 --out runs/table1
    """
    from gendrive.data import ReadError
    from gendrive.report.table1 import write_table1_report
    from gendrive.sim.table1 import Table1Config, run_table1

    workers = workers or os.cpu_count() or 1
    folder = bench_folder(bench, workers)
    config = Table1Config(str(folder), base, evaluator, finetuned, pdm_finetuned, samples, limit, workers, seed)
    with progress_bar("row", console) as update:

        def on_row(row, status: str) -> None:
            console.print(f"{row.name}: {status}" + (f" ({escape(row.missing)})" if row.missing else ""))

        try:
            table = run_table1(config, out, on_row=on_row, progress=update)
        except (ValueError, RuntimeError) as exc:  # ReadError included
            console.print(f"[red]error:[/red] {escape(str(exc))}")
            raise typer.Exit(code=2 if isinstance(exc, ReadError) else 1) from exc
    report = write_table1_report(table, out)
    print_table(console, table1_rich(table))
    for r in table["rows"]:
        if r["status"] == "not run":
            console.print(f"{r['name']}: not run ({escape(r['reason'])})")
    for o in table["orderings"]:
        verdict = {True: "holds", False: "does not hold", None: "not checked (a row did not run)"}[o["holds"]]
        console.print(f"the paper's {o['claim']}: {verdict}")
    console.print(f"wrote {escape(str(Path(out) / 'table1.json'))} and {escape(str(report))}")

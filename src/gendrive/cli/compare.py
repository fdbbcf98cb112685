"""`gendrive compare`: two evaluation runs compared scenario by scenario, with paired intervals and tests."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.console import Console
from rich.markup import escape

from gendrive.cli.tables import comparison_table, print_table
from gendrive.sim.compare import compare_runs
from gendrive.sim.stats import BootstrapConfig

console = Console()


def compare_command(
    run_a: Path = typer.Argument(..., help="Output folder of the reference `gendrive eval` run (A).", exists=True),
    run_b: Path = typer.Argument(..., help="Output folder of the run compared with it (B).", exists=True),
    out: Path = typer.Option(None, "--out", "-o", help="Also write the comparison (and its settings) as JSON here."),
    resamples: int = typer.Option(10_000, "--resamples", min=100, help="Bootstrap resamples and sign flips."),
    seed: int = typer.Option(0, "--seed", help="Seed of the resampling."),
    confidence: float = typer.Option(0.95, "--confidence", min=0.5, max=0.999, help="Level of the intervals."),
) -> None:
    """Pair the scenarios of two runs by id and report B - A for score, collision and progress: mean difference,
    paired bootstrap interval, paired sign-flip test, and whether it is significant, overall and per scenario
    type. Scenarios in one run only, or failed in one, are counted and left out; runs with no scenario in common
    are refused.

    Examples:

        gendrive compare runs/eval/idm runs/eval/pdm_closed

        gendrive compare runs/eval/single runs/eval/multi16 --out runs/eval/single_vs_multi16.json
    """
    config = BootstrapConfig(resamples=resamples, confidence=confidence, seed=seed)
    try:
        comparison = compare_runs(run_a, run_b, config)
    except ValueError as exc:  # ReadError included
        console.print(f"[red]error:[/red] {escape(str(exc))}")
        raise typer.Exit(code=1) from exc
    print_table(console, comparison_table(comparison))
    score = comparison.overall["score"]
    verdict = "significant" if score.significant else "not significant"
    console.print(
        f"score B - A = {score.difference:+.4f} over {comparison.paired} scenarios: {verdict} at "
        f"{round(100 * config.confidence)} % (p = {score.p_value:.4f})"
    )
    console.print(
        f"left out: {len(comparison.only_a)} scenarios only in A, {len(comparison.only_b)} only in B, "
        f"{comparison.errored_a} failed in A, {comparison.errored_b} failed in B"
    )
    for warning in comparison.warnings:
        console.print(f"[yellow]warning:[/yellow] {escape(warning)}")
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(comparison.to_dict(), indent=1) + "\n")
        console.print(f"wrote {escape(str(out))}")

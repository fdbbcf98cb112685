"""`gendrive demo`: the whole pipeline on synthetic SUMO data, from nothing downloaded to report.html."""

from __future__ import annotations

import os
import shlex
import sys
from pathlib import Path

import typer

from gendrive.demo.config import DemoConfig

_D = DemoConfig()


def demo_command(
    out: Path = typer.Option(Path(_D.out), "--out", "-o", help="Output folder; a rerun there reuses finished stages."),
    workers: int = typer.Option(
        min(os.cpu_count() or 1, 2), "--workers", "-j", min=1, help="Processes for synthesis, caching and evaluation."
    ),
    scenarios: int = typer.Option(_D.train_scenarios, "--scenarios", "-n", min=1, help="SUMO training scenarios."),
    eval_scenarios: int = typer.Option(_D.eval_scenarios, "--eval-scenarios", min=1, help="Held-out scenarios."),
    per_town: int = typer.Option(_D.scenarios_per_town, "--per-town", min=1, help="Scenarios cut from one town."),
    train_steps: int = typer.Option(_D.train_steps, "--train-steps", min=1, help="Optimizer steps of the model."),
    lr: float = typer.Option(_D.lr, "--lr", help="Initial learning rate."),
    lr_decay: float = typer.Option(_D.lr_decay, "--lr-decay", help="Learning rate factor every --lr-decay-every."),
    lr_decay_every: int = typer.Option(_D.lr_decay_every, "--lr-decay-every", min=1, help="Steps between decays."),
    val_every: int = typer.Option(_D.val_every, "--val-every", min=0, help="Validate every N steps (0: at the end)."),
    samples: int = typer.Option(_D.samples, "--samples", min=2, help="Scenes per plan of the multiple-sample row."),
    cases: int = typer.Option(_D.cases, "--cases", min=0, help="BEV pictures of the N best and N worst scenarios."),
    threads: int = typer.Option(_D.threads, "--threads", min=1, help="torch threads (training, each eval worker)."),
    seed: int = typer.Option(_D.seed, "--seed", help="Seed of the towns, the model and the sampling."),
    pretrained: str = typer.Option(
        _D.pretrained, "--pretrained", help="Published checkpoint evaluated next to the demo's model ('' for none)."
    ),
    force: bool = typer.Option(False, "--force", help="Redo every stage instead of reusing finished ones."),
) -> None:
    """Run Gen-Drive end to end on a fresh machine: synthesise SUMO towns, cache samples, train the small model,
    evaluate it closed loop at 1 Hz on held-out towns next to PDM-Closed, IDM, constant velocity and log replay,
    and write OUT/report.html (score table, training curves, BEV cases, config, stage timings; also
    OUT/timings.json). About 12.5 minutes on 2 CPU cores with the defaults (10 of them training).

    Examples:

        gendrive demo --out runs/demo

        gendrive demo --out /tmp/tiny --scenarios 8 --train-steps 5 --eval-scenarios 2 --samples 2 --cases 1

        gendrive demo --out runs/demo --pretrained ""
    """
    from gendrive.demo.pipeline import DemoError, run_demo

    config = DemoConfig(
        out=str(out),
        workers=workers,
        seed=seed,
        train_scenarios=scenarios,
        eval_scenarios=eval_scenarios,
        scenarios_per_town=per_town,
        train_steps=train_steps,
        lr=lr,
        lr_decay=lr_decay,
        lr_decay_every=lr_decay_every,
        val_every=val_every,
        samples=samples,
        threads=threads,
        cases=cases,
        pretrained=pretrained,
        force=force,
    )
    command = "gendrive " + shlex.join(sys.argv[sys.argv.index("demo") :]) if "demo" in sys.argv else "gendrive demo"
    try:
        run_demo(config, command=command)
    except DemoError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=1) from exc

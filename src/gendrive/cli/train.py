"""`gendrive train ...`: train the base diffusion model (and, later, the reward model and DDPO)."""

from __future__ import annotations

from pathlib import Path

import typer

from gendrive.train.args import TrainArgs

app = typer.Typer(
    help="Train the Gen-Drive networks.\n\n"
    "Examples:\n\n"
    "    gendrive train base --data data/cache-small --out runs/base-small --config small\n\n"
    "    torchrun --nproc_per_node 8 -m gendrive train base --data data/cache --out runs/base --config paper",
    no_args_is_help=True,
)
_D = TrainArgs()


@app.command("base")
def base(
    data: Path = typer.Option(..., "--data", "-d", help="A sample cache (`gendrive data cache`).", exists=True),
    out: Path = typer.Option(Path(_D.out), "--out", "-o", help="Run directory; an existing run is resumed."),
    config: str = typer.Option(_D.config, "--config", "-c", help="Model preset: small or paper."),
    overrides: list[str] = typer.Option(
        [], "--set", help="Override a model config field, key=value (repeatable; dotted keys for nested fields)."
    ),
    batch_size: int = typer.Option(_D.batch_size, "--batch-size", "-b", min=1, help="Samples per step per process."),
    epochs: float = typer.Option(_D.epochs, "--epochs", help="Passes over the train split."),
    max_steps: int = typer.Option(_D.max_steps, "--max-steps", min=0, help="Optimizer steps (overrides --epochs)."),
    lr: float = typer.Option(_D.lr, "--lr", help="Initial learning rate (decayed x0.95 every 1000 steps)."),
    lr_decay: float = typer.Option(_D.lr_decay, "--lr-decay", help="Learning rate factor every --lr-decay-every."),
    lr_decay_every: int = typer.Option(_D.lr_decay_every, "--lr-decay-every", min=1, help="Steps between decays."),
    seed: int = typer.Option(_D.seed, "--seed", help="Seed of weights, data order, noise and validation."),
    device: str = typer.Option(_D.device, "--device", help="auto, cpu or cuda."),
    num_workers: int = typer.Option(_D.num_workers, "--workers", "-j", min=0, help="DataLoader workers."),
    val_every: int = typer.Option(_D.val_every, "--val-every", min=0, help="Validate every N steps (0: at the end)."),
    val_batches: int = typer.Option(_D.val_batches, "--val-batches", min=0, help="Batches per validation (0: all)."),
    val_samples: int = typer.Option(_D.val_samples, "--val-samples", min=1, help="Generated scenes per val sample."),
    ckpt_every: int = typer.Option(_D.ckpt_every, "--ckpt-every", min=0, help="Checkpoint every N steps."),
    log_every: int = typer.Option(_D.log_every, "--log-every", min=1, help="Log scalars every N steps."),
    no_progress: bool = typer.Option(False, "--no-progress", help="No progress bar."),
) -> None:
    """Train the base diffusion model with Eq. (3); checkpoints, TensorBoard logs and metrics under --out.

    Run the same command again to resume from the newest checkpoint. Under `torchrun` every process trains on
    its share of each epoch (DDP).

    Examples:

        gendrive train base --data cache/small --out runs/small --config small --epochs 5

        gendrive train base --data cache/womd --out runs/paper --config paper --set dropout=0.0 --max-steps 50000

        torchrun --nproc_per_node 8 -m gendrive train base --data cache/womd --out runs/paper --config paper
    """
    args = TrainArgs(
        data=str(data),
        out=str(out),
        config=config,
        overrides=tuple(overrides),
        seed=seed,
        device=device,
        batch_size=batch_size,
        epochs=epochs,
        max_steps=max_steps,
        lr=lr,
        lr_decay=lr_decay,
        lr_decay_every=lr_decay_every,
        num_workers=num_workers,
        val_every=val_every,
        val_batches=val_batches,
        val_samples=val_samples,
        ckpt_every=ckpt_every,
        log_every=log_every,
        progress=not no_progress,
    )
    from gendrive.train.base import train

    try:
        metrics = train(args)
    except (ValueError, FileNotFoundError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=2) from exc
    typer.echo(" ".join(f"{k}={v:.4g}" for k, v in metrics.items() if not k.endswith("_gt")))

"""`gendrive train ...`: train the base diffusion model and fine-tune it with DDPO (and, later, the reward model)."""

from __future__ import annotations

from pathlib import Path

import typer

from gendrive.models.hub import DEFAULT_PRETRAINED, PREFIX
from gendrive.train.args import TrainArgs
from gendrive.train.ddpo_args import NORMALIZE_MODES, DDPOArgs
from gendrive.train.reward_args import RewardArgs

app = typer.Typer(
    help="Train the Gen-Drive networks.\n\n"
    "Examples:\n\n"
    "    gendrive train base --data data/cache-small --out runs/base-small --config small\n\n"
    "    torchrun --nproc_per_node 8 -m gendrive train base --data data/cache --out runs/base --config paper\n\n"
    "    gendrive train ddpo --data data/cache-ft --base runs/base --reward pdm --out runs/ddpo\n\n"
    "    gendrive train reward --pairs runs/prefs --judge rules --generator runs/base --out runs/reward",
    no_args_is_help=True,
)
_D = TrainArgs()
_F = DDPOArgs()
_R = RewardArgs()


@app.command("base")
def base(
    data: Path = typer.Option(..., "--data", "-d", help="A sample cache (`gendrive data cache`).", exists=True),
    out: Path = typer.Option(Path(_D.out), "--out", "-o", help="Run directory; an existing run is resumed."),
    config: str = typer.Option(
        _D.config, "--config", "-c", help="Model preset: small, medium (small's samples, D = 128, 4 + 4 layers), paper."
    ),
    overrides: list[str] = typer.Option(
        [], "--set", help="Override a model config field, key=value (repeatable; dotted keys for nested fields)."
    ),
    init: str = typer.Option(
        _D.init,
        "--init",
        help="Start from these weights (checkpoint, run or pretrained:NAME) and their model config; fresh optimizer. "
        "With --set encoder_layers=N / decoder_layers=N above theirs, the model is grown deeper (added blocks start "
        "as the identity).",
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
    perturb: float = typer.Option(
        _D.perturb,
        "--perturb",
        min=0.0,
        max=1.0,
        help="Share of moving egos placed beside their logged pose with a target back to the log (0: off, paper).",
    ),
    perturb_lateral: float = typer.Option(_D.perturb_lateral, "--perturb-lateral", min=0.0, help="Max offset [m]."),
    perturb_heading: float = typer.Option(_D.perturb_heading, "--perturb-heading", min=0.0, help="Max turn [rad]."),
    perturb_return: float = typer.Option(
        _D.perturb_return, "--perturb-return", min=0.1, help="Seconds until the target is back on the log."
    ),
    ema: float = typer.Option(
        _D.ema,
        "--ema",
        min=0.0,
        max=0.99999,
        help="Decay of the weights' moving average that checkpoints hold and validation scores (0: none, paper).",
    ),
    no_progress: bool = typer.Option(False, "--no-progress", help="No progress bar."),
) -> None:
    """Train the base diffusion model with Eq. (3); checkpoints, TensorBoard logs and metrics under --out.

    Run the same command again to resume from the newest checkpoint. Under `torchrun` every process trains on
    its share of each epoch (DDP).

    Examples:

        gendrive train base --data cache/small --out runs/small --config small --epochs 5

        gendrive train base --data cache/womd --out runs/paper --config paper --set dropout=0.0 --max-steps 50000

        gendrive train base --data cache/sumo10k --out runs/sumo --config small --perturb 0.5 --perturb-lateral 1.0

        gendrive train base --data cache/sumo10k --out runs/sumo-ema --config small --ema 0.999

        gendrive train base --data cache/sumo10k --out runs/longer --init pretrained:sumo-small-v2-avg20k --lr 2e-4

        gendrive train base -d cache/sumo10k -o runs/deeper --init pretrained:sumo-small-v5 --set decoder_layers=4

        torchrun --nproc_per_node 8 -m gendrive train base --data cache/womd --out runs/paper --config paper
    """
    args = TrainArgs(
        data=str(data),
        out=str(out),
        config=config,
        init=init,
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
        perturb=perturb,
        perturb_lateral=perturb_lateral,
        perturb_heading=perturb_heading,
        perturb_return=perturb_return,
        ema=ema,
        progress=not no_progress,
    )
    from gendrive.train.base import train

    try:
        metrics = train(args)
    except (ValueError, FileNotFoundError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=2) from exc
    typer.echo(" ".join(f"{k}={v:.4g}" for k, v in metrics.items() if not k.endswith("_gt")))


@app.command("ddpo")
def ddpo(
    data: Path = typer.Option(..., "--data", "-d", help="A sample cache of fine-tuning contexts.", exists=True),
    base: str = typer.Option(
        f"{PREFIX}{DEFAULT_PRETRAINED}", "--base", help="The base generator: a run, a checkpoint or pretrained:NAME."
    ),
    out: Path = typer.Option(Path(_F.out), "--out", "-o", help="Run directory; an existing run is resumed."),
    reward: str = typer.Option(
        _F.reward,
        "--reward",
        "-r",
        help="pdm, zero (the control: the regulariser alone), another registered reward (e.g. rules), or a scene "
        "evaluator's run.",
    ),
    split: str = typer.Option(_F.split, "--split", help="The cache split the contexts come from."),
    scenarios: Path = typer.Option(
        None, "--scenarios", help="Where the cache's source scenarios are (pdm), if not where it was built from."
    ),
    steps: int = typer.Option(_F.steps, "--steps", min=0, help="T, fine-tuning steps."),
    scenes_per_step: int = typer.Option(_F.scenes_per_step, "--scenes", "-m", min=1, help="m, scenes per step."),
    samples_per_context: int = typer.Option(
        _F.samples_per_context, "--samples-per-context", min=1, help="Scenes per context (m / this contexts)."
    ),
    inner_iterations: int = typer.Option(_F.inner_iterations, "--inner", min=1, help="I, updates per step."),
    lr: float = typer.Option(_F.lr, "--lr", help="Learning rate (constant)."),
    clip_range: float = typer.Option(_F.clip_range, "--clip", help="ε, the ratio clip of Eq. (6)."),
    alpha: float = typer.Option(_F.regularizer_weight, "--alpha", help="α, the regulariser weight of Eq. (5)."),
    normalize: str = typer.Option(
        _F.normalize, "--normalize", help=f"Reward normalisation: {' or '.join(NORMALIZE_MODES)}."
    ),
    micro_batch: int = typer.Option(
        _F.micro_batch, "--micro-batch", min=0, help="Contexts per backward pass (0: all at once)."
    ),
    seed: int = typer.Option(_F.seed, "--seed", help="Seed of the context order and the rollout noise."),
    device: str = typer.Option(_F.device, "--device", help="auto, cpu or cuda."),
    log_every: int = typer.Option(_F.log_every, "--log-every", min=1, help="Log scalars every N steps."),
    ckpt_every: int = typer.Option(_F.ckpt_every, "--ckpt-every", min=0, help="Checkpoint every N steps."),
    keep_checkpoints: int = typer.Option(
        _F.keep_checkpoints, "--keep-checkpoints", min=0, help="Newest checkpoints kept (0: all, for ddpo-sweep)."
    ),
    eval_every: int = typer.Option(
        _F.eval_every, "--eval-every", min=0, help="Evaluate closed loop every N steps, keep the best (0: off)."
    ),
    eval_data: Path = typer.Option(
        None, "--eval-data", exists=True, help="Validation scenarios for --eval-every (disjoint from --data)."
    ),
    eval_samples: int = typer.Option(1, "--eval-samples", min=1, help="Scenes per plan in the evaluation."),
    eval_limit: int = typer.Option(None, "--eval-limit", min=1, help="Evaluate the first K scenarios only."),
    eval_workers: int = typer.Option(1, "--eval-workers", min=1, help="Evaluation processes (1: inline)."),
    no_progress: bool = typer.Option(False, "--no-progress", help="No progress bar."),
) -> None:
    """Fine-tune a base generator with DDPO (Algorithm 1, Eqs. (5)-(6)): m scenes per step from the current
    denoiser, scored by the reward, normalised, then I clipped policy updates of the denoiser (the encoder is
    frozen) with the regulariser to the logged futures. Paper defaults: m = 32, I = 5, T = 1000, lr 1e-5,
    ε = 0.01, α = 10. Run the same command again to resume.

    Examples:

        gendrive train ddpo --data cache/ft --base runs/base-small --reward pdm --out runs/ddpo-pdm

        gendrive train ddpo --data cache/ft --base runs/base --reward pdm --steps 2000 --eval-every 250
        --eval-data runs/val-suite --eval-limit 30 --eval-workers 2 --out runs/ddpo-pdm

        torchrun --nproc_per_node 8 -m gendrive train ddpo --data cache/ft --base runs/base --out runs/ddpo
    """
    if eval_every and eval_data is None:
        raise typer.BadParameter("--eval-every needs --eval-data", param_hint="--eval-data")
    from gendrive.features.dataset import CachedSamples
    from gendrive.planning.gendrive_planner import pick_device
    from gendrive.prefs import rules_reward
    from gendrive.sim.checkpoint_eval import ClosedLoopValidator, check_disjoint
    from gendrive.sim.rewards import RewardContext, reward_from_name
    from gendrive.train.checkpoint import resolve_checkpoint
    from gendrive.train.ddpo import train_ddpo

    try:
        args = DDPOArgs(
            data=str(data),
            split=split,
            base=str(resolve_checkpoint(base)),
            out=str(out),
            reward=reward,
            seed=seed,
            device=device,
            steps=steps,
            scenes_per_step=scenes_per_step,
            samples_per_context=samples_per_context,
            inner_iterations=inner_iterations,
            lr=lr,
            clip_range=clip_range,
            regularizer_weight=alpha,
            normalize=normalize,
            micro_batch=micro_batch,
            log_every=log_every,
            ckpt_every=ckpt_every,
            keep_checkpoints=keep_checkpoints,
            eval_every=eval_every,
            eval_data=str(eval_data or ""),
            progress=not no_progress,
        )
        samples = CachedSamples(args.data, args.split)
        context = RewardContext(samples, str(scenarios) if scenarios else None, pick_device(device), args.base)
        rules_reward.register()
        reward_fn = reward_from_name(reward, context)
        validator = None
        if eval_every:
            validator = ClosedLoopValidator(str(eval_data), eval_samples, workers=eval_workers, limit=eval_limit)
            check_disjoint(samples, validator)
        summary = train_ddpo(args, reward_fn, validator)
    except (ValueError, FileNotFoundError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=2) from exc
    except FloatingPointError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=1) from exc
    shown = ("reward/mean", "reward/std", "ddpo/approx_kl", "ddpo/clip_fraction", "scenes/collision", "scenes/offroad")
    typer.echo(" ".join(f"{k}={summary[k]:.4g}" for k in shown if k in summary))


@app.command("ddpo-sweep")
def ddpo_sweep(
    run: Path = typer.Argument(..., help="A `gendrive train ddpo` run folder.", exists=True, file_okay=False),
    steps: str = typer.Option(..., "--steps", help="DDPO steps to evaluate, comma-separated (0: the base model)."),
    data: Path = typer.Option(None, "--data", exists=True, help="A validation suite: a dataset or raw scenarios."),
    bench: str = typer.Option(None, "--bench", help="A benchmark instead of --data: a name or a built folder."),
    out: Path = typer.Option(None, "--out", "-o", help="Output folder [default: RUN/sweep]."),
    samples: int = typer.Option(16, "--samples", min=1, help="Scenes per plan (the paper's Table III: multiple)."),
    select: str = typer.Option(
        None, "--select", help="Plan selection: pdm, medoid or learned [default: learned with --evaluator, else pdm]."
    ),
    evaluator: str = typer.Option(None, "--evaluator", help="The scene evaluator of select=learned (a reward run)."),
    limit: int = typer.Option(None, "--limit", min=1, help="Evaluate the first K scenarios only."),
    workers: int = typer.Option(1, "--workers", "-j", min=1, help="Evaluation processes (1: inline)."),
    seed: int = typer.Option(0, "--seed", help="The planner's noise seed."),
) -> None:
    """Table III: a fine-tuning run's checkpoints at the given DDPO steps, each evaluated closed loop on a suite
    (nuPlan CLS-NR, as `gendrive eval`), score / collision / progress against the step in OUT/table3.json.
    Finished evaluations are reused on a rerun. Fine-tune with --ckpt-every dividing the steps and
    --keep-checkpoints 0 so that the checkpoints are kept.

    Examples:

        gendrive train ddpo-sweep runs/ddpo --steps 500,1000,1500,2000 --bench sumo-300 --evaluator runs/reward
        --limit 60 -j 2

        gendrive train ddpo-sweep runs/ddpo-pdm --steps 0,100,200 --data runs/val-suite --samples 1
    """
    from rich.console import Console

    from gendrive.cli.eval import bench_folder
    from gendrive.data import ReadError
    from gendrive.sim.checkpoint_eval import ClosedLoopValidator, sweep_checkpoints

    if (data is None) == (bench is None):
        raise typer.BadParameter("give either --data or --bench", param_hint="--data / --bench")
    try:
        wanted = [int(s) for s in steps.split(",") if s.strip()]
    except ValueError as exc:
        raise typer.BadParameter(f"not a comma-separated list of steps: {steps!r}", param_hint="--steps") from exc
    suite = bench_folder(bench, workers) if bench is not None else data
    rule = select or ("learned" if evaluator else "pdm")
    validator = ClosedLoopValidator(
        str(suite), samples, rule, workers, limit, seed, evaluator=evaluator, bench=bench is not None
    )
    console = Console()

    def show(row: dict) -> None:
        state = "reused" if row["reused"] else "evaluated"
        figures = ", ".join(f"{k} {row[k]:.4f}" for k in ("score", "collision", "progress") if row[k] is not None)
        console.print(f"step {row['step']}: {figures} ({row['scenarios_scored']} scenarios, {state})")

    try:
        result = sweep_checkpoints(run, wanted, validator, out or run / "sweep", on_step=show)
    except (ValueError, RuntimeError) as exc:  # ReadError included
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=2 if isinstance(exc, ReadError) else 1) from exc
    console.print(f"best step {result['best_step']}; wrote {(out or run / 'sweep') / 'table3.json'}")


@app.command("reward")
def reward(
    pairs: Path = typer.Option(
        ..., "--pairs", help="A preference store folder, or an .npz pair file (PairDataset.save).", exists=True
    ),
    judge: str = typer.Option(..., "--judge", help="Train on this judge's labels (and on the filter-decided pairs)."),
    generator: str = typer.Option(
        ...,
        "--generator",
        "-g",
        help="The generator whose scenes the pairs hold: a run, checkpoint or pretrained:NAME.",
    ),
    out: Path = typer.Option(Path(_R.out), "--out", "-o", help="Run directory; an existing run is resumed."),
    config: str = typer.Option(_R.config, "--config", "-c", help="Evaluator preset: small or paper."),
    overrides: list[str] = typer.Option(
        [], "--set", help="Override an evaluator config field, key=value (repeatable)."
    ),
    batch_size: int = typer.Option(_R.batch_size, "--batch-size", "-b", min=1, help="Pairs per step per process."),
    epochs: float = typer.Option(_R.epochs, "--epochs", help="Passes over the training pairs."),
    max_steps: int = typer.Option(_R.max_steps, "--max-steps", min=0, help="Optimizer steps (overrides --epochs)."),
    lr: float = typer.Option(_R.lr, "--lr", help="Initial learning rate (decayed x0.95 every 1000 steps)."),
    reconstruction_weight: float = typer.Option(
        _R.reconstruction_weight, "--recon-weight", min=0.0, help="Weight of the ego-plan reconstruction loss."
    ),
    val_fraction: float = typer.Option(
        _R.val_fraction, "--val-fraction", min=0.0, max=0.9, help="Share of the contexts whose pairs are held out."
    ),
    no_filtered: bool = typer.Option(False, "--no-filtered", help="Leave out the filter-decided pairs."),
    seed: int = typer.Option(_R.seed, "--seed", help="Seed of weights, held-out split, pair order and dropout."),
    device: str = typer.Option(_R.device, "--device", help="auto, cpu or cuda."),
    val_every: int = typer.Option(_R.val_every, "--val-every", min=0, help="Report held-out accuracy every N steps."),
    ckpt_every: int = typer.Option(_R.ckpt_every, "--ckpt-every", min=0, help="Checkpoint every N steps."),
    log_every: int = typer.Option(_R.log_every, "--log-every", min=1, help="Log scalars every N steps."),
    no_progress: bool = typer.Option(False, "--no-progress", help="No progress bar."),
) -> None:
    """Train the scene evaluator (reward model) on pairwise preferences with Eq. (4), the Bradley-Terry loss, plus
    the ego-plan reconstruction loss; ties count with target 1/2. The pairs of a seeded share of the contexts are
    held out: val.json reports, per judge, the evaluator's pair accuracy on them next to ranking by the PDM score
    (when the pairs carry it). Run the same command again to resume; torchrun trains with DDP.

    Examples:

        gendrive train reward --pairs runs/prefs --judge rules --generator runs/base-small --out runs/reward

        gendrive train reward --pairs pairs.npz --judge vlm --generator runs/base --config paper --out runs/reward

        torchrun --nproc_per_node 8 -m gendrive train reward --pairs runs/prefs --judge vlm --generator runs/base
        --config paper --out runs/reward-paper
    """
    args = RewardArgs(
        pairs=str(pairs),
        judge=judge,
        generator=generator,
        out=str(out),
        config=config,
        overrides=tuple(overrides),
        seed=seed,
        device=device,
        include_filtered=not no_filtered,
        val_fraction=val_fraction,
        reconstruction_weight=reconstruction_weight,
        batch_size=batch_size,
        epochs=epochs,
        max_steps=max_steps,
        lr=lr,
        val_every=val_every,
        ckpt_every=ckpt_every,
        log_every=log_every,
        progress=not no_progress,
    )
    from gendrive.train.reward import train as train_reward

    try:
        report = train_reward(args)
    except (ValueError, FileNotFoundError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=2) from exc
    except FloatingPointError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=1) from exc
    for name, row in report["accuracy"].items():
        pdm = f", PDM ranking {row['pdm']:.3f}" if row["pdm"] is not None else ""
        evaluator = "n/a" if row["evaluator"] is None else f"{row['evaluator']:.3f}"
        typer.echo(f"{name}: held-out pair accuracy {evaluator}{pdm} ({row['pairs']} decided pairs)")


@app.command("export")
def export(
    checkpoint: Path = typer.Argument(..., help="A training run (its newest checkpoint) or a checkpoint directory."),
    name: str = typer.Option(..., "--name", help="Published name: loaded later as --checkpoint pretrained:NAME."),
    recipe: Path = typer.Option(
        None, "--recipe", help="JSON file describing the data recipe and the commands that reproduce the weights."
    ),
    fp32: bool = typer.Option(False, "--fp32", help="Keep float32 weights (default: float16, half the size)."),
) -> None:
    """Publish a trained generator or scene evaluator inside the package (gendrive/models/weights/NAME:
    safetensors, config, recipe, training log), so that eval, prefs and train ddpo load it by name (an evaluator:
    `-p evaluator=pretrained:NAME`, `--reward pretrained:NAME`).

    Examples:

        gendrive train export runs/small10k-perturb/checkpoints/step-00008000 --name sumo-small-v2 --recipe recipe.json

        gendrive eval --bench sumo-300 --planner gendrive --checkpoint pretrained:sumo-small-v2 --out runs/eval/pub

        gendrive train export runs/reward-ema20k/checkpoints/step-00001200 --name sumo-small-evaluator-v1 --fp32
    """
    import json

    from gendrive.data import ReadError
    from gendrive.models.hub import export_pretrained
    from gendrive.train.checkpoint import resolve_checkpoint

    try:
        source = resolve_checkpoint(checkpoint)
        described = json.loads(recipe.read_text()) if recipe else {}
    except (ReadError, OSError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=2) from exc
    folder = export_pretrained(source, name, described, fp16=not fp32)
    size = sum(p.stat().st_size for p in folder.iterdir()) / 2**20
    typer.echo(f"published {source} as pretrained:{name} in {folder} ({size:.1f} MiB)")

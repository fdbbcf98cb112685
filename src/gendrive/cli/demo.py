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
    perturb: float = typer.Option(
        _D.perturb,
        "--perturb",
        min=0.0,
        max=1.0,
        help="Share of egos perturbed in training (--perturb of train base; 0: paper).",
    ),
    ema: float = typer.Option(
        _D.ema, "--ema", min=0.0, max=0.99999, help="Weight average of the trained model (train base --ema; 0: paper)."
    ),
    val_every: int = typer.Option(_D.val_every, "--val-every", min=0, help="Validate every N steps (0: at the end)."),
    samples: int = typer.Option(_D.samples, "--samples", min=2, help="Scenes per plan of the multiple-sample row."),
    cases: int = typer.Option(_D.cases, "--cases", min=0, help="BEV pictures of the N best and N worst scenarios."),
    threads: int = typer.Option(_D.threads, "--threads", min=1, help="torch threads (training, each eval worker)."),
    seed: int = typer.Option(_D.seed, "--seed", help="Seed of the towns, the model and the sampling."),
    pretrained: str = typer.Option(
        _D.pretrained, "--pretrained", help="Published checkpoint evaluated next to the demo's model ('' for none)."
    ),
    pref_model: str = typer.Option(
        _D.pref_model,
        "--pref-model",
        help="Generator the preference, evaluator and DDPO stages start from: published (--pretrained) or trained.",
    ),
    anchors: int = typer.Option(_D.anchors, "--anchors", min=2, help="K-means anchors = samples per preference scene."),
    pref_split: str = typer.Option(_D.pref_split, "--pref-split", help="Cache split of the preference scenes."),
    pref_scenes: int = typer.Option(_D.pref_scenes, "--pref-scenes", min=1, help="Preference scenes generated."),
    pairs: int = typer.Option(_D.pairs, "--pairs", min=1, help="Pairs drawn per preference scene."),
    min_discrepancy: float = typer.Option(
        _D.min_discrepancy, "--min-discrepancy", min=0.0, help="Drop pairs whose plans are closer than this [m]."
    ),
    judge: str = typer.Option(_D.judge, "--judge", help="Judge of the pairs the filters leave: rules, pdm or vlm."),
    judge_option: list[str] = typer.Option(
        [], "--judge-option", "-O", help="A judge option key=value (repeatable), as `gendrive prefs judge -o`."
    ),
    reward_steps: int = typer.Option(_D.reward_steps, "--reward-steps", min=1, help="Scene evaluator steps."),
    reward_batch: int = typer.Option(_D.reward_batch, "--reward-batch", min=1, help="Pairs per evaluator step."),
    pair_views: int = typer.Option(_D.pair_views, "--pair-views", min=0, help="Judged pairs pictured in the report."),
    ddpo_steps: int = typer.Option(_D.ddpo_steps, "--ddpo-steps", min=1, help="DDPO steps (the paper 1000)."),
    ddpo_scenes: int = typer.Option(_D.ddpo_scenes, "--ddpo-scenes", min=2, help="m, scenes per DDPO step."),
    ddpo_samples_per_context: int = typer.Option(
        _D.ddpo_samples_per_context, "--ddpo-samples-per-context", min=2, help="DDPO scenes per context."
    ),
    ddpo_lr: float = typer.Option(_D.ddpo_lr, "--ddpo-lr", min=0.0, help="DDPO learning rate (the paper 1e-5)."),
    ddpo_alpha: float = typer.Option(
        _D.ddpo_alpha, "--ddpo-alpha", min=0.0, help="DDPO regulariser weight, alpha of Eq. (5) (the paper 10)."
    ),
    ddpo_reward: str = typer.Option(
        _D.ddpo_reward, "--reward", help="DDPO reward: learned (the demo's evaluator), pdm, rules or a reward run."
    ),
    reactive: bool = typer.Option(
        _D.reactive,
        "--reactive/--no-reactive",
        help="Also score the baselines and Gen-Drive single with reactive IDM agents (CLS-R).",
    ),
    force: bool = typer.Option(False, "--force", help="Redo every stage instead of reusing finished ones."),
) -> None:
    """Run Gen-Drive end to end on a fresh machine: synthesise SUMO towns, cache samples, train the small model,
    evaluate it closed loop at 1 Hz on held-out towns next to PDM-Closed, IDM, constant velocity and log replay,
    then, from the published checkpoint (--pref-model trained: from the demo's model), train the scene evaluator
    on judged pairs of guided scenes ("Multiple + Learned") and fine-tune the generator with DDPO ("fine-tuned
    single" and "Multiple"), score the baselines and Gen-Drive single again with reactive
    IDM agents (CLS-R; --no-reactive skips it), and write OUT/report.html (score table with CLS-NR and CLS-R
    columns, Table I layout, training curves, BEV cases, judged pairs, config, stage timings; also
    OUT/scores.json and OUT/timings.json).

    Examples:

        gendrive demo --out runs/demo

        gendrive demo --out runs/demo --judge pdm

        gendrive demo --out runs/demo --judge vlm -O base_url=http://127.0.0.1:8000/v1 -O model=qwen2-vl
        -O no_key=true

        gendrive demo --out /tmp/tiny --scenarios 8 --train-steps 60 --eval-scenarios 2 --samples 2 --cases 1
        --anchors 4 --pref-scenes 3 --pairs 6 --min-discrepancy 0 --reward-steps 2 --reward-batch 4 --ddpo-steps 1
        --ddpo-scenes 4 --ddpo-samples-per-context 2

        gendrive demo --out runs/demo --no-reactive

        gendrive demo --out runs/demo-paper --ema 0

        gendrive demo --out runs/demo --pref-model trained --pretrained ""

        gendrive demo --out runs/demo-paper-ddpo --ddpo-lr 1e-5 --ddpo-alpha 10
    """
    from gendrive.demo.pipeline import DemoError, run_demo

    try:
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
            perturb=perturb,
            ema=ema,
            val_every=val_every,
            samples=samples,
            threads=threads,
            cases=cases,
            pretrained=pretrained,
            pref_model=pref_model,
            anchors=anchors,
            pref_split=pref_split,
            pref_scenes=pref_scenes,
            pairs=pairs,
            min_discrepancy=min_discrepancy,
            judge=judge,
            judge_options=tuple(judge_option),
            reward_steps=reward_steps,
            reward_batch=reward_batch,
            pair_views=pair_views,
            ddpo_steps=ddpo_steps,
            ddpo_scenes=ddpo_scenes,
            ddpo_samples_per_context=ddpo_samples_per_context,
            ddpo_lr=ddpo_lr,
            ddpo_alpha=ddpo_alpha,
            ddpo_reward=ddpo_reward,
            reactive=reactive,
            force=force,
        )
    except ValueError as exc:  # settings that contradict each other
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=1) from exc
    command = "gendrive " + shlex.join(sys.argv[sys.argv.index("demo") :]) if "demo" in sys.argv else "gendrive demo"
    try:
        run_demo(config, command=command)
    except (DemoError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=1) from exc

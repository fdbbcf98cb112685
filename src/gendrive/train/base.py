"""Training the base diffusion model (§III-C, Eq. (3)), CleanRL-style: read `train` from top to bottom.

One process on CPU or GPU, or several under `torchrun` (DDP, gloo on CPU, nccl on CUDA), with the same code.
bf16 autocast on CUDA. Every `ckpt_every` steps a checkpoint (safetensors, `gendrive.train.checkpoint`) is written
with the resolved model config and these arguments; a rerun with the same `--out` resumes from the newest one
(same batches, same noise: the data order and the noise of a step depend only on the seed, the rank and the
step). TensorBoard logs go to `OUT/tb`, every logged scalar also to `OUT/metrics.jsonl`.

Paper settings (§III-F): AdamW, lr 2e-4 decayed ×0.95 every 1k steps, batch 16 per GPU, 20 epochs. Weight decay
0.01 comes from VBD (config/VBD.yaml); gradient clipping at norm 1 is ours (the paper does not say).

With `--init CHECKPOINT` a new run starts from that checkpoint's weights (its model config, a fresh optimizer and
schedule from step 0): a published model trained longer or on other data. A run that has checkpoints of its own
resumes from them instead.

With `--ema β` (not in the paper) the loop keeps an exponential moving average of the weights
(`gendrive.train.weight_average`), which checkpoints hold as their model and which validation scores.

Validation (`evaluate`): the Eq. (3) loss on `val_batches` batches drawn over the whole validation split (a seeded
shuffle, the same samples at every validation), and S generated scenes per sample scored by
`gendrive.train.scene_metrics` (ADE/FDE of the ego plan and all agents, minADE over S, collision and off-road
rates, with the logged futures' rates as a reference).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, Sampler
from torch.utils.tensorboard import SummaryWriter

from gendrive.features.dataset import BlockBatchSampler, CachedSamples
from gendrive.models.config import ModelConfig, apply_overrides, config_to_dict
from gendrive.models.evaluator import generator_config
from gendrive.models.generator import GenDrive, autocast_for
from gendrive.train.args import TrainArgs
from gendrive.train.checkpoint import (
    check_cache_features,
    checkpoint_dir,
    latest_checkpoint,
    load_checkpoint,
    load_init_weights,
    resolve_checkpoint,
    save_checkpoint,
)
from gendrive.train.perturbation import EgoPerturbation, perturb_ego
from gendrive.train.scene_metrics import MetricSums, scene_metrics
from gendrive.train.weight_average import average_decay, new_average, update_average


@dataclass(frozen=True)
class ProcessInfo:
    """This process in a `torchrun` job (or alone: world 1, rank 0).

    Attributes:
        world: number of processes.
        rank: this process's rank.
        local_rank: its rank on this machine (its GPU).
        device: where it computes.
    """

    world: int
    rank: int
    local_rank: int
    device: torch.device

    @property
    def lead(self) -> bool:
        """Rank 0, which logs and writes checkpoints."""
        return self.rank == 0


def setup_process(device: str) -> ProcessInfo:
    """Read torchrun's environment, pick the device and join the process group (nccl on CUDA, gloo on CPU).

    Args:
        device: `auto` (CUDA when available), `cpu` or `cuda`; on CUDA each rank takes cuda:LOCAL_RANK.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank, local_rank = int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0"))
    use_cuda = device == "cuda" or (device == "auto" and torch.cuda.is_available())
    where = torch.device(f"cuda:{local_rank}" if use_cuda else "cpu")
    if use_cuda:
        torch.cuda.set_device(where)
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if use_cuda else "gloo")
    return ProcessInfo(world, rank, local_rank, where)


def progress_bar(title: str, enabled: bool) -> Progress:
    """A rich progress bar with a status field, elapsed time and ETA."""
    return Progress(
        TextColumn(f"[bold]{title}[/bold]"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        disable=not enabled,
    )


class ScalarLog:
    """Named scalars to TensorBoard (`OUT/tb`) and to `OUT/metrics.jsonl` (one JSON object per call), lead only.

    Args:
        out: the run directory.
        lead: whether this process writes (rank 0).
        resume_step: when resuming from this step, drop what an interrupted run logged after it (TensorBoard
            events and JSONL rows), so the resumed curve is the uninterrupted one; None keeps everything.
    """

    def __init__(self, out: Path, lead: bool, resume_step: int | None = None) -> None:
        self.out, self.lead = out, lead
        self.writer = None
        if not lead:
            return
        out.mkdir(parents=True, exist_ok=True)
        purge = None if resume_step is None else resume_step + 1
        self.writer = SummaryWriter(str(out / "tb"), purge_step=purge)
        jsonl = out / "metrics.jsonl"
        if resume_step is not None and jsonl.exists():
            rows = [line for line in jsonl.read_text().splitlines() if json.loads(line)["step"] <= resume_step]
            jsonl.write_text("".join(row + "\n" for row in rows))

    def __call__(self, step: int, values: dict[str, float]) -> None:
        if not self.lead:
            return
        for name, value in values.items():
            self.writer.add_scalar(name, value, step)
        with (self.out / "metrics.jsonl").open("a") as f:
            f.write(json.dumps({"step": step, **values}) + "\n")

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


class SkipSampler(Sampler[list[int]]):
    """A batch sampler without its first `skip` batches (to resume mid-epoch without reading them)."""

    def __init__(self, batches: BlockBatchSampler, skip: int):
        self.batches, self.skip = batches, skip

    def __len__(self) -> int:
        return max(len(self.batches) - self.skip, 0)

    def __iter__(self) -> Iterator[list[int]]:
        return itertools.islice(iter(self.batches), self.skip, None)


def step_generator(seed: int, rank: int, step: int) -> torch.Generator:
    """The source of a training step's noise levels and noise: a function of (seed, rank, step) only."""
    return torch.Generator().manual_seed(int(np.random.SeedSequence([seed, rank, step]).generate_state(1)[0]))


def learning_rate(args: TrainArgs, step: int) -> float:
    """lr 2e-4 decayed ×0.95 every 1k steps (paper §III-F), as a function of the step."""
    return args.lr * args.lr_decay ** (step // args.lr_decay_every)


def to_device(batch: dict[str, torch.Tensor], device: torch.device) -> dict[str, torch.Tensor]:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def validation_sampler(
    num_samples: int, batch_size: int, seed: int, rank: int = 0, world: int = 1
) -> BlockBatchSampler:
    """Validation batches drawn over the whole split by a seeded shuffle, the same at every validation (the first
    `val_batches` of them are scored): samples of many scenarios, not the split's first few."""
    return BlockBatchSampler(num_samples, batch_size, 1, True, seed, drop_last=False, rank=rank, world_size=world)


def sample_noise(model: GenDrive, batch_size: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """One noise level k ~ U{1..K} per scene and Gaussian noise for the N_a × T_f × 2 joint actions."""
    cfg = model.config
    k = torch.randint(1, cfg.diffusion_steps + 1, (batch_size,), generator=generator)
    noise = torch.randn(batch_size, cfg.features.num_predicted, cfg.features.future_steps, 2, generator=generator)
    return k, noise


@torch.no_grad()
def evaluate(
    model: GenDrive, loader: DataLoader, device: torch.device, num_samples: int, max_batches: int, seed: int
) -> dict[str, float]:
    """Validation loss and scene metrics (see the module docstring), averaged over samples and DDP ranks."""
    was_training = model.training
    model.eval()
    sums = MetricSums()
    gen = torch.Generator().manual_seed(seed)
    for i, batch in enumerate(loader):
        if max_batches and i >= max_batches:
            break
        batch = to_device(batch, device)
        B = batch["agents"].shape[0]
        k, noise = sample_noise(model, B, gen)
        with autocast_for(device):
            out = model(batch, k.to(device), noise.to(device))
        sums.add("loss", out.loss, torch.tensor(float(B)))
        scenes = model.generate(batch, num_samples=num_samples, generator=gen)
        for name, (values, weights) in scene_metrics(scenes.states, batch).items():
            sums.add(name, values, weights)
    sums.all_reduce()
    model.train(was_training)
    return sums.means()


@contextmanager
def _checkpoint_on_interrupt(checkpoint, world: int) -> Iterator[None]:
    """Ctrl-C in a single-process run writes a checkpoint before stopping (torchrun stops every rank at once)."""
    try:
        yield
    except KeyboardInterrupt:
        if world == 1:
            checkpoint()
        raise


def train(args: TrainArgs) -> dict[str, float]:
    """Train (or resume) a base diffusion model; returns the final validation metrics (also in OUT/val.json)."""
    # ---------------- distributed set-up, device, seeding ----------------
    process = setup_process(args.device)
    world, rank, device, lead = process.world, process.rank, process.device, process.lead
    use_cuda = device.type == "cuda"
    torch.manual_seed(args.seed)
    out = Path(args.out)

    # ---------------- data ----------------
    train_set, val_set = CachedSamples(args.data, "train"), CachedSamples(args.data, "val")
    train_sampler = BlockBatchSampler(
        len(train_set), args.batch_size, args.block_size, True, args.seed, drop_last=True, rank=rank, world_size=world
    )
    if len(train_sampler) == 0:
        raise ValueError(f"{args.data}: {len(train_set)} training samples make no batch of {args.batch_size} per rank")
    val_sampler = validation_sampler(len(val_set), args.batch_size, args.seed, rank, world)
    val_loader = DataLoader(val_set, sampler=val_sampler, batch_size=None, num_workers=args.num_workers)
    steps_per_epoch = len(train_sampler)
    total_steps = args.max_steps or max(1, math.ceil(args.epochs * steps_per_epoch))

    # ---------------- model and optimizer ----------------
    resume_from = latest_checkpoint(out)
    init = resolve_checkpoint(args.init) if args.init else None
    if init is None:
        model_config = dataclasses.replace(ModelConfig.preset(args.config), features=train_set.config)
    else:
        model_config = init_config = generator_config(init)
        check_cache_features(init_config.features, train_set.config, init, args.data)
    model_config = apply_overrides(model_config, args.overrides)
    model = GenDrive(model_config).to(device)
    if init is not None and resume_from is None:
        load_init_weights(model, init, init_config)
    optimizer = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    average = new_average(model) if args.ema > 0 else None
    config = {"train": config_to_dict(args), "data": {"cache": str(Path(args.data).resolve()), "world_size": world}}
    step = 0
    if resume_from is not None:
        step = load_checkpoint(resume_from, model, optimizer, average)["step"]
    ddp = DistributedDataParallel(model, device_ids=[process.local_rank] if use_cuda else None) if world > 1 else model
    scalars = ScalarLog(out, lead)
    if lead:
        (out / "config.json").write_text(json.dumps({"model": model_config.to_dict(), **config}, indent=2) + "\n")
        if resume_from is not None:
            print(f"resuming from {resume_from} (step {step} of {total_steps})")
        if len(val_set) == 0:
            print(f"warning: {args.data} has no validation samples; no validation metrics")

    def log(values: dict[str, float]) -> None:
        scalars(step, values)

    def checkpoint() -> None:
        if lead:
            save_checkpoint(
                out,
                step,
                model,
                optimizer,
                config,
                {"epoch": step // steps_per_epoch},
                args.keep_checkpoints,
                average,
            )

    def validate() -> dict[str, float]:
        if len(val_set) == 0:
            return {}
        scored = model if average is None else average
        metrics = evaluate(scored, val_loader, device, args.val_samples, args.val_batches, args.seed)
        log({f"val/{name}": value for name, value in metrics.items()})
        return metrics

    perturbation = EgoPerturbation(args.perturb, args.perturb_lateral, args.perturb_heading, args.perturb_return)

    # ---------------- training loop ----------------
    progress = progress_bar("train base", lead and args.progress)
    model.train()
    window_loss, window_start, window_steps = 0.0, time.perf_counter(), 0
    with progress, _checkpoint_on_interrupt(checkpoint, world):
        task = progress.add_task("train", total=total_steps, completed=step, status="")
        while step < total_steps:
            epoch = step // steps_per_epoch
            train_sampler.set_epoch(epoch)
            loader = DataLoader(
                train_set,
                sampler=SkipSampler(train_sampler, step - epoch * steps_per_epoch),
                batch_size=None,
                num_workers=args.num_workers,
                pin_memory=use_cuda,
            )
            for batch in loader:
                # ALGO LOGIC: Eq. (3) with one noise level per scene
                batch = to_device(batch, device)
                generator = step_generator(args.seed, rank, step)
                k, noise = sample_noise(model, batch["agents"].shape[0], generator)
                if perturbation.probability > 0:
                    batch, _ = perturb_ego(batch, perturbation, model_config.features.future_interval, generator)
                for group in optimizer.param_groups:
                    group["lr"] = learning_rate(args, step)
                with autocast_for(device):
                    loss = ddp(batch, k.to(device), noise.to(device)).loss
                if not torch.isfinite(loss):
                    raise FloatingPointError(f"step {step}: the loss is {loss.item()} (diverged); lower --lr")
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), args.grad_clip or float("inf"))
                optimizer.step()
                if average is not None:
                    update_average(average, model, average_decay(args.ema, step))
                step += 1
                window_loss, window_steps = window_loss + loss.item(), window_steps + 1

                # LOGGING, VALIDATION, CHECKPOINTS
                if step % args.log_every == 0 or step == total_steps:
                    elapsed = time.perf_counter() - window_start
                    log(
                        {
                            "losses/denoise_smooth_l1": window_loss / window_steps,
                            "charts/grad_norm": float(grad_norm),
                            "charts/lr": learning_rate(args, step - 1),
                            "charts/samples_per_s": window_steps * args.batch_size * world / elapsed,
                            "charts/epoch": step / steps_per_epoch,
                        }
                    )
                    progress.update(task, status=f"loss {window_loss / window_steps:.3f}")
                    window_loss, window_start, window_steps = 0.0, time.perf_counter(), 0
                progress.update(task, completed=step)
                if args.val_every and step % args.val_every == 0 and step < total_steps:
                    validate()
                if args.ckpt_every and step % args.ckpt_every == 0:
                    checkpoint()
                if step >= total_steps:
                    break

    # ---------------- final checkpoint and validation ----------------
    if not checkpoint_dir(out, step).exists():
        checkpoint()
    metrics = validate()
    if lead:
        (out / "val.json").write_text(json.dumps({"step": step, **metrics}, indent=2) + "\n")
    scalars.close()
    if world > 1:
        torch.distributed.barrier()
    return metrics

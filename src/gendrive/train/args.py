"""`TrainArgs`: the arguments of `gendrive train base` (a plain dataclass: the CLI imports it without torch)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class TrainArgs:
    """Arguments of `gendrive train base` (saved in every checkpoint's config.json under "train")."""

    # general
    data: str = ""
    """a sample cache (`gendrive data cache`) with `train` and `val` splits"""
    out: str = "runs/base"
    """run directory: checkpoints, TensorBoard logs, metrics.jsonl; an existing run is resumed"""
    config: str = "small"
    """model preset: `small` or `paper` (the sample sizes always come from the cache)"""
    init: str = ""
    """start a new run from these weights (a checkpoint, a run's newest or `pretrained:NAME`) with their model
    config (`config` is then not used), a fresh optimizer and the schedule from step 0 ("": random weights)"""
    overrides: tuple[str, ...] = ()
    """`key=value` overrides of the model config (`--set`), dotted keys for nested fields"""
    seed: int = 0
    """seed of the initial weights, the data order, the training noise and the validation samples"""
    device: str = "auto"
    """`auto` (CUDA when available), `cpu`, `cuda`; under torchrun each rank takes cuda:LOCAL_RANK"""
    # optimisation (paper §III-F)
    batch_size: int = 16
    """samples per step per process"""
    epochs: float = 20.0
    """training length in passes over the train split (ignored when max_steps > 0)"""
    max_steps: int = 0
    """training length in optimizer steps (0: from epochs)"""
    lr: float = 2e-4
    lr_decay: float = 0.95
    """the learning rate is multiplied by this every lr_decay_every steps"""
    lr_decay_every: int = 1000
    weight_decay: float = 0.01
    grad_clip: float = 1.0
    """clip the gradient norm (0: off)"""
    ema: float = 0.0
    """decay β of the weights' moving average checkpoints hold as their model (0: none, the paper's; e.g. 0.999;
    `gendrive.train.weight_average`)"""
    block_size: int = 1
    """consecutive cached samples read together (`BlockBatchSampler`; 1: fully shuffled)"""
    num_workers: int = 0
    """DataLoader worker processes"""
    # ego-state perturbation (`gendrive.train.perturbation`; a deviation from the paper, off by default)
    perturb: float = 0.0
    """share of the moving egos placed beside their logged pose, with a target that returns to the log"""
    perturb_lateral: float = 1.0
    """lateral offset ~ U(-this, this) [m]"""
    perturb_heading: float = 0.1
    """heading offset ~ U(-this, this) [rad]"""
    perturb_return: float = 3.0
    """seconds until the perturbed ego's target is back on the log"""
    # validation, logging, checkpoints
    val_every: int = 500
    """validate every this many steps (and at the end; 0: only at the end)"""
    val_batches: int = 8
    """validation batches per evaluation (0: the whole val split)"""
    val_samples: int = 4
    """S, generated scenes per validation sample (for minADE)"""
    log_every: int = 10
    ckpt_every: int = 500
    keep_checkpoints: int = 3
    progress: bool = True
    """show a progress bar (rank 0)"""

"""`RewardArgs`: the arguments of `gendrive train reward` (a plain dataclass: the CLI imports it without torch)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RewardArgs:
    """Arguments of `gendrive train reward` (saved in every checkpoint's config.json under "train").

    Paper settings (§III-F): batch 32 per GPU, 50 epochs. The paper gives no optimiser settings for the reward
    model; the base model's are used (AdamW, lr 2e-4 × 0.95 every 1k steps, weight decay 0.01, clip at norm 1).
    """

    # general
    pairs: str = ""
    """pair data: a preference store folder (`gendrive.train.preference_store`) or an .npz written by
    `gendrive.train.reward.PairDataset.save`"""
    judge: str = ""
    """train on this judge's labels (plus the filter-decided pairs unless `include_filtered` is off)"""
    generator: str = ""
    """the generator run or checkpoint whose scenes the pairs hold: the evaluator takes its feature config and
    records its model config (the planner refuses a generator of another config)"""
    out: str = "runs/reward"
    """run directory: checkpoints, TensorBoard logs, metrics.jsonl, val.json; an existing run is resumed"""
    config: str = "small"
    """evaluator preset: `small` or `paper` (the sample sizes always come from the generator)"""
    overrides: tuple[str, ...] = ()
    """`key=value` overrides of the evaluator config (`--set`)"""
    seed: int = 0
    """seed of the initial weights, the held-out split, the pair order and dropout"""
    device: str = "auto"
    """`auto` (CUDA when available), `cpu`, `cuda`; under torchrun each rank takes cuda:LOCAL_RANK"""
    include_filtered: bool = True
    """also train on the pairs the collision / off-road filters decided (the paper's dataset holds them)"""
    val_fraction: float = 0.1
    """share of the contexts (scenes) whose pairs are held out for the accuracy report"""
    # loss
    reconstruction_weight: float = 0.1
    """weight of the ego-plan reconstruction loss next to the Bradley-Terry loss of Eq. (4) (ours: the paper
    omits the term's weight)"""
    # optimisation
    batch_size: int = 32
    """pairs per step per process"""
    epochs: float = 50.0
    """training length in passes over the training pairs (ignored when max_steps > 0)"""
    max_steps: int = 0
    """training length in optimizer steps (0: from epochs)"""
    lr: float = 2e-4
    lr_decay: float = 0.95
    """the learning rate is multiplied by this every lr_decay_every steps"""
    lr_decay_every: int = 1000
    weight_decay: float = 0.01
    grad_clip: float = 1.0
    """clip the gradient norm (0: off)"""
    # validation, logging, checkpoints
    val_every: int = 500
    """report held-out accuracy every this many steps (and at the end; 0: only at the end)"""
    log_every: int = 10
    ckpt_every: int = 500
    keep_checkpoints: int = 3
    progress: bool = True
    """show a progress bar (rank 0)"""

"""`DDPOArgs`: the arguments of `gendrive train ddpo` (a plain dataclass: the CLI imports it without torch)."""

from __future__ import annotations

from dataclasses import dataclass

#: values of `DDPOArgs.normalize`
NORMALIZE_MODES = ("batch", "context")


@dataclass(frozen=True)
class DDPOArgs:
    """Arguments of `gendrive train ddpo` (saved in every checkpoint's config.json under "ddpo").

    Paper defaults (§III-F "Training Pipeline"): α = 10, ε = 0.01, m = 32 per GPU, lr 1e-5, T = 1000, I = 5.
    """

    # general
    data: str = ""
    """a sample cache (`gendrive data cache`) whose `split` holds the fine-tuning contexts"""
    split: str = "train"
    """the split of `data` the contexts are drawn from"""
    base: str = ""
    """the base generator's checkpoint directory (the CLI resolves run directories and `pretrained:NAME`)"""
    out: str = "runs/ddpo"
    """run directory: checkpoints, TensorBoard logs, metrics.jsonl, eval/, best/; an existing run is resumed"""
    reward: str = "pdm"
    """the reward's name, recorded in the config (the loop receives the reward itself as a callable)"""
    seed: int = 0
    """seed of the context order and of every rollout's noise"""
    device: str = "auto"
    """`auto` (CUDA when available), `cpu`, `cuda`; under torchrun each rank takes cuda:LOCAL_RANK"""
    # Algorithm 1
    steps: int = 1000
    """T, fine-tuning steps"""
    scenes_per_step: int = 32
    """m, generated scenes per step per process (Alg. 1 line 3)"""
    samples_per_context: int = 4
    """scenes generated from each context: m / samples_per_context contexts are encoded per step"""
    inner_iterations: int = 5
    """I, policy updates per step on the same m scenes (Alg. 1 lines 6-9)"""
    lr: float = 1e-5
    """γ, the AdamW learning rate (constant)"""
    clip_range: float = 0.01
    """ε of Eq. (6)"""
    regularizer_weight: float = 10.0
    """α of Eq. (5)"""
    normalize: str = "batch"
    """reward normalisation: `batch` (over the m scenes, Alg. 1 line 5) or `context` (over each context's scenes)"""
    weight_decay: float = 0.01
    """AdamW weight decay (the base training's; the paper does not say)"""
    grad_clip: float = 1.0
    """clip the gradient norm (0: off; ours, as DDPO's reference config; the paper does not say)"""
    micro_batch: int = 0
    """contexts per backward pass (gradients accumulated; 0: all of a step's contexts in one pass)"""
    # logging, checkpoints, evaluation
    log_every: int = 1
    ckpt_every: int = 50
    keep_checkpoints: int = 3
    eval_every: int = 0
    """evaluate closed loop every this many steps (and at the start and end), keeping the best in best/ (0: off)"""
    eval_data: str = ""
    """the validation suite of the closed-loop evaluation (recorded; the loop receives the evaluator)"""
    progress: bool = True
    """show a progress bar (rank 0)"""

    def __post_init__(self) -> None:
        if self.normalize not in NORMALIZE_MODES:
            raise ValueError(f"normalize must be one of {', '.join(NORMALIZE_MODES)}, got {self.normalize!r}")
        if self.samples_per_context < 1 or self.scenes_per_step % self.samples_per_context:
            raise ValueError(
                f"scenes_per_step {self.scenes_per_step} must be a positive multiple of samples_per_context "
                f"{self.samples_per_context}"
            )
        if self.normalize == "context" and self.samples_per_context < 2:
            raise ValueError("per-context normalisation needs samples_per_context >= 2")
        if self.inner_iterations < 1 or self.steps < 0 or self.micro_batch < 0:
            raise ValueError("inner_iterations must be >= 1, steps and micro_batch >= 0")
        if not 0 < self.clip_range < 1:
            raise ValueError(f"clip_range must be in (0, 1), got {self.clip_range}")

    @property
    def contexts_per_step(self) -> int:
        """m / samples_per_context: the cached samples encoded per step."""
        return self.scenes_per_step // self.samples_per_context

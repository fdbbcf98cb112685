"""RL fine-tuning of the generator with DDPO (§III-E, Eqs. (5)-(6), Algorithm 1), CleanRL-style: read `train_ddpo`
from top to bottom.

Every step t (Algorithm 1):

3. `rollout`: C = m / S contexts are drawn from a sample cache and S scenes generated from each with the current
   denoiser (`GenDrive.generate`: the encoder once per context, the S scenes in one batch), keeping every reverse
   transition a_K, ..., a_0 and its log-probability under the sampling policy θ_old, counted on the ego's
   actions only (`log_prob_mask`, Eq. (6) conditions on x^e);
4. the reward, a callable handed in (`RewardFn`: batch, scenes -> (C, S)), scores the m scenes: the loop knows
   nothing of planning or simulation (the PDM score, a rule judge or a learned evaluator are built at or above
   `gendrive.planning`, see `gendrive.sim.rewards`);
5. `normalize_rewards`: over the m scenes (Alg. 1 line 5), or over each context's S scenes (`normalize=context`);
6.-9. I inner iterations of Eq. (5) on the same scenes: every stored transition a_k -> a_{k-1} is re-scored under
   θ (`DiffusionSchedule.step(prev_sample=...)`), giving the ratio ρ_k of the ego's transition probabilities and
   the clipped policy loss of Eq. (6) on every stochastic step; the regulariser α SmoothL1(f(â_0) - x) pulls the
   predicted clean actions of every step, rolled out through the dynamics model f, to the logged future x of all
   modelled agents (the base loss, `denoising_loss`). One AdamW step per inner iteration.

Log-probability convention: the schedule sums log N(a_{k-1}; μ_k, σ_k²) over the masked elements; here it is
divided by their count (T_f x 2 ego actions), the per-element mean, as DDPO's reference implementation does
(kvablack/ddpo-pytorch, `ddpo_pytorch/diffusers_patch/ddim_with_logprob.py`: `log_prob.mean` over all but the
batch axis). The clip range ε is then a bound on the mean per-element change of log-density: with a sum over
the 20 ego actions ε = 0.01 would bind at a change of 5e-4 per element, so that almost every update would be
clipped from its first gradient step. The last reverse step (k = 1) has σ_1 = 0 (ᾱ_0 = 1): it is deterministic,
its ratio is 1 whatever θ, and it enters only the regulariser ("summed over the stochastic steps").

Frozen parts and modes: only the denoiser trains (every other parameter has requires_grad False and is not in
the optimizer); the scene encoding the I updates share is computed once per step under no_grad (the rollout,
`GenDrive.generate`, encodes the contexts once more, under inference mode: one encoder pass per step, against
I x K denoiser passes with their backward); the model stays in eval mode (dropout off), so the first inner
iteration re-scores the transitions exactly as they were sampled: ρ_k = 1 (bit for bit on CPU; on CUDA up to
bf16 kernel differences; with `micro_batch` 0 the update's shapes are the sampling's). Memory: the K steps'
graphs of a chunk are kept until its backward pass; `micro_batch` bounds them.

Reproducibility: the contexts of step t come from a permutation seeded by (seed, epoch) and the rollout noise from
a generator seeded by (seed, rank, t) (`gendrive.train.base.step_generator`), so the random state of a step is
a function of the step saved in `state.json`: a run resumed from a checkpoint reproduces an uninterrupted one,
and what an interrupted run logged after its checkpoint is dropped on resume. Under `torchrun` every rank draws
its own contexts and normalises its own m rewards (m per GPU, as the paper); gradients are averaged over the ranks
before each update, and rank 0 logs its own scenes' figures.

Safety: non-finite rewards or rollout log-probabilities stop the run before any update of that step, with the
previous step's state written as the last good checkpoint; a non-finite loss stops it before the optimizer step.
With an evaluator (`Validator`, e.g. `gendrive.sim.checkpoint_eval.ClosedLoopValidator`) the checkpoint is
evaluated closed loop every `eval_every` steps (and at the start and the end), and the best one is copied to
`OUT/best/` (paper Table III: past some number of steps the policy exploits the reward).
"""

from __future__ import annotations

import itertools
import json
import math
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

import torch
from torch import Tensor

from gendrive.features.dataset import BlockBatchSampler, CachedSamples
from gendrive.models.config import ModelConfig, config_to_dict
from gendrive.models.encoder import SceneEncoding
from gendrive.models.generator import GenDrive, Generation, Targets, autocast_for, denoising_loss
from gendrive.train.base import (
    ProcessInfo,
    ScalarLog,
    _checkpoint_on_interrupt,
    progress_bar,
    setup_process,
    step_generator,
    to_device,
)
from gendrive.train.checkpoint import (
    check_cache_features,
    checkpoint_dir,
    latest_checkpoint,
    load_checkpoint,
    save_checkpoint,
)
from gendrive.train.ddpo_args import DDPOArgs
from gendrive.train.scene_metrics import scene_metrics

#: batch key of the cache index of each context (`CachedSamples.sample_info`), set by the loop for rewards
SAMPLE_INDEX = "sample_index"

#: A reward: (the C contexts' batch, with `SAMPLE_INDEX`; their C x S generated scenes) -> (C, S) rewards.
RewardFn = Callable[[dict[str, Tensor], Generation], Tensor]

#: A closed-loop evaluator: (checkpoint directory, output directory) -> metrics with a `score` (higher is better).
Validator = Callable[[Path, Path], dict[str, float | None]]

BEST_DIR = "best"
BEST_RECORD = "best.json"


@dataclass
class Rollout:
    """m generated scenes with every reverse transition (Alg. 1 line 3).

    Attributes:
        scenes: the C x S generated scenes (states, actions, ego plans).
        chain: (K + 1, C, S, N_a, T_f, 2) a_K, ..., a_0, normalised actions.
        log_probs: (K, C, S) log p(a_{k-1} | a_k; θ_old) of the ego's actions, k = K ... 1, per-element mean.
    """

    scenes: Generation
    chain: Tensor
    log_probs: Tensor


@dataclass
class ContextChunk:
    """Contexts processed in one backward pass, with what stays fixed over a step's inner iterations.

    Attributes:
        rows: which of the step's C contexts.
        encoding: their scene encoding (no gradient: the encoder is frozen).
        targets: their current states, logged futures x and masks.
    """

    rows: slice
    encoding: SceneEncoding
    targets: Targets


def ego_log_prob_mask(config: ModelConfig, device: torch.device) -> Tensor:
    """(N_a, T_f, 2) bool: the ego's (agent 0's) actions, the elements ρ_k of Eq. (6) is computed on."""
    mask = torch.zeros(config.features.num_predicted, config.features.future_steps, 2, dtype=torch.bool)
    mask[0] = True
    return mask.to(device)


def rollout(model: GenDrive, batch: dict[str, Tensor], num_samples: int, generator: torch.Generator) -> Rollout:
    """Alg. 1 line 3: S scenes per context from the current denoiser, every transition and its log-probability.

    Args:
        model: the generator, in eval mode.
        batch: C contexts.
        num_samples: S.
        generator: the source of a_K and of every step's noise.

    Returns:
        `Rollout` (chain and log-probabilities copied out of inference mode, ready for autograd).
    """
    mask = ego_log_prob_mask(model.config, batch["agents"].device)
    scenes = model.generate(batch, num_samples, generator=generator, return_chain=True, log_prob_mask=mask)
    return Rollout(scenes, scenes.chain.clone(), scenes.log_probs.clone() / mask.sum())


def normalize_rewards(rewards: Tensor, per_context: bool = False, eps: float = 1e-8) -> Tensor:
    """Alg. 1 line 5: r ← (r - mean(r)) / std(r), over all m scenes or over each context's S scenes.

    Args:
        rewards: (C, S) raw rewards.
        per_context: normalise each row (context) on its own.
        eps: added to the (population) standard deviation; equal rewards give advantages 0.

    Returns:
        (C, S) normalised rewards (the advantages).
    """
    dims = (1,) if per_context else (0, 1)
    mean = rewards.mean(dim=dims, keepdim=True)
    std = rewards.std(dim=dims, keepdim=True, correction=0)
    return (rewards - mean) / (std + eps)


def clipped_policy_loss(
    log_prob: Tensor, old_log_prob: Tensor, advantages: Tensor, clip_range: float
) -> tuple[Tensor, Tensor]:
    """Eq. (6), clipped policy loss: -min(r ρ_k, r clip(ρ_k, 1 - ε, 1 + ε)), ρ_k = p(x^e_{k-1} | x^e_k; θ) /
    p(x^e_{k-1} | x^e_k; θ_old).

    Args:
        log_prob: (...) log p of the ego's transition under θ (per-element mean, see the module docstring).
        old_log_prob: (...) the same under the sampling policy θ_old.
        advantages: (...) normalised rewards r.
        clip_range: ε.

    Returns:
        (loss, ratio), each (...).
    """
    ratio = torch.exp(log_prob - old_log_prob)
    unclipped = advantages * ratio
    clipped = advantages * ratio.clamp(1 - clip_range, 1 + clip_range)
    return -torch.minimum(unclipped, clipped), ratio


def finetune_loss(policy: Tensor, regularizer: Tensor, alpha: float) -> Tensor:
    """Eq. (5) and Alg. 1 line 7: J = 1/m Σ_i Σ_k [L_policy + α SL1(x̂_0 - x)].

    Args:
        policy: (K_s, C, S) Eq. (6) per stochastic step and scene.
        regularizer: (K,) Smooth-L1 between f(â_0) and the logged future at each step, averaged over scenes and
            observed agent steps (`denoising_loss`).
        alpha: α.

    Returns:
        The scalar J.
    """
    return policy.sum(dim=0).mean() + alpha * regularizer.sum()


def encode_contexts(model: GenDrive, batch: dict[str, Tensor], micro_batch: int) -> list[ContextChunk]:
    """The scene encodings and targets of a step's contexts, in chunks of `micro_batch` (0: one chunk)."""
    count = batch["agents"].shape[0]
    size = micro_batch or count
    chunks = []
    with torch.no_grad():
        for start in range(0, count, size):
            rows = slice(start, min(count, start + size))
            part = {key: value[rows] for key, value in batch.items()}
            with autocast_for(part["agents"].device):
                encoding = model.encoder(part)
            chunks.append(ContextChunk(rows, encoding, model.targets(part)))
    return chunks


def chunk_loss(
    model: GenDrive, chunk: ContextChunk, roll: Rollout, advantages: Tensor, args: DDPOArgs
) -> tuple[Tensor, dict[str, Tensor]]:
    """J of Eq. (5) on one chunk of contexts: every stored transition re-scored under the current θ.

    Returns:
        (J, pieces): pieces `policy` (K_s, c, S), `regularizer` (K,), `log_ratio` (K_s, c, S).
    """
    device = chunk.targets.future.device
    mask = ego_log_prob_mask(model.config, device)
    schedule, rows = model.schedule, chunk.rows
    current, future = chunk.targets.current_state, chunk.targets.future[:, None]
    S = roll.chain.shape[2]
    observed = chunk.targets.mask[:, None].expand(-1, S, -1, -1)
    with autocast_for(device):
        ctx = model.denoiser.prepare(chunk.encoding, current)
    policy, regularizer, log_ratio = [], [], []
    for j, k in enumerate(schedule.timesteps):
        sample, prev_sample = roll.chain[j, rows], roll.chain[j + 1, rows]
        with autocast_for(device):
            pred = model.denoiser(ctx, sample, k).float()  # â_0
        states = model.dynamics.rollout(current[:, None], model.scaler.unnormalize(pred))  # f(â_0)
        regularizer.append(denoising_loss(states, future, observed, model.config.ego_loss_weight))
        if schedule.posterior_variance[k] > 0:  # a stochastic step
            out = schedule.step(pred, k, sample, prev_sample=prev_sample, log_prob_mask=mask)
            log_prob, old = out.log_prob / mask.sum(), roll.log_probs[j, rows]
            loss, _ = clipped_policy_loss(log_prob, old, advantages[rows], args.clip_range)
            policy.append(loss)
            log_ratio.append(log_prob - old)
    pieces = {
        "policy": torch.stack(policy),
        "regularizer": torch.stack(regularizer),
        "log_ratio": torch.stack(log_ratio),
    }
    return finetune_loss(pieces["policy"], pieces["regularizer"], args.regularizer_weight), pieces


def policy_update(
    model: GenDrive,
    optimizer: torch.optim.Optimizer,
    chunks: list[ContextChunk],
    roll: Rollout,
    advantages: Tensor,
    args: DDPOArgs,
    process: ProcessInfo,
) -> dict[str, float]:
    """Alg. 1 lines 7-8: one gradient step on J (accumulated over the chunks), gradients averaged over ranks.

    Returns:
        The iteration's figures: `policy_loss`, `regularizer_loss` (Σ_k of each, mean over scenes), `approx_kl`
        (½ mean (log ρ)²), `clip_fraction` (share of |ρ - 1| > ε), `ratio_max_deviation` (max |ρ - 1|),
        `grad_norm` (before clipping).

    Raises:
        FloatingPointError: a non-finite loss (nothing is updated).
    """
    optimizer.zero_grad(set_to_none=True)
    total = advantages.shape[0]
    sums = {"policy_loss": 0.0, "regularizer_loss": 0.0}
    log_ratios = []
    for chunk in chunks:
        share = (chunk.rows.stop - chunk.rows.start) / total
        loss, pieces = chunk_loss(model, chunk, roll, advantages, args)
        if not torch.isfinite(loss):
            raise FloatingPointError(f"the fine-tuning loss is {loss.item()}")
        (loss * share).backward()
        sums["policy_loss"] += share * float(pieces["policy"].detach().sum(0).mean())
        sums["regularizer_loss"] += share * float(pieces["regularizer"].detach().sum())
        log_ratios.append(pieces["log_ratio"].detach())
    params = [p for p in model.parameters() if p.requires_grad]
    if process.world > 1:
        for p in params:
            if p.grad is not None:
                torch.distributed.all_reduce(p.grad)
                p.grad.div_(process.world)
    grad_norm = torch.nn.utils.clip_grad_norm_(params, args.grad_clip or float("inf"))
    optimizer.step()
    log_ratio = torch.cat(log_ratios, dim=1)
    deviation = (log_ratio.exp() - 1).abs()
    return {
        **sums,
        "approx_kl": float(0.5 * (log_ratio**2).mean()),
        "clip_fraction": float((deviation > args.clip_range).float().mean()),
        "ratio_max_deviation": float(deviation.max()),
        "grad_norm": float(grad_norm),
    }


def context_indices(sampler: BlockBatchSampler, step: int) -> list[int]:
    """The cache indices of the contexts of `step`: the step's batch of its epoch's permutation."""
    per_epoch = len(sampler)
    sampler.set_epoch(step // per_epoch)
    return next(itertools.islice(iter(sampler), step % per_epoch, None))


def summary_stats(name: str, values: Tensor) -> dict[str, float]:
    """`name/mean`, `/std`, `/min`, `/max` of a tensor (population std)."""
    v = values.detach().double()
    return {
        f"{name}/mean": float(v.mean()),
        f"{name}/std": float(v.std(correction=0)),
        f"{name}/min": float(v.min()),
        f"{name}/max": float(v.max()),
    }


def scene_rates(scenes: Generation, batch: dict[str, Tensor]) -> dict[str, float]:
    """Shares of generated scenes with a collision / off-road (any agent, the ego) and their ADE to the log."""
    rates = {}
    for name, (values, weights) in scene_metrics(scenes.states, batch).items():
        if name.endswith("_gt") or name.endswith("min_ade"):
            continue
        rates[f"scenes/{name}"] = float((values * weights).sum() / weights.sum().clamp(min=1))
    return rates


def keep_best(run: Path, checkpoint: Path, metrics: dict[str, float | None]) -> bool:
    """Copy `checkpoint` to `run/best/` (with `best.json`) when its score beats the best so far; True if it did."""
    score = metrics.get("score")
    record = run / BEST_DIR / BEST_RECORD
    previous = json.loads(record.read_text())["score"] if record.exists() else -math.inf
    if score is None or not score > previous:
        return False
    tmp = run / f"{BEST_DIR}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(checkpoint, tmp)
    (tmp / BEST_RECORD).write_text(json.dumps({"checkpoint": checkpoint.name, **metrics}, indent=2) + "\n")
    shutil.rmtree(run / BEST_DIR, ignore_errors=True)
    tmp.rename(run / BEST_DIR)
    return True


def train_ddpo(args: DDPOArgs, reward: RewardFn, validate: Validator | None = None) -> dict[str, float]:
    """Fine-tune (or resume fine-tuning) a base generator with DDPO; returns the last step's logged figures.

    Args:
        args: the run's settings (`args.base` a checkpoint directory).
        reward: scores the generated scenes, (batch, scenes) -> (C, S).
        validate: evaluates a checkpoint closed loop every `args.eval_every` steps (None: never).

    Raises:
        ValueError: the cache and the base model disagree on the sample sizes, or too few samples.
        FloatingPointError: non-finite rewards, log-probabilities or loss (see the module docstring).
    """
    # ---------------- distributed set-up, device, seeding ----------------
    process = setup_process(args.device)
    device, lead = process.device, process.lead
    torch.manual_seed(args.seed)
    out = Path(args.out)

    # ---------------- contexts ----------------
    contexts = CachedSamples(args.data, args.split)
    C, S = args.contexts_per_step, args.samples_per_context
    sampler = BlockBatchSampler(
        len(contexts), C, 1, True, args.seed, drop_last=True, rank=process.rank, world_size=process.world
    )
    if len(sampler) == 0:
        raise ValueError(f"{args.data} ({args.split}): {len(contexts)} samples make no step of {C} contexts per rank")

    # ---------------- model (only the denoiser trains) and optimizer ----------------
    model = GenDrive.from_pretrained(args.base, device=device).eval()
    check_cache_features(model.config.features, contexts.config, args.base, args.data)
    for name, parameter in model.named_parameters():
        parameter.requires_grad_(name.startswith("denoiser."))
    optimizer = torch.optim.AdamW(model.denoiser.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    config = {
        "ddpo": config_to_dict(args),
        "data": {"cache": str(Path(args.data).resolve()), "world_size": process.world},
    }
    step = 0
    resume_from = latest_checkpoint(out)
    if resume_from is not None:
        step = load_checkpoint(resume_from, model, optimizer)["step"]
    scalars = ScalarLog(out, lead, resume_step=step if resume_from is not None else None)
    if lead:
        (out / "config.json").write_text(json.dumps({"model": model.config.to_dict(), **config}, indent=2) + "\n")
        if resume_from is not None:
            print(f"resuming from {resume_from} (step {step} of {args.steps})")

    def checkpoint() -> Path:
        path = checkpoint_dir(out, step)
        if lead:
            save_checkpoint(out, step, model, optimizer, config, {}, args.keep_checkpoints)
        return path

    def stop(reason: str, save: bool) -> NoReturn:
        """Stop the run; `save` writes the current state first (the last good one when no update of this step ran)."""
        last = checkpoint() if save else latest_checkpoint(out)
        kept = f"the last good checkpoint is {last}" if last else f"no checkpoint yet: the base model {args.base}"
        raise FloatingPointError(f"DDPO step {step + 1}: {reason}; stopped, {kept}")

    def evaluate_checkpoint() -> None:
        """Closed-loop evaluation of the current state (once per checkpoint), keeping the best in best/."""
        if validate is None or not args.eval_every:
            return
        if lead:
            path = checkpoint_dir(out, step) if checkpoint_dir(out, step).exists() else checkpoint()
            record = out / "eval" / f"{path.name}.json"
            record.parent.mkdir(parents=True, exist_ok=True)
            if not record.exists():  # not evaluated before an interruption
                metrics = validate(path, out / "eval" / path.name)
                record.write_text(json.dumps(metrics, indent=2) + "\n")
                scalars(step, {f"eval/{key}": value for key, value in metrics.items() if value is not None})
                if keep_best(out, path, metrics):
                    print(f"step {step}: closed-loop score {metrics['score']:.4f}, the best so far -> {out / BEST_DIR}")
        if process.world > 1:
            torch.distributed.barrier()

    # ---------------- fine-tuning loop (Algorithm 1) ----------------
    progress = progress_bar("train ddpo", lead and args.progress)
    updating = {"now": False}  # an interrupt in the middle of a step's updates leaves no consistent state
    logged: dict[str, float] = {}
    with progress, _checkpoint_on_interrupt(lambda: None if updating["now"] else checkpoint(), process.world):
        task = progress.add_task("ddpo", total=args.steps, completed=step, status="")
        if step % max(args.eval_every, 1) == 0:
            evaluate_checkpoint()
        while step < args.steps:
            start = time.perf_counter()
            # ALGO LOGIC, line 3: m scenes from the current denoiser, every reverse transition kept
            indices = context_indices(sampler, step)
            batch = to_device(contexts[indices], device)
            batch[SAMPLE_INDEX] = torch.tensor(indices, device=device)
            roll = rollout(model, batch, S, step_generator(args.seed, process.rank, step))
            sampled = time.perf_counter()
            # line 4: the reward of each scene
            rewards = reward(batch, roll.scenes).to(device=device, dtype=torch.float32)
            if rewards.shape != (C, S):
                raise ValueError(f"the reward returned shape {tuple(rewards.shape)}, expected ({C}, {S})")
            scored = time.perf_counter()
            bad = int((~torch.isfinite(rewards)).sum())
            if bad:
                stop(f"{bad} of {C * S} rewards ({args.reward}) are NaN or infinite", save=True)
            if not torch.isfinite(roll.log_probs).all():
                stop("the rollout's log-probabilities are not finite", save=True)
            # line 5: normalised rewards
            advantages = normalize_rewards(rewards, per_context=args.normalize == "context")
            # lines 6-9: I updates of Eq. (5) on the same scenes
            chunks = encode_contexts(model, batch, args.micro_batch)
            updating["now"] = True
            iterations = []
            for _ in range(args.inner_iterations):
                try:
                    iterations.append(policy_update(model, optimizer, chunks, roll, advantages, args, process))
                except FloatingPointError as exc:
                    stop(f"{exc} at inner iteration {len(iterations) + 1}", save=False)
            updating["now"] = False
            step += 1

            # LOGGING, CHECKPOINTS, EVALUATION
            if step % args.log_every == 0 or step == args.steps:
                elapsed = time.perf_counter() - start
                means = {name: sum(it[name] for it in iterations) / len(iterations) for name in iterations[0]}
                logged = {
                    **summary_stats("reward", rewards),
                    **summary_stats("advantage", advantages),
                    **{f"ddpo/{name}": value for name, value in means.items()},
                    "ddpo/first_clip_fraction": iterations[0]["clip_fraction"],
                    "ddpo/first_ratio_max_deviation": iterations[0]["ratio_max_deviation"],
                    **scene_rates(roll.scenes, batch),
                    "charts/step_s": elapsed,
                    "charts/rollout_s": sampled - start,
                    "charts/reward_s": scored - sampled,
                    "charts/scenes_per_s": C * S * process.world / elapsed,
                }
                scalars(step, logged)
                progress.update(task, status=f"reward {logged['reward/mean']:.3f}")
            progress.update(task, completed=step)
            evaluating = bool(args.eval_every) and validate is not None and step % args.eval_every == 0
            if (args.ckpt_every and step % args.ckpt_every == 0) or evaluating:
                checkpoint()
            if evaluating:
                evaluate_checkpoint()

    # ---------------- final checkpoint and evaluation ----------------
    if not checkpoint_dir(out, step).exists():
        checkpoint()
    evaluate_checkpoint()
    scalars.close()
    if process.world > 1:
        torch.distributed.barrier()
    return logged

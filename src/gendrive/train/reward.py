"""Training the scene evaluator, the reward model R, on pairwise preferences (§III-D, Eq. (4)), CleanRL-style.

Data (`PairDataset`): C contexts (the samples the scenes were generated from, keys of `gendrive.features.spec`),
the S generated scenes of each, (C, S, N_a, T_f, D_f) states in the ego frame, and P labelled pairs: context,
samples a and b, the judge, its verdict (`Preference`) and, when known, the PDM score of both sides. It is read
from a preference store (`PairDataset.from_store`) or from an .npz (`PairDataset.save` / `PairDataset.load`).

Loss (`reward_loss`): Eq. (4), the Bradley-Terry loss -log σ(R(𝒮_a) - R(𝒮_r)) (`bradley_terry_loss`), plus
`reconstruction_weight` times the Smooth-L1 between the reconstructed and the generated ego plan of both scenes
(the evaluator's auxiliary task, §III-B; the Smooth-L1 of Eq. (3), `denoising_loss`).

Ties are kept, with target 1/2: the pair adds the cross-entropy of σ(R(𝒮_A) - R(𝒮_B)) against 1/2, which is
smallest when both scores are equal. A judge that answers "A and B are equally good" (the paper's prompt has the
answer, the rule judge a margin) says that the reward should not separate the two; dropping the pair would leave
R free to rank equally good plans apart, differences that selection among 16 plans and DDPO's normalised rewards
would then act on as if they meant something. Accuracies count decided pairs only.

Held out (`PairDataset.held_out`): every pair of a seeded `val_fraction` of the contexts, so no held-out pair
shares its context with a training pair. Reports (`evaluate`, `OUT/val.json`): per judge (the filter-decided pairs
under `filter`), the share of held-out decided pairs whose preferred side the evaluator scores higher
(`pair_agreement`), and, where the pairs carry PDM scores, the same share for ranking both sides by PDM score.

Like `gendrive.train.base`: one process or several under torchrun (DDP), bf16 autocast on CUDA, safetensors
checkpoints with the resolved evaluator config and the generator's model config (`gendrive.models.evaluator`),
automatic resume (the pair order and the dropout of a step depend only on the seed, the rank and the step, so a
resumed run reproduces an uninterrupted one), TensorBoard logs and metrics.jsonl.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor
from torch.nn.parallel import DistributedDataParallel

from gendrive.data.errors import ReadError
from gendrive.features.dataset import BlockBatchSampler
from gendrive.features.spec import FeatureConfig
from gendrive.models.config import EvaluatorConfig, apply_overrides, config_differences, config_to_dict
from gendrive.models.evaluator import CONFIG_KEY, GENERATOR_KEY, SceneEvaluator, SceneScores, generator_config
from gendrive.models.generator import CONFIG_FILE, autocast_for, denoising_loss
from gendrive.train.base import (
    ScalarLog,
    SkipSampler,
    _checkpoint_on_interrupt,
    learning_rate,
    progress_bar,
    setup_process,
    step_generator,
)
from gendrive.train.checkpoint import checkpoint_dir, latest_checkpoint, load_checkpoint, save_checkpoint
from gendrive.train.reward_args import RewardArgs
from gendrive.train.scene_metrics import MetricSums


class NotEnoughPairsError(ValueError):
    """The pairs hold nothing to train on: no label of the judge, or fewer training pairs than one batch."""


class Preference(IntEnum):
    """A verdict on a pair (A, B), with the preference store's codes."""

    TIE = -1
    A = 0
    B = 1


#: the judge name of the pairs the collision / off-road filters decided (the store's labeller `filter`)
FILTER_JUDGE = "filter"
#: the judge whose labels in a store record both sides' PDM scores (`gendrive.prefs.judges.PDMJudge.name`)
PDM_JUDGE = "pdm"


def preference_target(preferred: Tensor) -> Tensor:
    """(P,) `Preference` codes -> (P,) float32 probability that A is preferred: 1 (A), 0 (B), 1/2 (tie)."""
    return torch.where(preferred == Preference.TIE, 0.5, (preferred == Preference.A).float()).float()


def bradley_terry_loss(score_a: Tensor, score_b: Tensor, target: Tensor) -> Tensor:
    """Eq. (4), Bradley-Terry loss: -log σ(R(𝒮_a) - R(𝒮_r)), the mean over pairs.

    With A the accepted scene (target 1) each term is Eq. (4)'s; target 0 swaps the roles; target 1/2 (a tie) gives
    -(log σ(d) + log σ(-d)) / 2 with d = R(𝒮_A) - R(𝒮_B), smallest at d = 0 (see the module docstring).

    Args:
        score_a: (P,) R of each pair's scene A.
        score_b: (P,) R of scene B.
        target: (P,) probability that A is preferred (`preference_target`).

    Returns:
        Scalar.
    """
    return F.binary_cross_entropy_with_logits(score_a - score_b, target)


def reconstruction_loss(plan: Tensor, scenes: Tensor) -> Tensor:
    """The evaluator's auxiliary loss: Smooth-L1 (`denoising_loss`) between the reconstructed ego plans and the
    ego's generated states.

    Args:
        plan: (P, S, T_f, D_f) reconstructed ego plans.
        scenes: (P, S, N_a, T_f, D_f) the scored scenes (the ego is agent 0).

    Returns:
        Scalar.
    """
    ego = scenes[:, :, :1]  # (P, S, 1, T_f, D_f)
    mask = torch.ones(ego.shape[:-1], dtype=torch.bool, device=ego.device)
    return denoising_loss(plan.unsqueeze(2), ego, mask)


@dataclass
class PairBatch:
    """P pairs, ready for the evaluator.

    Attributes:
        context: the context sample of each pair (keys of `gendrive.features.spec`, leading axis P).
        scenes: (P, 2, N_a, T_f, D_f) scene A then scene B, generated states in the ego frame.
        preferred: (P,) int8 `Preference`.
        pdm_scores: (P, 2) PDM score of A and B (NaN where unknown), or None.
    """

    context: dict[str, Tensor]
    scenes: Tensor
    preferred: Tensor
    pdm_scores: Tensor | None = None

    def to(self, device: torch.device) -> PairBatch:
        pdm = None if self.pdm_scores is None else self.pdm_scores.to(device)
        context = {k: v.to(device, non_blocking=True) for k, v in self.context.items()}
        return PairBatch(context, self.scenes.to(device), self.preferred.to(device), pdm)


@dataclass
class PairDataset:
    """Labelled pairs of generated scenes, in memory (see the module docstring).

    Attributes:
        features: the feature config of the contexts and scenes.
        context_keys: (C,) str, an id per context (`<scenario id>@<step>` in a store), the unit of the held-out split.
        contexts: `gendrive.features.spec` key -> (C, ...) the context samples.
        scenes: (C, S, N_a, T_f, D_f) float32 generated states of each context's S scenes, ego frame.
        context: (P,) int64 the context of each pair.
        sample_a: (P,) int64 which of its S scenes is side A.
        sample_b: (P,) int64 side B.
        judge: (P,) str who labelled the pair (`FILTER_JUDGE` for the filter-decided ones); a pair labelled by
            several judges or people is one row per label.
        preferred: (P,) int8 `Preference`.
        pdm_score_a: (P,) float32 PDM score of side A (NaN where unknown), or None.
        pdm_score_b: (P,) float32 the same for side B.
    """

    features: FeatureConfig
    context_keys: np.ndarray
    contexts: dict[str, np.ndarray]
    scenes: np.ndarray
    context: np.ndarray
    sample_a: np.ndarray
    sample_b: np.ndarray
    judge: np.ndarray
    preferred: np.ndarray
    pdm_score_a: np.ndarray | None = None
    pdm_score_b: np.ndarray | None = None

    def __post_init__(self) -> None:
        f, C = self.features, len(self.context_keys)
        for key, shape in f.shapes().items():
            if key not in self.contexts:
                raise ValueError(f"pair data: the contexts lack {key!r} (every gendrive.features.spec key is needed)")
            if self.contexts[key].shape != (C, *shape):
                raise ValueError(f"pair data: contexts[{key!r}] is {self.contexts[key].shape}, expected {(C, *shape)}")
        expected = (C, f.num_predicted, f.future_steps, f.future_dim)
        if self.scenes.ndim != 5 or (self.scenes.shape[0], *self.scenes.shape[2:]) != expected:
            raise ValueError(f"pair data: scenes are {self.scenes.shape}, expected (C, S, N_a, T_f, D_f) = {expected}")
        P, S = len(self.context), self.scenes.shape[1]
        columns = [self.sample_a, self.sample_b, self.judge, self.preferred]
        columns += [c for c in (self.pdm_score_a, self.pdm_score_b) if c is not None]
        if any(c.shape != (P,) for c in columns):
            raise ValueError(f"pair data: every pair column must be ({P},)")
        if (self.pdm_score_a is None) != (self.pdm_score_b is None):
            raise ValueError("pair data: PDM scores are given for both sides or for neither")
        if P and (self.context.min() < 0 or self.context.max() >= C):
            raise ValueError(f"pair data: a pair's context is outside 0 ... {C - 1}")
        for side in (self.sample_a, self.sample_b):
            if P and (side.min() < 0 or side.max() >= S):
                raise ValueError(f"pair data: a pair's sample is outside 0 ... {S - 1}")
        if not np.isin(self.preferred, [int(p) for p in Preference]).all():
            raise ValueError("pair data: preferred must be 0 (A), 1 (B) or -1 (tie)")

    def __len__(self) -> int:
        return len(self.context)

    @property
    def judges(self) -> list[str]:
        return sorted(set(self.judge.tolist()))

    def training_rows(self, judge: str, include_filtered: bool = True) -> np.ndarray:
        """(P,) bool: the pairs labelled by `judge` (and by the filters when `include_filtered`)."""
        return (self.judge == judge) | (include_filtered & (self.judge == FILTER_JUDGE))

    def held_out(self, fraction: float, seed: int) -> np.ndarray:
        """(P,) bool: the pairs of a seeded random `fraction` of the contexts (at least one context when fraction
        > 0 and there are two or more, never all of them)."""
        C = len(self.context_keys)
        count = 0 if fraction <= 0 or C < 2 else min(max(round(fraction * C), 1), C - 1)
        order = np.argsort(self.context_keys, kind="stable")  # independent of the contexts' storage order
        chosen = order[np.random.default_rng(seed).permutation(C)[:count]]
        return np.isin(self.context, chosen)

    def batch(self, rows: np.ndarray) -> PairBatch:
        """The pairs `rows` (int indices) as tensors."""
        ctx = self.context[rows]
        scenes = np.stack([self.scenes[ctx, self.sample_a[rows]], self.scenes[ctx, self.sample_b[rows]]], axis=1)
        pdm = None
        if self.pdm_score_a is not None and self.pdm_score_b is not None:
            pdm = torch.from_numpy(np.stack([self.pdm_score_a[rows], self.pdm_score_b[rows]], 1).astype(np.float32))
        return PairBatch(
            context={k: torch.from_numpy(np.ascontiguousarray(v[ctx])) for k, v in self.contexts.items()},
            scenes=torch.from_numpy(scenes.astype(np.float32)),
            preferred=torch.from_numpy(self.preferred[rows].astype(np.int8)),
            pdm_scores=pdm,
        )

    def save(self, path: str | Path) -> None:
        """Write the pairs as one compressed .npz (no pickle: strings are unicode arrays, the config JSON)."""
        arrays = {f"context.{k}": v for k, v in self.contexts.items()}
        if self.pdm_score_a is not None and self.pdm_score_b is not None:
            arrays.update(pdm_score_a=self.pdm_score_a, pdm_score_b=self.pdm_score_b)
        np.savez_compressed(
            path,
            features=np.array(json.dumps(dataclasses.asdict(self.features))),
            context_keys=self.context_keys.astype(str),
            scenes=self.scenes,
            context=self.context,
            sample_a=self.sample_a,
            sample_b=self.sample_b,
            judge=self.judge.astype(str),
            preferred=self.preferred,
            **arrays,
        )

    @classmethod
    def load(cls, path: str | Path) -> PairDataset:
        """Read a file written by `save`.

        Raises:
            ReadError: not such a file, or inconsistent arrays.
        """
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {key: data[key] for key in data.files}
            return cls(
                features=FeatureConfig.from_dict(json.loads(str(arrays["features"]))),
                context_keys=arrays["context_keys"],
                contexts={k.split(".", 1)[1]: v for k, v in arrays.items() if k.startswith("context.")},
                scenes=arrays["scenes"],
                context=arrays["context"].astype(np.int64),
                sample_a=arrays["sample_a"].astype(np.int64),
                sample_b=arrays["sample_b"].astype(np.int64),
                judge=arrays["judge"],
                preferred=arrays["preferred"].astype(np.int8),
                pdm_score_a=arrays.get("pdm_score_a"),
                pdm_score_b=arrays.get("pdm_score_b"),
            )
        except (OSError, KeyError, ValueError, TypeError) as exc:
            raise ReadError(path, f"not a pair file written by PairDataset.save: {exc}") from exc

    @classmethod
    def from_store(cls, root: str | Path, judges: list[str] | None = None) -> PairDataset:
        """The labelled pairs of a preference store (`PreferenceStore.training_pairs`), ties included: one row
        per judge label (every judge's, or those of `judges`) and one per filter-decided pair (`FILTER_JUDGE`).
        Where the `pdm` judge has labelled a pair, every row of that pair carries the PDM scores of both sides it
        recorded (NaN elsewhere; no PDM columns when it labelled none), for the held-out report's PDM ranking.

        Raises:
            StoreError (a ValueError): no store at `root`.
            NotEnoughPairsError (a ValueError): it holds no labelled pair.
        """
        from gendrive.train.preference_store import PreferenceStore

        with PreferenceStore.open(root) as store:
            names = judges if judges is not None else sorted({row["judge"] for row in store.labels()})
            parts = [(FILTER_JUDGE, store.training_pairs(FILTER_JUDGE, include_filtered=True, include_ties=True))]
            parts += [(j, store.training_pairs(j, include_filtered=False, include_ties=True)) for j in names]
            features = store.feature_config
            pdm = store.side_scores(PDM_JUDGE)
        keys = sorted({str(k) for _, part in parts for k in part.scene_keys})
        if not keys:
            raise NotEnoughPairsError(f"{root}: the preference store holds no labelled pairs yet")
        index = {k: i for i, k in enumerate(keys)}
        contexts: dict[str, np.ndarray] = {}
        scenes = np.zeros((0,), np.float32)
        rows_of = []  # per part: the merged context row of each of its scenes
        for _, part in parts:
            rows = np.array([index[str(k)] for k in part.scene_keys], dtype=np.int64)
            rows_of.append(rows)
            if not len(rows):
                continue
            for key, value in part.contexts.items():
                contexts.setdefault(key, np.zeros((len(keys), *value.shape[1:]), value.dtype))[rows] = value
            if not scenes.size:
                scenes = np.zeros((len(keys), *part.scenes.shape[1:]), np.float32)
            scenes[rows] = part.scenes
        pair_ids = np.concatenate([p.pair_id for _, p in parts])
        pdm_scores = np.array([pdm.get(int(i), (np.nan, np.nan)) for i in pair_ids], np.float32).reshape(-1, 2)
        return cls(
            features=features,
            context_keys=np.array(keys, dtype=str),
            contexts=contexts,
            scenes=scenes,
            context=np.concatenate([rows[p.scene_index] for rows, (_, p) in zip(rows_of, parts, strict=True)]),
            sample_a=np.concatenate([p.sample_a for _, p in parts]).astype(np.int64),
            sample_b=np.concatenate([p.sample_b for _, p in parts]).astype(np.int64),
            judge=np.concatenate([np.full(len(p), j) for j, p in parts]).astype(str),
            preferred=np.concatenate([p.preferred for _, p in parts]).astype(np.int8),
            pdm_score_a=pdm_scores[:, 0] if pdm else None,
            pdm_score_b=pdm_scores[:, 1] if pdm else None,
        )


def load_pairs(path: str | Path) -> PairDataset:
    """A preference store folder (`PairDataset.from_store`) or an .npz pair file (`PairDataset.load`)."""
    return PairDataset.from_store(path) if Path(path).is_dir() else PairDataset.load(path)


def reward_loss(
    scores: SceneScores, batch: PairBatch, reconstruction_weight: float
) -> tuple[Tensor, dict[str, Tensor]]:
    """Eq. (4) plus the weighted reconstruction loss of both scenes; returns (loss, its parts)."""
    bt = bradley_terry_loss(scores.score[:, 0], scores.score[:, 1], preference_target(batch.preferred))
    recon = reconstruction_loss(scores.ego_plan, batch.scenes)
    return bt + reconstruction_weight * recon, {"bradley_terry": bt.detach(), "reconstruction": recon.detach()}


def pair_agreement(difference: Tensor, preferred: Tensor) -> Tensor:
    """(P,) 1 where a score difference R(A) - R(B) ranks the preferred side of a decided pair higher, 0 where it
    ranks it lower, 1/2 where the two scores are equal (a coin flip)."""
    sign = torch.sign(difference.float())
    wanted = torch.where(preferred == Preference.A, 1.0, -1.0).to(sign)
    return 0.5 * (1.0 + sign * wanted)


@torch.no_grad()
def evaluate(
    model: SceneEvaluator,
    pairs: PairDataset,
    rows: np.ndarray,
    device: torch.device,
    batch_size: int,
    reconstruction_weight: float,
) -> dict[str, float]:
    """Held-out metrics of the pairs `rows`, averaged over DDP ranks: per judge J `accuracy/J` (the evaluator) and
    `pdm_accuracy/J` (ranking by PDM score, pairs with both scores only), over decided pairs; the losses over all
    of them."""
    was_training = model.training
    model.eval()
    sums = MetricSums()
    judges = sorted(set(pairs.judge[rows].tolist()))
    for name in [f"{kind}/{j}" for j in judges for kind in ("accuracy", "pdm_accuracy")]:
        sums.add(name, torch.zeros(0))  # every rank reduces the same names, whatever its share holds
    for name in ("loss/bradley_terry", "loss/reconstruction"):
        sums.add(name, torch.zeros(0))
    for index in BlockBatchSampler(len(rows), batch_size, 1, False, drop_last=False):
        picked = rows[index]
        batch = pairs.batch(picked).to(device)
        with autocast_for(device):
            scores = model(batch.context, batch.scenes)
        _, parts = reward_loss(scores, batch, reconstruction_weight)
        for name, value in parts.items():
            sums.add(f"loss/{name}", value.cpu(), torch.tensor(float(len(picked))))
        decided = (batch.preferred != Preference.TIE).cpu()
        agree = pair_agreement(scores.score[:, 0] - scores.score[:, 1], batch.preferred).cpu()
        pdm = batch.pdm_scores.cpu() if batch.pdm_scores is not None else None
        for j in judges:
            mine = decided & torch.from_numpy(pairs.judge[picked] == j)
            sums.add(f"accuracy/{j}", agree[mine])
            if pdm is not None:
                known = mine & torch.isfinite(pdm).all(-1)
                sums.add(f"pdm_accuracy/{j}", pair_agreement(pdm[:, 0] - pdm[:, 1], batch.preferred.cpu())[known])
    sums.all_reduce()
    model.train(was_training)
    return sums.means()


def pair_report(pairs: PairDataset, rows: np.ndarray, metrics: dict[str, float]) -> dict[str, dict[str, Any]]:
    """Per judge: the evaluator's and the PDM ranking's held-out accuracy with their pair counts (val.json)."""
    report = {}
    decided = pairs.preferred[rows] != Preference.TIE
    for j in sorted(set(pairs.judge[rows].tolist())):
        mine = decided & (pairs.judge[rows] == j)
        with_pdm = 0
        if pairs.pdm_score_a is not None and pairs.pdm_score_b is not None:
            known = np.isfinite(pairs.pdm_score_a[rows]) & np.isfinite(pairs.pdm_score_b[rows])
            with_pdm = int((mine & known).sum())
        report[j] = {
            "evaluator": metrics.get(f"accuracy/{j}"),
            "pdm": metrics.get(f"pdm_accuracy/{j}"),
            "pairs": int(mine.sum()),
            "pdm_pairs": with_pdm,
            "ties": int(((pairs.judge[rows] == j) & ~decided).sum()),
        }
    return report


def train(args: RewardArgs) -> dict[str, Any]:
    """Train (or resume) a scene evaluator; returns the held-out report (also in OUT/val.json)."""
    # ---------------- distributed set-up, device, seeding ----------------
    process = setup_process(args.device)
    world, rank, device, lead = process.world, process.rank, process.device, process.lead
    torch.manual_seed(args.seed)
    out = Path(args.out)

    # ---------------- data: the held-out contexts' pairs, the training judge's other pairs ----------------
    generator = generator_config(args.generator)
    pairs = load_pairs(args.pairs)
    if pairs.features != generator.features:
        raise ValueError(
            f"{args.pairs} holds scenes of another feature config than the generator {args.generator} "
            f"(generator != pairs): {'; '.join(config_differences(generator.features, pairs.features))}"
        )
    held = pairs.held_out(args.val_fraction, args.seed)
    train_rows = np.flatnonzero(~held & pairs.training_rows(args.judge, args.include_filtered))
    val_rows = np.flatnonzero(held)
    if args.judge not in pairs.judges:
        raise NotEnoughPairsError(
            f"{args.pairs}: no pairs labelled by judge {args.judge!r} (judges: {', '.join(pairs.judges)})"
        )
    sampler = BlockBatchSampler(len(train_rows), args.batch_size, 1, True, args.seed, True, rank, world)
    if len(sampler) == 0:
        raise NotEnoughPairsError(
            f"{args.pairs}: {len(train_rows)} training pairs make no batch of {args.batch_size} per rank"
        )
    steps_per_epoch = len(sampler)
    total_steps = args.max_steps or max(1, math.ceil(args.epochs * steps_per_epoch))

    # ---------------- model and optimizer ----------------
    config = dataclasses.replace(EvaluatorConfig.preset(args.config), features=generator.features)
    config = apply_overrides(config, args.overrides)
    if config.features != generator.features:
        raise ValueError("--set cannot change the evaluator's feature config: it is the generator's")
    model = SceneEvaluator(config).to(device)
    optimizer = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    extra = {
        "train": config_to_dict(args),
        GENERATOR_KEY: {"source": str(args.generator), "model": generator.to_dict()},
        "pairs": {
            "source": str(Path(args.pairs).resolve()),
            "judge": args.judge,
            "train_pairs": len(train_rows),
            "held_out_pairs": len(val_rows),
            "held_out_contexts": len(set(pairs.context[held].tolist())),
            "contexts": len(pairs.context_keys),
            "world_size": world,
        },
    }
    step = 0
    resume_from = latest_checkpoint(out)
    if resume_from is not None:
        step = load_checkpoint(resume_from, model, optimizer)["step"]
    device_ids = [process.local_rank] if device.type == "cuda" else None
    ddp = DistributedDataParallel(model, device_ids=device_ids) if world > 1 else model
    scalars = ScalarLog(out, lead, step if resume_from is not None else None)
    if lead:
        (out / CONFIG_FILE).write_text(json.dumps({CONFIG_KEY: config.to_dict(), **extra}, indent=2) + "\n")
        if resume_from is not None:
            print(f"resuming from {resume_from} (step {step} of {total_steps})")
        if len(val_rows) == 0:
            print(f"warning: {args.pairs} has too few contexts to hold any out; no held-out accuracy")

    def checkpoint() -> None:
        if lead:
            state = {"epoch": step // steps_per_epoch}
            save_checkpoint(out, step, model, optimizer, extra, state, args.keep_checkpoints)

    def validate() -> dict[str, float]:
        if len(val_rows) == 0:
            return {}
        metrics = evaluate(model, pairs, val_rows, device, args.batch_size, args.reconstruction_weight)
        scalars(step, {f"val/{name}": value for name, value in metrics.items()})
        return metrics

    # ---------------- training loop ----------------
    progress = progress_bar("train reward", lead and args.progress)
    model.train()
    window: dict[str, float] = {}
    window_start, window_steps = time.perf_counter(), 0
    with progress, _checkpoint_on_interrupt(checkpoint, world):
        task = progress.add_task("train", total=total_steps, completed=step, status="")
        while step < total_steps:
            epoch = step // steps_per_epoch
            sampler.set_epoch(epoch)
            for index in SkipSampler(sampler, step - epoch * steps_per_epoch):
                # ALGO LOGIC: Eq. (4) on the pairs' two scenes, scored in one batch, plus the reconstruction loss
                batch = pairs.batch(train_rows[index]).to(device)
                torch.manual_seed(step_generator(args.seed, rank, step).initial_seed())  # dropout of this step
                for group in optimizer.param_groups:
                    group["lr"] = learning_rate(args, step)
                with autocast_for(device):
                    scores = ddp(batch.context, batch.scenes)
                loss, parts = reward_loss(scores, batch, args.reconstruction_weight)
                if not torch.isfinite(loss):
                    raise FloatingPointError(f"step {step}: the loss is {loss.item()} (diverged); lower --lr")
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), args.grad_clip or float("inf"))
                optimizer.step()
                step += 1
                decided = batch.preferred != Preference.TIE
                agree = pair_agreement(scores.score[:, 0].detach() - scores.score[:, 1].detach(), batch.preferred)[
                    decided
                ]
                current = {**{f"losses/{k}": float(v) for k, v in parts.items()}, "losses/total": loss.item()}
                current["charts/train_accuracy"] = float(agree.mean()) if len(agree) else math.nan
                window = {k: window.get(k, 0.0) + v for k, v in current.items()}
                window_steps += 1

                # LOGGING, VALIDATION, CHECKPOINTS
                if step % args.log_every == 0 or step == total_steps:
                    elapsed = time.perf_counter() - window_start
                    scalars(
                        step,
                        {
                            **{k: v / window_steps for k, v in window.items()},
                            "charts/grad_norm": float(grad_norm),
                            "charts/lr": learning_rate(args, step - 1),
                            "charts/pairs_per_s": window_steps * args.batch_size * world / elapsed,
                            "charts/epoch": step / steps_per_epoch,
                        },
                    )
                    progress.update(task, status=f"loss {window['losses/total'] / window_steps:.3f}")
                    window, window_start, window_steps = {}, time.perf_counter(), 0
                progress.update(task, completed=step)
                if args.val_every and step % args.val_every == 0 and step < total_steps:
                    validate()
                if args.ckpt_every and step % args.ckpt_every == 0:
                    checkpoint()
                if step >= total_steps:
                    break

    # ---------------- final checkpoint and held-out report ----------------
    if not checkpoint_dir(out, step).exists():
        checkpoint()
    metrics = validate()
    report = {
        "step": step,
        "judge": args.judge,
        "pairs": extra["pairs"],
        "accuracy": pair_report(pairs, val_rows, metrics),
        "loss": {k.split("/", 1)[1]: v for k, v in metrics.items() if k.startswith("loss/")},
    }
    if lead:
        (out / "val.json").write_text(json.dumps(report, indent=2) + "\n")
    scalars.close()
    if world > 1:
        torch.distributed.barrier()
    return report

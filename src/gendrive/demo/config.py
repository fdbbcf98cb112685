"""`DemoConfig`: every size of `gendrive demo`, chosen so that the whole demo fits 30 minutes on 2 CPU cores.

The defaults were measured and tuned on the project's 2-core machine (shared with other jobs); the measured stage
timings of each run are written to `OUT/timings.json` and into the report.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

from gendrive.models.hub import DEFAULT_PRETRAINED, PREFIX

#: the held-out evaluation towns are synthesised from seed + this offset (their SUMO runs draw other towns)
EVAL_SEED_OFFSET = 10_000
#: `DemoConfig.ddpo_reward` naming the scene evaluator the demo trains
LEARNED_REWARD = "learned"
#: values of `DemoConfig.pref_model`: the published checkpoint `DemoConfig.pretrained`, or the model the demo trains
PREF_MODELS = ("published", "trained")


@dataclass(frozen=True)
class DemoConfig:
    """Settings of `gendrive demo` (saved as `OUT/config.json` and shown in the report).

    Attributes:
        out: output folder; a rerun there reuses the finished stages.
        workers: processes for SUMO synthesis, caching and closed-loop evaluation.
        seed: seed of the training towns, the model, the training noise and the planners' sampling noise.
        train_scenarios: SUMO scenarios to train on (2 s history + 15 s future each).
        eval_scenarios: held-out SUMO scenarios, from other towns, for the closed-loop evaluation.
        scenarios_per_town: scenarios cut from one simulated SUMO town.
        cache_stride: seconds between the sample times of a training scenario.
        val_fraction: share of training scenarios (by id hash) in the validation split.
        train_steps: optimizer steps of the small model (batch `batch_size`).
        lr: initial learning rate, multiplied by `lr_decay` every `lr_decay_every` steps (the paper's form: 2e-4
            decayed x0.95 every 1000 steps, for 20 epochs over 450k segments). For a few thousand CPU steps 6e-4
            reached a lower validation loss (1.56 against 1.86 after 1500 steps on the same 300 scenarios); 1e-3
            decayed x0.5 every 700 steps over 2800 steps fitted better still (validation loss 1.13 against 1.31)
            without a reliable closed-loop gain (README, "What limits the demo's model").
        lr_decay, lr_decay_every: the step decay of the learning rate.
        ego_loss_weight: weight of the ego's steps in the Eq. (3) loss (1: the paper's loss; see
            `gendrive.models.ModelConfig.ego_loss_weight`).
        perturb: share of moving egos placed beside their logged pose in training (`gendrive train base
            --perturb`; 0, the default, is the paper's training).
        ema: decay of the weights' moving average the demo plans with (`gendrive train base --ema`; 0: none, the
            paper's). 0.999, the default and a deviation from the paper, lifted the demo's model on sumo-300 from
            0.185 to 0.256 single (+0.070 [+0.03, +0.11], p < 0.001) at the same 2000 steps; `perturb` 0.5 alone
            gave 0.232 and on top of the average 0.260, +0.004 (p = 0.81) (`benchmarks/demo_base_model.py`, README).
        batch_size: training samples per step.
        val_every: validate every this many steps (and at the end).
        val_batches: validation batches per validation.
        samples: S, generated scenes per plan of the "multiple" Gen-Drive row (the paper's 16).
        select: how the multiple row chooses its plan (`pdm`: the PDM score, the paper's "Multiple + PDM").
        threads: torch CPU threads for training and for each evaluation worker. 1 by default: on the 2 cores shared
            with other jobs, one thread trained 3-4 times faster than two (threads spinning against each other);
            on an idle 2-core machine two threads are about 1.45 times faster (`--threads 2`).
        cases: BEV pictures of this many best and this many worst Gen-Drive scenarios.
        pretrained: a published checkpoint (`gendrive.models.hub`, `--checkpoint pretrained:NAME`) evaluated next
            to the model the demo trains, single and multiple, on the same held-out scenarios; "" leaves it out.
        pref_model: the generator the preference, scene-evaluator and fine-tuning stages start from: `published`
            (the default: the checkpoint `pretrained`, which drives better than a model trained for minutes, so
            its guided scenes, its "Multiple + Learned" row and its fine-tune are worth comparing; issue 12) or
            `trained` (the model the demo trains). Its rows are the base rows of the Table I layout.
        anchors: K-means anchor goals over the ego end states of the cache's train split, = the guided samples
            per preference scene (the paper's 32; `gendrive prefs generate --clusters`).
        pref_split: the cache split the preference scenes come from (`val`: scenes of the training towns the
            model did not train on, disjoint from the held-out evaluation towns).
        pref_scenes: preference scenes generated (a seeded subset of `pref_split`; the paper's 5k).
        guidance_scale, guidance_iterations: goal guidance of the preference scenes (`GuidanceConfig`).
        pairs: P, pairs drawn per preference scene (the paper's 50).
        min_discrepancy: pairs whose ego plans are closer than this on average are dropped [m].
        judge: the judge of the pairs the filters leave (`rules`, `pdm` or `vlm`; `gendrive prefs judge`).
        judge_options: its options as `key=value` (`gendrive prefs judge -o`; vlm: base_url, model, ...).
        reward_steps: optimizer steps of the scene evaluator (`gendrive train reward --max-steps`, `small` preset);
            a step of 32 pairs of 32-sample scenes took 1.5 s on the shared 2-core machine (200 steps: 296 s), so
            60 keeps the evaluator and fine-tuning stages within about 8 minutes there.
        reward_batch: pairs per evaluator step.
        pair_views: judged pairs pictured in the report.
        ddpo_steps: DDPO fine-tuning steps (the paper's T = 1000). 100: from `sumo-small-v2` with the demo's
            evaluator, 20 steps moved the held-out single score from 0.461 to 0.443 and 100 steps to 0.552 (50
            scenarios, not significant alone; README, "The demo"); 1.8-2.6 s per step of m = 32 on the shared
            2-core machine, so 100 steps cost 3-4 minutes and the paper's schedule would take 0.5-0.7 h.
        ddpo_scenes: m, scenes generated per DDPO step (the paper's 32).
        ddpo_samples_per_context: scenes per context of a DDPO step (m / this contexts per step).
        ddpo_inner: I, policy updates per DDPO step (the paper's 5).
        ddpo_lr: the DDPO learning rate. 1e-4, ten times the paper's 1e-5: at 1e-5, 30 demo steps left the model
            where it was (approximate KL 3e-7, clip fraction 0); fine-tuning `sumo-small-v2-avg20k` at 1e-4 gave
            the published `sumo-small-v4` (README, "Fine-tuning the published checkpoint").
        ddpo_alpha: α of Eq. (5), the weight of the regulariser to the logged futures. 0.3, not the paper's 10:
            with 1e-4 and the learned reward, α 0.3 beat α 1 (+0.034, p = 0.021) and 0.1 (+0.068) on sumo-300, and
            was the only one of the three above the zero-reward control (+0.039, p = 0.027).
        ddpo_reward: `learned` (the demo's scene evaluator, the paper's reward), `pdm`, `rules`, or an evaluator
            run (`gendrive train ddpo --reward`).
        reactive: also evaluate the baselines and Gen-Drive single (the demo's model and the published one) with
            nuPlan's reactive IDM agents (CLS-R, `gendrive eval --agents idm`), the score table's CLS-R columns;
            False skips these stages (`--no-reactive`).
        force: redo every stage instead of reusing finished ones.
    """

    out: str = "runs/demo"
    workers: int = 2
    seed: int = 0
    train_scenarios: int = 600
    eval_scenarios: int = 50
    scenarios_per_town: int = 25
    cache_stride: float = 0.5
    val_fraction: float = 0.1
    train_steps: int = 2000
    lr: float = 6e-4
    lr_decay: float = 0.95
    lr_decay_every: int = 1000
    ego_loss_weight: float = 1.0
    perturb: float = 0.0
    ema: float = 0.999
    batch_size: int = 16
    val_every: int = 400
    val_batches: int = 8
    samples: int = 16
    select: str = "pdm"
    threads: int = 1
    cases: int = 2
    pretrained: str = DEFAULT_PRETRAINED
    pref_model: str = "published"
    anchors: int = 32
    pref_split: str = "val"
    pref_scenes: int = 48
    guidance_scale: float = 1.0
    guidance_iterations: int = 5
    pairs: int = 50
    min_discrepancy: float = 1.0
    judge: str = "rules"
    judge_options: tuple[str, ...] = ()
    reward_steps: int = 60
    reward_batch: int = 32
    pair_views: int = 4
    ddpo_steps: int = 100
    ddpo_scenes: int = 32
    ddpo_samples_per_context: int = 4
    ddpo_inner: int = 5
    ddpo_lr: float = 1e-4
    ddpo_alpha: float = 0.3
    ddpo_reward: str = LEARNED_REWARD
    reactive: bool = True
    force: bool = False

    def __post_init__(self) -> None:
        names = ("workers", "train_scenarios", "eval_scenarios", "scenarios_per_town", "train_steps", "lr_decay_every")
        names += ("pref_scenes", "pairs", "reward_steps", "reward_batch", "ddpo_steps", "ddpo_inner")
        for name in names:
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.samples < 2:
            raise ValueError(f"samples is the multiple-sample row's S and must be >= 2, got {self.samples}")
        if self.anchors < 2:
            raise ValueError(f"anchors are the samples per preference scene and must be >= 2, got {self.anchors}")
        if self.pref_model not in PREF_MODELS:
            raise ValueError(f"pref_model must be one of {', '.join(PREF_MODELS)}, got {self.pref_model!r}")
        if self.pref_model == "published" and not self.pretrained:
            raise ValueError(
                "the preference and fine-tuning stages start from the published checkpoint (pref_model published), "
                "but none is given (pretrained ''): name one, or start them from the demo's model (trained)"
            )
        if self.ddpo_samples_per_context < 2 or self.ddpo_scenes % self.ddpo_samples_per_context:
            raise ValueError(
                f"ddpo_scenes {self.ddpo_scenes} must be a multiple of ddpo_samples_per_context "
                f"{self.ddpo_samples_per_context} >= 2"
            )

    @property
    def eval_seed(self) -> int:
        return self.seed + EVAL_SEED_OFFSET

    @property
    def published(self) -> str | None:
        """The published checkpoint as `--checkpoint` names it (`pretrained:NAME`), None without one."""
        return f"{PREFIX}{self.pretrained}" if self.pretrained else None

    def pref_generator(self, paths: DemoPaths) -> str:
        """The generator of the preference, evaluator and fine-tuning stages (`pref_model`): `pretrained:NAME` or
        the demo's training run."""
        return self.published if self.pref_model == "published" else str(paths.run)

    @property
    def pref_stage_inputs(self) -> tuple[str, ...]:
        """The stage those stages read for their generator: `train` for the demo's model, none for a published one."""
        return ("train",) if self.pref_model == "trained" else ()

    @property
    def pref_model_setting(self) -> dict[str, str]:
        """Those stages' setting naming the published generator they start from (none for the demo's model, which
        their `train` input stands for): another checkpoint redoes them."""
        return {"model": self.pretrained} if self.pref_model == "published" else {}

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class DemoPaths:
    """Where every result of a demo run lives: `data/train`, `data/eval` (datasets), `cache/`, `train/` (the
    training run), `eval/<planner>/` (`gendrive eval` outputs; `<planner>_reactive/` with reactive agents),
    `cases/*.npz`, `prefs/` (anchors, preference stores, pair pictures), `reward/` (the scene evaluator), `ddpo/`
    (the fine-tuned model), `stages/*.json` (stage markers), `config.json`, `timings.json`, `scores.json`,
    `report.html`."""

    out: Path

    @property
    def train_data(self) -> Path:
        return self.out / "data" / "train"

    @property
    def eval_data(self) -> Path:
        return self.out / "data" / "eval"

    @property
    def cache(self) -> Path:
        return self.out / "cache"

    @property
    def run(self) -> Path:
        return self.out / "train"

    def evaluation(self, label: str) -> Path:
        return self.out / "eval" / label

    @property
    def cases(self) -> Path:
        return self.out / "cases"

    @property
    def anchors(self) -> Path:
        return self.out / "prefs" / "anchors.json"

    @property
    def pref_scenes(self) -> Path:
        """The preference store of the guided scenes."""
        return self.out / "prefs" / "scenes"

    @property
    def pref_pairs(self) -> Path:
        """A copy of `pref_scenes` with the pairs and their filter steps."""
        return self.out / "prefs" / "pairs"

    @property
    def pref_judged(self) -> Path:
        """A copy of `pref_pairs` with the judge's labels (what the evaluator trains on)."""
        return self.out / "prefs" / "judged"

    @property
    def vlm_cache(self) -> Path:
        """The vlm judge's answers, kept across judge reruns."""
        return self.out / "prefs" / "vlm-cache"

    @property
    def pair_views(self) -> Path:
        """Pictures of judged pairs (`NN.png`) and `views.json`."""
        return self.out / "prefs" / "views"

    @property
    def reward(self) -> Path:
        """The scene evaluator's training run."""
        return self.out / "reward"

    @property
    def ddpo(self) -> Path:
        """The DDPO fine-tuning run."""
        return self.out / "ddpo"

    @property
    def report(self) -> Path:
        return self.out / "report.html"

    @property
    def scores(self) -> Path:
        """The score table's rows (`gendrive.demo.report.score_record`)."""
        return self.out / "scores.json"

    @property
    def timings(self) -> Path:
        return self.out / "timings.json"

    @property
    def config(self) -> Path:
        return self.out / "config.json"

"""The demo's DDPO stage (§III-E, Algorithm 1): the model fine-tuned on the cache's train split.

`ddpo` runs `gendrive.train.ddpo.train_ddpo` on the generator of the preference stages (`DemoConfig.pref_model`:
the published checkpoint by default, else the model the demo trained), with the reward `DemoConfig.ddpo_reward`:
by default the scene evaluator the demo trained (`learned`, the paper's reward), else `pdm`, `rules` or another
evaluator run (`gendrive.sim.rewards.reward_from_name`). The demo runs `ddpo_steps` steps (the paper 1000): the
report says how many, and what the paper's schedule would cost at the step time measured here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict

from gendrive.demo.config import LEARNED_REWARD, DemoConfig, DemoPaths
from gendrive.demo.stages import ProgressFn, Stage
from gendrive.features.dataset import CachedSamples
from gendrive.planning.gendrive_planner import pick_device
from gendrive.prefs import rules_reward
from gendrive.sim.rewards import RewardContext, reward_from_name
from gendrive.train.checkpoint import resolve_checkpoint
from gendrive.train.ddpo_args import DDPOArgs

#: the paper's fine-tuning steps (T of Algorithm 1), for the report
PAPER_DDPO_STEPS = 1000


def ddpo_args(paths: DemoPaths, config: DemoConfig) -> DDPOArgs:
    """The `gendrive train ddpo` arguments of the demo's fine-tuning (the paper's ε, the measured lr and α of
    `DemoConfig`; `base` is `pretrained:NAME` or the training run, resolved to a checkpoint when the stage runs)."""
    return DDPOArgs(
        data=str(paths.cache),
        split="train",
        base=config.pref_generator(paths),
        out=str(paths.ddpo),
        reward=config.ddpo_reward,
        seed=config.seed,
        steps=config.ddpo_steps,
        scenes_per_step=config.ddpo_scenes,
        samples_per_context=config.ddpo_samples_per_context,
        inner_iterations=config.ddpo_inner,
        lr=config.ddpo_lr,
        regularizer_weight=config.ddpo_alpha,
        ckpt_every=config.ddpo_steps,
        keep_checkpoints=1,
    )


def reward_name(paths: DemoPaths, config: DemoConfig) -> str:
    """The `--reward` of the fine-tuning: the demo's evaluator run for `learned`, else the name as given."""
    return str(paths.reward) if config.ddpo_reward == LEARNED_REWARD else config.ddpo_reward


def _ddpo(paths: DemoPaths, config: DemoConfig) -> Callable[[ProgressFn], str]:
    def run(progress: ProgressFn) -> str:
        from gendrive.train.ddpo import train_ddpo

        base = resolve_checkpoint(config.pref_generator(paths))
        args = DDPOArgs(**{**asdict(ddpo_args(paths, config)), "base": str(base)})
        samples = CachedSamples(args.data, args.split)
        rules_reward.register()
        context = RewardContext(samples, None, pick_device(args.device), str(base))
        logged = train_ddpo(args, reward_from_name(reward_name(paths, config), context))
        shown = ("reward/mean", "ddpo/approx_kl", "ddpo/clip_fraction", "charts/step_s")
        return f"{args.steps} DDPO steps of {args.scenes_per_step} scenes; last step: " + ", ".join(
            f"{k} {logged[k]:.4g}" for k in shown if k in logged
        )

    return run


def ddpo_stage(config: DemoConfig, paths: DemoPaths) -> Stage:
    """The `ddpo` stage; it reads the cache, the demo's model (where it starts from it) and, with the learned
    reward, the scene evaluator."""
    inputs = ("cache", *config.pref_stage_inputs) + (("reward",) if config.ddpo_reward == LEARNED_REWARD else ())
    settings = {k: v for k, v in asdict(ddpo_args(paths, config)).items() if k not in ("data", "base", "out")}
    settings |= config.pref_model_setting
    return Stage(
        "ddpo",
        f"DDPO fine-tuning of {config.pref_generator(paths)}: {config.ddpo_steps} steps (the paper "
        f"{PAPER_DDPO_STEPS}) of "
        f"{config.ddpo_scenes} scenes, reward {config.ddpo_reward}",
        _ddpo(paths, config),
        settings,
        (paths.ddpo,),
        inputs,
        own_progress=True,
    )

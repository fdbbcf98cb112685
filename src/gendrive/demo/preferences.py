"""The demo's scene-evaluator stages (§III-B, §III-D): anchors, guided scenes, pairs, judge, pictures, evaluator.

From the published checkpoint (`DemoConfig.pref_model`, the default) or the model the demo trained
(`gendrive.demo.pipeline`), in the order of `gendrive prefs` and `gendrive train reward`,
each a library call:

1. `anchors`: K-means over the ego's end states of the cache's train split (`gendrive.prefs.anchors`);
2. `prefs-generate`: guided scenes from `pref_split` of the demo's cache, one sample per anchor, into a preference
   store (`gendrive.prefs.generate`); `val` by default: scenes of the training towns the model did not train on,
   disjoint from the held-out evaluation towns, as the paper takes its scenes from a split disjoint from the
   benchmark;
3. `prefs-pairs`: P pairs per scene and the paper's filters (`gendrive.prefs.pairs`);
4. `prefs-judge`: the judge of the pairs the filters left (`gendrive.prefs.judging`; `rules` by default);
5. `pair-views`: a few judged pairs drawn as the judges see them (`gendrive.prefs.pair_view`) for the report;
6. `reward`: the scene evaluator trained on the judged pairs (`gendrive.train.reward`, `small` preset); skipped
   (`gendrive.demo.stages.NothingToDoError`) when the store holds too few decided pairs to make one batch, and with it
   the rows and the fine-tuning that need the evaluator, while the rest of the demo goes on.

A store records the settings of each of its stages and refuses a rerun with others, while the demo redoes a stage
whose settings changed: so every stage owns a store of its own, a copy of the one before it (`copy_store`: the
database by SQLite's backup, the scene files as hard links), and a changed judge redoes the judge's copy and the
stages after it, reusing the scenes and pairs.
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
from collections.abc import Callable
from contextlib import closing
from dataclasses import asdict
from pathlib import Path
from typing import Any

from gendrive.data.options import parse_key_values
from gendrive.demo.config import DemoConfig, DemoPaths
from gendrive.demo.stages import DemoError, NothingToDoError, ProgressFn, Stage
from gendrive.prefs.anchors import Anchors, compute_anchors
from gendrive.prefs.generate import GenerateConfig, GuidanceConfig, run_generate
from gendrive.prefs.info import store_summary
from gendrive.prefs.jobs import load_scene, scene_tasks
from gendrive.prefs.judging import cached_judge, run_judge
from gendrive.prefs.pair_view import render_pair_images
from gendrive.prefs.pairs import PairConfig, run_pairs
from gendrive.train.preference_store import DATABASE, SCENES_DIR, PreferenceStore
from gendrive.train.reward_args import RewardArgs

#: the labeller name of the demo's judge labels
LABELLER = "demo"
#: what `pair-views` writes next to the pictures
VIEWS_FILE = "views.json"


def copy_store(source: Path, target: Path) -> None:
    """Copy the preference store `source` to `target` (module docstring); a finished copy is kept as it is (a
    rerun of an interrupted stage resumes in it)."""
    if (target / DATABASE).exists():
        return
    partial = target.with_name(target.name + ".partial")
    if partial.exists():
        shutil.rmtree(partial)
    (partial / SCENES_DIR).mkdir(parents=True)
    for path in source.iterdir():
        if path.is_file() and not path.name.startswith(DATABASE):  # the database and its WAL go by backup
            shutil.copy2(path, partial / path.name)
    for path in (source / SCENES_DIR).iterdir():
        try:
            os.link(path, partial / SCENES_DIR / path.name)  # scene files never change (their hash is checked)
        except OSError:
            shutil.copy2(path, partial / SCENES_DIR / path.name)
    with closing(sqlite3.connect(source / DATABASE)) as src, closing(sqlite3.connect(partial / DATABASE)) as dst:
        src.backup(dst)
    partial.replace(target)


def judge_options(config: DemoConfig, paths: DemoPaths) -> dict[str, Any]:
    """The judge's options from `DemoConfig.judge_options`; the vlm judge caches its answers in `prefs/vlm-cache`
    unless told otherwise (kept when the judge stage is redone, so a rerun asks nothing again)."""
    options = parse_key_values(config.judge_options)
    if config.judge == "vlm":
        options.setdefault("cache_dir", str(paths.vlm_cache.resolve()))
    return options


def check_judge(config: DemoConfig, paths: DemoPaths) -> None:
    """Build the judge once, so that an unknown name or option fails before the first stage, not after training.

    Raises:
        ValueError: naming the judges or the options.
    """
    cached_judge(config.judge, judge_options(config, paths))


def reward_args(paths: DemoPaths, config: DemoConfig) -> RewardArgs:
    """The `gendrive train reward` arguments of the demo's scene evaluator."""
    return RewardArgs(
        pairs=str(paths.pref_judged),
        judge=config.judge,
        generator=config.pref_generator(paths),
        out=str(paths.reward),
        config="small",
        seed=config.seed,
        batch_size=config.reward_batch,
        max_steps=config.reward_steps,
        val_every=0,
        ckpt_every=config.reward_steps,
        keep_checkpoints=1,
    )


def _anchors(paths: DemoPaths, config: DemoConfig) -> Callable[[ProgressFn], str]:
    def run(progress: ProgressFn) -> str:
        progress(0, 1)
        anchors = compute_anchors(paths.cache, "train", config.anchors, config.seed)
        paths.anchors.parent.mkdir(parents=True, exist_ok=True)
        anchors.save(paths.anchors)
        progress(1, 1)
        return f"{len(anchors)} anchors from {anchors.settings['samples']} ego end states"

    return run


def generate_config(paths: DemoPaths, config: DemoConfig) -> GenerateConfig:
    """The `gendrive prefs generate` settings of the demo's preference scenes."""
    guidance = GuidanceConfig(config.guidance_scale, config.guidance_iterations)
    return GenerateConfig(
        str(paths.cache), config.pref_split, config.pref_generator(paths), guidance, config.seed, config.pref_scenes
    )


def _generate(paths: DemoPaths, config: DemoConfig) -> Callable[[ProgressFn], str]:
    def run(progress: ProgressFn) -> str:
        anchors = Anchors.load(paths.anchors)
        summary = run_generate(
            generate_config(paths, config), paths.pref_scenes, anchors, config.workers, None, progress=progress
        )
        if summary["done"] + summary["skipped"] == 0:
            raise DemoError(f"{paths.pref_scenes}: no preference scene was generated ({summary})")
        stats = summary["stats_mean"]
        figures = (
            f"; ego end points {stats['endpoint_error_mean']:.1f} m from their anchors, "
            f"{stats['endpoint_spread']:.1f} m apart"
            if stats
            else ""
        )
        return f"{summary['done']} scenes x {len(anchors)} samples ({summary['failed']} failed){figures}"

    return run


def _pairs(paths: DemoPaths, config: DemoConfig) -> Callable[[ProgressFn], str]:
    def run(progress: ProgressFn) -> str:
        copy_store(paths.pref_scenes, paths.pref_pairs)
        with PreferenceStore.open(paths.pref_pairs) as store:
            summary = run_pairs(
                store, PairConfig(config.pairs, config.min_discrepancy, config.seed), config.workers, progress=progress
            )
        steps = ", ".join(f"{k} {v}" for k, v in sorted(summary["pairs_by_step"].items()))
        return f"pairs of {summary['done'] + summary['skipped']} scenes, decided by: {steps or 'none'}"

    return run


def _judge(paths: DemoPaths, config: DemoConfig) -> Callable[[ProgressFn], str]:
    def run(progress: ProgressFn) -> str:
        copy_store(paths.pref_pairs, paths.pref_judged)
        workers = 1 if config.judge == "vlm" else config.workers  # the vlm judge's requests run concurrently
        with PreferenceStore.open(paths.pref_judged) as store:
            options = judge_options(config, paths)
            summary = run_judge(store, config.judge, options, LABELLER, workers, progress=progress)
        given = ", ".join(f"{k} {v}" for k, v in sorted(summary["labels"].items())) or "none"
        return f"{config.judge}: {summary['pairs']} pairs of {summary['scenes']} scenes; labels {given}"

    return run


def pick_views(labels: list[dict[str, Any]], count: int) -> list[dict[str, Any]]:
    """Up to `count` labels to picture: decided ones (A or B) first, one per scene while scenes last, then ties."""
    decided = [x for x in labels if x["label"] in ("A", "B")]
    ties = [x for x in labels if x["label"] == "tie"]
    picked, scenes = [], set()
    for x in decided:
        if len(picked) < count and x["scene_id"] not in scenes:
            picked.append(x)
            scenes.add(x["scene_id"])
    for x in [*decided, *ties]:
        if len(picked) < count and x not in picked:
            picked.append(x)
    return picked


def _views(paths: DemoPaths, config: DemoConfig) -> Callable[[ProgressFn], str]:
    def run(progress: ProgressFn) -> str:
        paths.pair_views.mkdir(parents=True, exist_ok=True)
        with PreferenceStore.open(paths.pref_judged) as store:
            pairs = {p.pair_id: p for p in store.pairs(decided_by="judge")}
            labels = [{**x, "scene_id": pairs[x["pair_id"]].scene_id} for x in store.labels(config.judge)]
            picked = pick_views(labels, config.pair_views)
            views = []
            progress(0, len(picked))
            for i, label in enumerate(picked):
                pair = pairs[label["pair_id"]]
                row = store.scenes([pair.scene_id])[0]
                scene = load_scene(next(scene_tasks(store, [row], lambda _: {})))
                files = (f"{i:02d}-a.png", f"{i:02d}-b.png")
                for file, png in zip(files, render_pair_images(scene, pair.a, pair.b), strict=True):
                    (paths.pair_views / file).write_bytes(png)
                details = label["details"]
                views.append(
                    {
                        "files": files,
                        "scene": row.key,
                        "pair": asdict(pair),
                        "judge": config.judge,
                        "label": label["label"],
                        "score_a": details.get("score_a"),
                        "score_b": details.get("score_b"),
                    }
                )
                progress(i + 1, len(picked))
            summary = store_summary(store)
        record = {"views": views, "store": summary}
        (paths.pair_views / VIEWS_FILE).write_text(json.dumps(record, indent=1, default=str) + "\n")
        return f"{len(views)} judged pairs pictured"

    return run


def _reward(paths: DemoPaths, config: DemoConfig) -> Callable[[ProgressFn], str]:
    def run(progress: ProgressFn) -> str:
        from gendrive.train.reward import NotEnoughPairsError
        from gendrive.train.reward import train as train_reward

        try:
            report = train_reward(reward_args(paths, config))
        except NotEnoughPairsError as why:
            raise NothingToDoError(
                f"no scene evaluator: {why} (the filters dropped or tied the other pairs; more preference scenes, "
                "--pref-scenes, give more)"
            ) from why
        accuracy = report["accuracy"]
        shown = [
            f"{name} {row['evaluator']:.3f} ({row['pairs']} pairs)"
            for name, row in accuracy.items()
            if row["evaluator"] is not None
        ]
        pairs = report["pairs"]
        return f"{report['step']} steps on {pairs['train_pairs']} pairs; held-out pair accuracy: " + (
            ", ".join(shown) or f"none ({pairs['held_out_pairs']} held-out pairs)"
        )

    return run


def evaluator_stages(config: DemoConfig, paths: DemoPaths) -> list[Stage]:
    """The stages of the module docstring, in order (they read the `cache` stage, and `train` when they start
    from the demo's model: `DemoConfig.pref_model`)."""
    generate = generate_config(paths, config)
    return [
        Stage(
            "anchors",
            f"K-means: {config.anchors} anchor goals from the ego's end states (cache, train split)",
            _anchors(paths, config),
            {"k": config.anchors, "seed": config.seed},
            (paths.anchors,),
            ("cache",),
        ),
        Stage(
            "prefs-generate",
            f"generate {config.pref_scenes} preference scenes ({config.pref_split} split) x {config.anchors} "
            "samples, each guided to its anchor",
            _generate(paths, config),
            {k: v for k, v in asdict(generate).items() if k not in ("cache", "checkpoint")} | config.pref_model_setting,
            (paths.pref_scenes,),
            ("anchors", *config.pref_stage_inputs),
        ),
        Stage(
            "prefs-pairs",
            f"draw {config.pairs} pairs per scene; filters: plan discrepancy, collision, off-road",
            _pairs(paths, config),
            {"pairs": config.pairs, "min_discrepancy": config.min_discrepancy, "seed": config.seed},
            (paths.pref_pairs,),
            ("prefs-generate",),
        ),
        Stage(
            "prefs-judge",
            f"judge the pairs the filters left with the {config.judge} judge",
            _judge(paths, config),
            {"judge": config.judge, "options": parse_key_values(config.judge_options)},  # not the cache's path
            (paths.pref_judged,),
            ("prefs-pairs",),
        ),
        Stage(
            "pair-views",
            f"picture {config.pair_views} judged pairs for the report",
            _views(paths, config),
            {"count": config.pair_views},
            (paths.pair_views,),
            ("prefs-judge",),
        ),
        Stage(
            "reward",
            f"train the scene evaluator for {config.reward_steps} steps on the {config.judge}-judged pairs",
            _reward(paths, config),
            {k: v for k, v in asdict(reward_args(paths, config)).items() if k not in ("pairs", "generator", "out")}
            | config.pref_model_setting,
            (paths.reward,),
            ("prefs-judge", *config.pref_stage_inputs),
            own_progress=True,
        ),
    ]

"""`gendrive prefs judge`: one judge labels every pair the filters left to the judges, scene by scene.

Labels go to the store under (judge, labeller), one transaction per scene, so several judges and labellers label
the same pairs side by side, and a killed run resumes with the scenes it had not finished. A judge's settings are
recorded per (judge, labeller): one labeller's labels all come from the same settings. Pairs a judge could not
label are stored as 'failed' with the reason; `retry_failed` asks the judge again about them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from gendrive.prefs.jobs import SceneTask, error_text, load_scene, run_tasks, scene_tasks
from gendrive.prefs.judges import Judge, PairToJudge, make_judge
from gendrive.train.preference_store import Label, PairRow, PreferenceStore

_JUDGES: dict[tuple, Judge] = {}  # one judge per worker process and settings


def cached_judge(name: str, options: dict[str, Any]) -> Judge:
    """The judge `name` built with `options`, once per process."""
    key = (name, tuple(sorted(options.items())))
    if key not in _JUDGES:
        _JUDGES[key] = make_judge(name, **options)
    return _JUDGES[key]


def judge_worker(task: SceneTask) -> dict[str, Any]:
    """Label the given pairs of one scene (a process-pool task; a scene that cannot be loaded comes back as
    `error`, a pair the judge cannot label as a 'failed' label)."""
    try:
        judge = cached_judge(task.inputs["judge"], task.inputs["options"])
        scene = load_scene(task)
        pairs = [PairToJudge(PairRow(**p), scene) for p in task.inputs["pairs"]]
        labels = judge.judge(pairs)
        return {"scene_id": task.scene.scene_id, "key": task.scene.key, "labels": labels}
    except Exception as exc:
        return {"scene_id": task.scene.scene_id, "key": task.scene.key, "error": error_text(exc)}


def run_judge(
    store: PreferenceStore,
    judge: str,
    options: dict[str, Any] | None = None,
    labeller: str = "auto",
    workers: int = 1,
    ray_address: str | None = None,
    retry_failed: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Label every pair left to the judges that (judge, labeller) has not labelled yet.

    Args:
        store: the preference store.
        judge: a registered judge name (`rules`, `pdm`, `vlm`).
        options: the judge's options (e.g. {"tie_margin": 0.05}).
        labeller: the labeller name its labels are stored under.
        workers, ray_address: as `gendrive.sim.dispatch.make_dispatcher`.
        retry_failed: also the pairs this (judge, labeller) labelled 'failed' (their labels are replaced).
        progress: called as progress(done, total) after every scene.

    Returns:
        Counts: pairs to label, scenes done / failed, labels given per value.
    """
    options = dict(options or {})
    settings = cached_judge(judge, options).settings()  # checks the name and options before any work
    store.check_settings(f"judge.{judge}.{labeller}", settings)
    todo = store.unlabelled_pairs(judge, labeller)
    if retry_failed:
        failed = {x["pair_id"] for x in store.labels(judge) if x["labeller"] == labeller and x["label"] == "failed"}
        todo = sorted(
            todo + [p for p in store.pairs(decided_by="judge") if p.pair_id in failed], key=lambda p: p.pair_id
        )
    by_scene: dict[int, list[PairRow]] = {}
    for p in todo:
        by_scene.setdefault(p.scene_id, []).append(p)
    scenes = store.scenes(list(by_scene))
    counts: dict[str, Any] = {"pairs": len(todo), "scenes": len(scenes), "done": 0, "failed": 0}
    given: dict[str, int] = {}
    if progress:
        progress(0, len(scenes))

    def inputs(scene) -> dict[str, Any]:
        pairs = [dataclasses.asdict(p) for p in by_scene[scene.scene_id]]
        return {"judge": judge, "options": options, "pairs": pairs}

    def on_result(result: dict[str, Any]) -> None:
        if "error" in result:
            store.add_failure(f"judge.{judge}.{labeller}", result["key"], result["error"])
            counts["failed"] += 1
        else:
            labels: list[Label] = result["labels"]
            store.add_labels(judge, labeller, labels, replace=retry_failed)
            counts["done"] += 1
            for x in labels:
                given[x.label] = given.get(x.label, 0) + 1
        if progress:
            progress(counts["done"] + counts["failed"], len(scenes))

    run_tasks(judge_worker, scene_tasks(store, scenes, inputs), workers, ray_address, on_result)
    return {**counts, "labels": given}

"""Pairs of generated scenes and the paper's filters, in its order (§III-D): "We first compute discrepancies between
the planned trajectories, and then check collisions and off-road to filter out obvious failure cases. If these
measures are insufficient for distinction, we utilize GPT-4o".

For each scene, P pairs (50 by default, the paper's "each with 50 pairwise comparisons") are drawn without
replacement among the S (S - 1) / 2 pairs of its samples, and each pair's sides are swapped with probability 1/2
(so side A is no particular anchor, and a judge's A/B bias does not follow the anchor order); the draws come from
a generator seeded by (seed, scene key). Then, per pair:

1. plan discrepancy: the mean distance between the two ego plans over the T_f generated steps [m]; below
   `min_discrepancy` (1 m by default; the paper gives no value) the pair is dropped (`discrepancy`): too alike to
   teach anything;
2. collision and off-road (`gendrive.prefs.checks`): when exactly one side fails, the other is preferred and the
   pair is decided (`collision` when the failing side collides, else `off_road`); when both fail it is dropped
   (`both_failed`);
3. the rest goes to the judges (`judge`).
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from gendrive.features.spec import FutureFeature
from gendrive.prefs.checks import ego_collides, ego_off_road
from gendrive.prefs.jobs import SceneTask, error_text, load_scene, map_index, run_tasks, scene_tasks
from gendrive.train.preference_store import PreferenceStore


@dataclass(frozen=True)
class PairConfig:
    """Settings of `gendrive prefs pairs` (saved in the store; a rerun with others is refused).

    Attributes:
        pairs: P, pairs drawn per scene (all S (S - 1) / 2 when fewer).
        min_discrepancy: plans closer than this on average are dropped [m].
        seed: seed of the draws (with each scene's key).
    """

    pairs: int = 50
    min_discrepancy: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.pairs < 1 or self.min_discrepancy < 0:
            raise ValueError(f"pairs must be >= 1 and min_discrepancy >= 0, got {self.pairs}, {self.min_discrepancy}")


def pair_rng(seed: int, key: str) -> np.random.Generator:
    """The generator of one scene's draws, a function of (seed, scene key) only."""
    return np.random.default_rng(np.random.SeedSequence([seed, zlib.crc32(key.encode())]))


def draw_pairs(num_samples: int, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """`count` distinct unordered pairs of `num_samples` samples (all of them when fewer), sides shuffled.

    Returns:
        (a, b): (P,) int64 sample indices, a != b.
    """
    first, second = np.triu_indices(num_samples, 1)
    pick = np.sort(rng.choice(len(first), size=min(count, len(first)), replace=False))
    swap = rng.random(len(pick)) < 0.5
    a = np.where(swap, second[pick], first[pick])
    b = np.where(swap, first[pick], second[pick])
    return a.astype(np.int64), b.astype(np.int64)


def plan_discrepancy(states: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(P,) mean distance [m] between the ego plans of samples a and b over the T_f steps (states (S, N_a, T_f, 4))."""
    ego = states[:, 0][..., [FutureFeature.X, FutureFeature.Y]]  # (S, T_f, 2)
    return np.linalg.norm(ego[a] - ego[b], axis=-1).mean(axis=-1)


def decide(
    discrepancy: np.ndarray,
    collides: np.ndarray,
    off_road: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    min_discrepancy: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The filter steps of the module docstring for P pairs.

    Args:
        discrepancy: (P,) plan discrepancy [m].
        collides, off_road: (S,) bool per sample.
        a, b: (P,) the pairs' samples.
        min_discrepancy: [m].

    Returns:
        (decided_by (P,) str, filter_label (P,) object: 'A' / 'B' where a filter decided, else None).
    """
    fail_a, fail_b = collides[a] | off_road[a], collides[b] | off_road[b]
    alike = discrepancy < min_discrepancy
    one = (fail_a ^ fail_b) & ~alike
    failing_collides = np.where(fail_a, collides[a], collides[b])
    decided_by = np.select(
        [alike, fail_a & fail_b, one & failing_collides, one],
        ["discrepancy", "both_failed", "collision", "off_road"],
        "judge",
    )
    label = np.where(one, np.where(fail_a, "B", "A"), None).astype(object)
    return decided_by, label


def pairs_worker(task: SceneTask) -> dict[str, Any]:
    """Draw and filter one scene's pairs (a process-pool task; errors come back as `error`)."""
    try:
        config = PairConfig(**task.inputs["config"])
        scene = load_scene(task)
        a, b = draw_pairs(scene.num_samples, config.pairs, pair_rng(config.seed, scene.key))
        states = scene.states
        collides, off_road = ego_collides(scene), ego_off_road(scene, map_index(task))
        discrepancy = plan_discrepancy(states, a, b)
        decided_by, label = decide(discrepancy, collides, off_road, a, b, config.min_discrepancy)
        rows = [
            {
                "a": int(a[i]),
                "b": int(b[i]),
                "discrepancy": float(discrepancy[i]),
                "a_collision": bool(collides[a[i]]),
                "a_off_road": bool(off_road[a[i]]),
                "b_collision": bool(collides[b[i]]),
                "b_off_road": bool(off_road[b[i]]),
                "decided_by": str(decided_by[i]),
                "filter_label": label[i],
            }
            for i in range(len(a))
        ]
        return {"scene_id": task.scene.scene_id, "key": task.scene.key, "pairs": rows}
    except Exception as exc:
        return {"scene_id": task.scene.scene_id, "key": task.scene.key, "error": error_text(exc)}


def run_pairs(
    store: PreferenceStore,
    config: PairConfig,
    workers: int = 1,
    ray_address: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Draw and filter the pairs of every stored scene that has none yet (resumable per scene).

    Args:
        store: the preference store (the parent writes to it).
        config: the settings (recorded; a rerun with others is refused).
        workers, ray_address: as `gendrive.sim.dispatch.make_dispatcher`.
        progress: called as progress(done, total) after every scene.

    Returns:
        Counts: scenes given / done / failed / skipped (already paired), pairs per filter step.
    """
    store.check_settings("pairs", asdict(config))
    done_before = store.scenes_with_pairs()
    todo = [s for s in store.scenes() if s.scene_id not in done_before]
    counts: dict[str, Any] = {"scenes": len(todo) + len(done_before), "skipped": len(done_before), "done": 0}
    counts["failed"] = 0
    steps: dict[str, int] = {}
    if progress:
        progress(0, len(todo))

    def on_result(result: dict[str, Any]) -> None:
        if "error" in result:
            store.add_failure("pairs", result["key"], result["error"])
            counts["failed"] += 1
        else:
            store.add_pairs(result["scene_id"], result["pairs"])
            counts["done"] += 1
            for p in result["pairs"]:
                steps[p["decided_by"]] = steps.get(p["decided_by"], 0) + 1
        if progress:
            progress(counts["done"] + counts["failed"], len(todo))

    tasks = scene_tasks(store, todo, lambda scene: {"config": asdict(config)})
    run_tasks(pairs_worker, tasks, workers, ray_address, on_result)
    return {**counts, "pairs_by_step": steps}

"""`gendrive prefs generate`: diverse generated scenes to compare (§III-D), into a preference store.

For every chosen sample of one split of a sample cache (the scene's context at its step t), one batch of S joint
futures is drawn from one encoding, sample j guided towards anchor goal j (`gendrive.prefs.guidance`), and
written to the store with its context sample and its source scenario (`gendrive.prefs.scenarios`). The noise of
a scene comes from a CPU generator seeded by (seed, scenario id, step) (`plan_generator`), so a scene does not
depend on the worker, the device or what was generated before: a rerun after a kill regenerates the same scene.

Checks before any work: the anchors, the cache and the model share one feature config; the store holds scenes of
that config and was filled with the same settings (`PreferenceStore.check_settings`); the chosen scenes are no
evaluation scenarios (the scenario ids listed by the built benchmarks, `gendrive.sim.bench`) unless `force`; the
paper takes them from a split disjoint from training and from the evaluation benchmark.

Each scene's statistics (in its row): how close the guided ego endpoints get to their anchors and how diverse the
S plans are (`scene_stats`).
"""

from __future__ import annotations

import json
import multiprocessing
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gendrive.data.errors import ReadError
from gendrive.features.dataset import CachedSamples
from gendrive.features.spec import FeatureConfig, FutureFeature
from gendrive.models.config import ModelConfig
from gendrive.models.generator import CONFIG_FILE, GenDrive
from gendrive.planning.gendrive_planner import pick_device, plan_generator
from gendrive.prefs.anchors import FILE as ANCHORS_FILE
from gendrive.prefs.anchors import Anchors
from gendrive.prefs.guidance import guided_generate
from gendrive.prefs.jobs import error_text, run_tasks
from gendrive.prefs.scenarios import scenario_payloads
from gendrive.sim.bench import default_root, read_benchmark
from gendrive.sim.bench.manifest import MANIFEST_FILE
from gendrive.train.checkpoint import resolve_checkpoint
from gendrive.train.preference_store import PreferenceStore, scene_arrays, write_scene_file


@dataclass(frozen=True)
class GuidanceConfig:
    """Goal guidance (`gendrive.prefs.guidance.GoalGuidance`).

    Attributes:
        scale: s, the step size of each guidance step (times σ²_k).
        iterations: gradient steps per reverse step (VBD's `guidance_iter`, 5).
        steps: the noise levels k at which guidance is on (None: all of K ... 1).
    """

    scale: float = 1.0
    iterations: int = 5
    steps: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if self.scale < 0 or self.iterations < 1:
            raise ValueError(f"guidance scale must be >= 0 and iterations >= 1, got {self.scale}, {self.iterations}")


@dataclass(frozen=True)
class GenerateConfig:
    """Settings of `gendrive prefs generate`.

    Attributes:
        cache: the sample cache the scenes come from.
        split: its split (`train` or `val`).
        checkpoint: the generator (a run folder: its newest checkpoint, or a checkpoint folder).
        guidance: goal guidance settings.
        seed: seed of the generation noise (with each scene's scenario id and step) and of the scene subset.
        scenes: generate this many scenes, a seeded random subset of the split (None: every sample); a later run
            with more extends the same subset.
        device: `auto` (CUDA when available), `cpu` or `cuda`.
    """

    cache: str
    split: str
    checkpoint: str
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    seed: int = 0
    scenes: int | None = None
    device: str = "cpu"


@dataclass(frozen=True)
class GenerateTask:
    """One scene for a worker."""

    key: str
    index: int
    scenario_id: str
    step: int
    file: str
    cache: str
    split: str
    checkpoint: str
    goals: np.ndarray
    guidance: GuidanceConfig
    seed: int
    device: str


def scene_key(scenario_id: str, step: int) -> str:
    """A scene's key in the store: `<scenario id>@<step>`."""
    return f"{scenario_id}@{step}"


def model_features(checkpoint: str | Path) -> tuple[Path, FeatureConfig]:
    """The checkpoint folder of `checkpoint` and the feature config its model reads (no weights loaded).

    Raises:
        ReadError: not a gendrive checkpoint or run.
    """
    folder = resolve_checkpoint(checkpoint)
    try:
        return folder, ModelConfig.from_dict(json.loads((folder / CONFIG_FILE).read_text())["model"]).features
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise ReadError(folder / CONFIG_FILE, f"not a gendrive model config: {exc}") from exc


def benchmark_ids(folders: Iterable[str | Path] = ()) -> dict[str, str]:
    """Scenario id -> benchmark name, of every built benchmark in `gendrive.sim.bench.default_root()` and in
    `folders` (manifests read, not verified)."""
    root = default_root()
    found = [p for p in sorted(root.iterdir()) if (p / MANIFEST_FILE).is_file()] if root.is_dir() else []
    out: dict[str, str] = {}
    for folder in [*found, *map(Path, folders)]:
        bench = read_benchmark(folder)
        out.update({i: bench.name for item in bench.items for i in item.scenario_ids})
    return out


def mean_pairwise_distance(points: np.ndarray) -> float:
    """The mean distance [m] between the S items of `points` (S, ..., 2), over every pair and the middle axes
    (e.g. (S, T_f, 2) plans: the mean over pairs of plans of their mean distance over time); 0 when S < 2."""
    i, j = np.triu_indices(len(points), 1)
    return float(np.linalg.norm(points[i] - points[j], axis=-1).mean()) if len(i) else 0.0


def scene_stats(states: np.ndarray, goals: np.ndarray) -> dict[str, float]:
    """How close the guided ego endpoints come to their anchors, and how diverse the S plans are.

    Args:
        states: (S, N_a, T_f, 4) generated states, ego frame.
        goals: (S, 2) the anchors, ego frame [m].

    Returns:
        `endpoint_error_mean` / `_median` / `_max`: distance from ego end point j to anchor j [m];
        `own_anchor_nearest`: share of samples whose nearest anchor is their own;
        `endpoint_spread`: mean distance between the S ego end points [m] (the anchors' own is
        `mean_pairwise_distance(goals)`); `plan_spread`: mean over pairs of samples of the mean distance between
        their ego plans over the T_f steps [m].
    """
    ego = states[:, 0][..., [FutureFeature.X, FutureFeature.Y]].astype(np.float64)  # (S, T_f, 2)
    end = ego[:, -1]
    error = np.linalg.norm(end - goals, axis=-1)
    to_goals = np.linalg.norm(end[:, None] - goals[None], axis=-1)  # (S, S)
    return {
        "endpoint_error_mean": float(error.mean()),
        "endpoint_error_median": float(np.median(error)),
        "endpoint_error_max": float(error.max()),
        "own_anchor_nearest": float(np.mean(to_goals.argmin(1) == np.arange(len(end)))),
        "endpoint_spread": mean_pairwise_distance(end),
        "plan_spread": mean_pairwise_distance(ego),
    }


_MODELS: dict[tuple[str, str], GenDrive] = {}
_CACHES: dict[tuple[str, str], CachedSamples] = {}


def _model(checkpoint: str, device: str) -> GenDrive:
    """The generator, loaded once per process (one torch thread in a worker process: one worker per core)."""
    key = (checkpoint, device)
    if key not in _MODELS:
        if multiprocessing.parent_process() is not None:
            torch.set_num_threads(1)
        _MODELS[key] = GenDrive.from_pretrained(checkpoint, device=pick_device(device)).eval()
    return _MODELS[key]


def generate_worker(task: GenerateTask) -> dict[str, Any]:
    """Generate, write and describe one scene (a process-pool task; errors come back as `error`)."""
    try:
        model = _model(task.checkpoint, task.device)
        if (task.cache, task.split) not in _CACHES:
            _CACHES[(task.cache, task.split)] = CachedSamples(task.cache, task.split)
        sample = _CACHES[(task.cache, task.split)].read([task.index])
        device = next(model.parameters()).device
        batch = {k: torch.from_numpy(v).to(device) for k, v in sample.items()}
        goals = torch.tensor(task.goals, dtype=torch.float32)  # a copy: Ray hands over read-only arrays
        g = task.guidance
        generator = plan_generator(task.seed, task.scenario_id, task.step)
        scenes = guided_generate(model, batch, goals, generator, g.scale, g.iterations, g.steps)
        arrays = scene_arrays({k: v[0] for k, v in sample.items()}, scenes, 0)
        arrays["anchors"] = np.asarray(task.goals, np.float32)
        sha = write_scene_file(task.file, arrays)
        stats = scene_stats(arrays["states"], np.asarray(task.goals, np.float64))
        return {"key": task.key, "sha256": sha, "stats": stats, "num_samples": len(task.goals)}
    except Exception as exc:
        return {"key": task.key, "error": error_text(exc)}


def choose_samples(data: CachedSamples, scenes: int | None, seed: int) -> np.ndarray:
    """The split's sample indices to generate from: all (in order), or the first `scenes` of a seeded
    permutation (so a larger `scenes` extends a smaller one)."""
    if scenes is None or scenes >= len(data):
        return np.arange(len(data))
    return np.random.default_rng(seed).permutation(len(data))[:scenes]


def run_generate(
    config: GenerateConfig,
    store_root: str | Path,
    anchors: Anchors,
    workers: int = 1,
    ray_address: str | None = None,
    force: bool = False,
    bench_folders: Sequence[str | Path] = (),
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Generate the guided scenes of `config` into the store at `store_root` (created; resumed per scene).

    Args:
        config: what to generate.
        store_root: the preference store folder.
        anchors: the anchor goals (one generated sample per anchor); copied into the store as `anchors.json`.
        workers, ray_address: as `gendrive.sim.dispatch.make_dispatcher`.
        force: generate from evaluation scenarios too.
        bench_folders: more built benchmarks whose scenarios count as evaluation scenarios.
        progress: called as progress(done, total) after every scene.

    Returns:
        Counts (scenes chosen / skipped as already stored / done / failed, by stage) and the mean statistics of
        the scenes this run generated.

    Raises:
        ValueError: mismatched feature configs (naming the files), evaluation scenarios without `force`, a store
            filled with other settings (`StoreError`), an unknown split.
    """
    data = CachedSamples(config.cache, config.split)
    checkpoint, features = model_features(config.checkpoint)
    anchors.check_config(data.config, f"the cache {config.cache}")
    anchors.check_config(features, f"the model {checkpoint}")
    info = data.manifest["samples"][config.split]
    indices = choose_samples(data, config.scenes, config.seed)
    keys = {int(i): scene_key(info["scenario_id"][i], int(info["step"][i])) for i in indices}
    evaluation = benchmark_ids(bench_folders)
    listed = sorted({info["scenario_id"][i] for i in indices} & set(evaluation))
    if listed and not force:
        names = sorted({evaluation[i] for i in listed})
        raise ValueError(
            f"{len(listed)} scenario(s) of {config.cache} ({config.split}) are evaluation scenarios of benchmark "
            f"{', '.join(names)} (e.g. {', '.join(listed[:3])}): preference data should come from scenes disjoint "
            "from the evaluation; choose another cache or split, or pass --force"
        )
    settings = {
        "cache": str(Path(config.cache).resolve()),
        "split": config.split,
        "checkpoint": str(checkpoint.resolve()),
        "guidance": asdict(config.guidance),
        "seed": config.seed,
        "anchors": json.dumps(anchors.goals.tolist()),
    }
    with PreferenceStore.open(store_root, data.config, create=True) as store:
        store.check_settings("generate", settings)
        if not (store.root / ANCHORS_FILE).exists():
            anchors.save(store.root / ANCHORS_FILE)
        stored = store.scene_keys()
        todo = [int(i) for i in indices if keys[int(i)] not in stored]
        counts: dict[str, Any] = {"chosen": len(indices), "skipped": len(indices) - len(todo), "done": 0, "failed": 0}
        wanted = {info["scenario_id"][i] for i in todo} - store.scenario_ids()
        missing: list[ReadError] = []
        for sid, source, payload in scenario_payloads(data.manifest, wanted, missing.append):
            store.add_scenarios([(sid, source, payload)])
        available = store.scenario_ids()
        for err in missing:
            store.add_failure("generate", err.path, err.reason)
        lost = [i for i in todo if info["scenario_id"][i] not in available]
        for i in lost:
            store.add_failure("generate", keys[i], "its source scenario could not be read (see the failure before)")
        counts["failed"] += len(lost)
        todo = [i for i in todo if info["scenario_id"][i] in available]
        stats: list[dict[str, float]] = []
        if progress:
            progress(counts["failed"], len(todo) + len(lost))

        def on_result(result: dict[str, Any]) -> None:
            if "error" in result:
                store.add_failure("generate", result["key"], result["error"])
                counts["failed"] += 1
            else:
                i = index_of[result["key"]]
                store.add_scene(
                    result["key"],
                    info["scenario_id"][i],
                    int(info["step"][i]),
                    config.split,
                    i,
                    store.scene_file(result["key"]),
                    result["sha256"],
                    result["num_samples"],
                    result["stats"],
                )
                stats.append(result["stats"])
                counts["done"] += 1
            if progress:
                progress(counts["done"] + counts["failed"], len(todo) + len(lost))

        index_of = {keys[i]: i for i in todo}
        tasks = (
            GenerateTask(
                key=keys[i],
                index=i,
                scenario_id=info["scenario_id"][i],
                step=int(info["step"][i]),
                file=str(store.scene_file(keys[i]).resolve()),  # absolute: a Ray worker runs in another folder
                cache=str(Path(config.cache).resolve()),
                split=config.split,
                checkpoint=str(checkpoint.resolve()),
                goals=anchors.goals,
                guidance=config.guidance,
                seed=config.seed,
                device=config.device,
            )
            for i in todo
        )
        run_tasks(generate_worker, tasks, workers, ray_address, on_result)
        means = {k: float(np.mean([s[k] for s in stats])) for k in stats[0]} if stats else {}
        return {
            **counts,
            "stats_mean": means,
            "anchor_spread": mean_pairwise_distance(anchors.goals),
            "evaluation_scenarios": len(listed),
        }

"""Running a prefs stage over the stored scenes, in parallel like `gendrive eval`, resumable per scene.

The parent process owns the store: it builds one task per scene (the scene's row, its source scenario's bytes and
the stage's inputs), hands the tasks to a dispatcher (`gendrive.sim.dispatch`: in-process, a local process pool,
or Ray) and writes each result in one transaction as it arrives. Workers never write to the database; they load
the scene (`load_scene`: its file, hash checked, and the scenario, decoded once per process and kept with its
map index for the next scenes of the same recording) and return plain data. A worker's error comes back as the
task's `error` and goes to the store's failures table; the next run retries that scene.
"""

from __future__ import annotations

import hashlib
import traceback
from collections import OrderedDict
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gendrive.data.map_index import MapIndex
from gendrive.data.scenario import Scenario
from gendrive.data.serialize import decode_scenario
from gendrive.features.spec import FeatureConfig
from gendrive.prefs.scene import GeneratedScene
from gendrive.sim.dispatch import make_dispatcher
from gendrive.train.preference_store import PreferenceStore, SceneRow, read_scene_file

#: decoded scenarios (and their map indices) a worker keeps, most recent last
KEEP_SCENARIOS = 4


@dataclass(frozen=True)
class SceneTask:
    """One scene for a worker (picklable).

    Attributes:
        root: the store folder.
        scene: the scene's row.
        scenario: its source scenario's `encode_scenario` bytes.
        config: the store's feature config.
        inputs: what the stage needs besides the scene (pairs to judge, settings).
    """

    root: str
    scene: SceneRow
    scenario: bytes
    config: FeatureConfig
    inputs: dict[str, Any] = field(default_factory=dict)


_SCENARIOS: OrderedDict[str, tuple[Scenario, dict[str, Any]]] = OrderedDict()


def _scenario(task: SceneTask) -> tuple[Scenario, dict[str, Any]]:
    """The task's decoded scenario and its per-process cache (the map index), kept for the next scenes (by the
    hash of its bytes: scenarios of two stores may share an id)."""
    key = hashlib.sha256(task.scenario).hexdigest()
    if key not in _SCENARIOS:
        _SCENARIOS[key] = (decode_scenario(task.scenario), {})
        while len(_SCENARIOS) > KEEP_SCENARIOS:
            _SCENARIOS.popitem(last=False)
    _SCENARIOS.move_to_end(key)
    return _SCENARIOS[key]


def load_scene(task: SceneTask) -> GeneratedScene:
    """The task's scene: its arrays (hash checked) and its decoded source scenario."""
    arrays = read_scene_file(Path(task.root) / task.scene.file, task.scene.sha256)
    scenario, _ = _scenario(task)
    s = task.scene
    return GeneratedScene(s.scene_id, s.key, s.step, scenario, arrays, task.config)


def map_index(task: SceneTask) -> MapIndex:
    """The map index of the task's scenario, built once per scenario in this process."""
    scenario, cache = _scenario(task)
    if "map_index" not in cache:
        cache["map_index"] = MapIndex.build(scenario.map)
    return cache["map_index"]


def error_text(exc: BaseException) -> str:
    """`Type: message` plus where it was raised, for the failures table."""
    where = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
    place = f" ({Path(where.filename).name}:{where.lineno})" if where else ""
    return f"{type(exc).__name__}: {exc}{place}"


def scene_tasks(
    store: PreferenceStore, scenes: Iterable[SceneRow], inputs: Callable[[SceneRow], dict]
) -> Iterator[SceneTask]:
    """Tasks of `scenes`, read from the store as the dispatcher asks for them (scenario bytes are not all held)."""
    for scene in scenes:
        payload = store.scenario_payload(scene.scenario_id)
        # the root absolute: a Ray worker runs in the cluster's folder, not in this process's
        yield SceneTask(str(store.root.resolve()), scene, payload, store.feature_config, inputs(scene))


def run_tasks(
    fn: Callable[[Any], dict[str, Any]],
    tasks: Iterable[Any],
    workers: int,
    ray_address: str | None,
    on_result: Callable[[dict[str, Any]], None],
) -> None:
    """Map `fn` over `tasks` (lazily) on `make_dispatcher(workers, ray_address)`; `on_result` gets each result in
    this process as it arrives."""
    for _, result in make_dispatcher(workers, ray_address).map_unordered(fn, tasks):
        on_result(result)

"""`gendrive train ddpo --reward rules`: the rule judge's score of each generated scene as the DDPO reward.

Each of a step's C contexts becomes a `gendrive.prefs.scene.GeneratedScene` (its cached sample, the S generated
futures and the sample's source scenario, found through the cache's manifest as the PDM reward finds it,
`gendrive.sim.rewards.ScenarioStore`), and its S samples are scored together by `gendrive.prefs.judges
.rules_scores`, the `rules` judge's score: nuPlan's closed-loop metrics (at-fault collisions, drivable area,
driving direction, progress, TTC, speed limit, comfort) on each sample as a simulation of the recording,
combined as the closed-loop score. A scene that drives into another agent or off the road scores 0 (the
multiplicative metrics).

The reward lives here, above `gendrive.sim`, because the scoring is the judge's; `register` adds it to the
rewards `gendrive.sim.rewards.reward_from_name` knows (the CLI calls it), so the training loop never imports it.

Cost: the map index and the decoded scenario of the last `capacity` scenarios are kept (a cache holds several steps
of each scenario); the metrics score one sample at a time (about 30 ms per sample on this project's 2-core CPU).
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
import torch
from torch import Tensor

from gendrive.data.map_index import MapIndex
from gendrive.data.scenario import Scenario
from gendrive.features.dataset import CachedSamples
from gendrive.models.generator import Generation
from gendrive.prefs.generate import scene_key
from gendrive.prefs.judges import RulesJudge, rules_scores
from gendrive.prefs.scene import GeneratedScene
from gendrive.sim.rewards import RewardContext, ScenarioStore, register_reward
from gendrive.train.ddpo import SAMPLE_INDEX
from gendrive.train.preference_store import scene_arrays

#: the reward's name (`--reward rules`), the judge's
NAME = RulesJudge.name


class RulesReward:
    """The `rules` judge's score of every generated scene (module docstring).

    Args:
        samples: the cache split the contexts come from.
        store: their source scenarios.
        capacity: scenarios (with their map index) kept.
    """

    def __init__(self, samples: CachedSamples, store: ScenarioStore, capacity: int = 32) -> None:
        self.samples, self.store, self.capacity = samples, store, capacity
        self._scenarios: OrderedDict[str, tuple[Scenario, MapIndex]] = OrderedDict()

    @classmethod
    def from_context(cls, context: RewardContext) -> RulesReward:
        return cls(context.samples, ScenarioStore(context.samples, context.scenarios))

    def _scenario(self, scenario_id: str) -> tuple[Scenario, MapIndex]:
        """The scenario and its map index (the last `capacity` kept)."""
        if scenario_id in self._scenarios:
            self._scenarios.move_to_end(scenario_id)
            return self._scenarios[scenario_id]
        scenario = self.store.get(scenario_id)
        self._scenarios[scenario_id] = (scenario, MapIndex.build(scenario.map))
        if len(self._scenarios) > self.capacity:
            self._scenarios.popitem(last=False)
        return self._scenarios[scenario_id]

    def scene(self, batch: dict[str, Tensor], scenes: Generation, row: int) -> tuple[GeneratedScene, MapIndex]:
        """Context `row` of the batch and its S generated futures as a `GeneratedScene`, with its map index."""
        index = int(batch[SAMPLE_INDEX][row])
        info = self.samples.sample_info(index)
        scenario, map_index = self._scenario(info["scenario_id"])
        arrays = scene_arrays({k: v[row].cpu().numpy() for k, v in batch.items() if k != SAMPLE_INDEX}, scenes, row)
        step = int(info["step"])
        key = scene_key(info["scenario_id"], step)
        return GeneratedScene(index, key, step, scenario, arrays, self.samples.config), map_index

    def __call__(self, batch: dict[str, Tensor], scenes: Generation) -> Tensor:
        """(C, S) the rules score of each generated scene, in [0, 1]."""
        S = scenes.states.shape[1]
        rows = []
        for row in range(scenes.states.shape[0]):
            scene, map_index = self.scene(batch, scenes, row)
            rows.append(rules_scores(scene, np.arange(S), map_index)[0])
        return torch.from_numpy(np.stack(rows)).float()


def register() -> None:
    """Make `gendrive train ddpo --reward rules` use `RulesReward`."""
    register_reward(NAME, RulesReward.from_context)

"""Rewards of DDPO fine-tuning by name (`gendrive train ddpo --reward NAME`): generated scenes -> (C, S) rewards.

`reward_from_name(name, context)` returns a `gendrive.train.ddpo.RewardFn`, (batch, scenes) -> (C, S):

* `pdm` (`PDMReward`, paper Table I "PDM fine-tuned"): the PDM score of each generated ego plan, computed exactly as
  the planner's `select=pdm` scores its S plans (`gendrive.planning.plan_selection`): the plan (the dynamics
  model's 0.1 s ego rollout) becomes a rear-axle trajectory in the global frame (`ego_plans_to_trajectories`),
  is tracked for 4 s from the logged ego state by PDM-Closed's LQR tracker and bicycle model and scored by
  `gendrive.planning.pdm.PlanScorer` against the other agents moving on at constant velocity, on the scenario's
  map and route. A cached sample holds the map only as ego-frame polylines, not the drivable area, lanes and
  roadblocks PDM needs, so the reward reads the sample's source scenario: the cache's manifest keeps, per
  sample, the scenario id, step and frame, and the source dataset's path (`ScenarioStore`). The ego is the
  logged ego at that step with the simulator's vehicle geometry (nuPlan's Pacifica, `initial_ego_state`), so
  the reward is the score the planner's selection would give these plans there;
* `zero` (`zero_reward`, a control, not in the paper): 0 for every scene, so every advantage is 0 and DDPO trains
  the regulariser α · SmoothL1(x̂_0 - x) of Eq. (5) alone; what `pdm` or a learned reward gains beyond it is the
  reward's share of a fine-tuning gain;
* a name added with `register_reward`: `rules`, the rule judge's score, registered from the prefs layer above
  (`gendrive.prefs.rules_reward.register`, called by the CLI);
* a run or checkpoint directory or `pretrained:NAME`: a learned scene evaluator (§III-B), `learned_reward`.

Cost: the map is indexed once per scenario (`MapIndex`, 0.1-0.2 s for a WOMD map); the scorers of the last
`capacity` scenarios are kept, so contexts of the same scenario (a cache holds several steps of each) reuse it.
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from gendrive.control import VehicleParameters, pacifica
from gendrive.control.state import stack_states
from gendrive.data import ReadError, read_scenarios
from gendrive.data.scenario import Scenario
from gendrive.data.shards import dataset_shards, is_dataset_dir, read_shard, read_shard_index
from gendrive.features.dataset import CachedSamples
from gendrive.features.spec import FutureFeature
from gendrive.models.dynamics import state_from_history
from gendrive.models.evaluator import SceneEvaluator, check_generator, generator_config
from gendrive.models.generator import Generation
from gendrive.models.hub import is_pretrained
from gendrive.planning.base import PlannerInput
from gendrive.planning.ego_plans import check_plan_start, ego_plans_to_trajectories
from gendrive.planning.pdm.config import PDMConfig
from gendrive.planning.pdm.plan_scorer import PlanScorer
from gendrive.sim.simulator import initial_ego_state
from gendrive.train.checkpoint import resolve_checkpoint
from gendrive.train.ddpo import SAMPLE_INDEX, RewardFn


@dataclass(frozen=True, eq=False)
class RewardContext:
    """What a reward may need besides the scenes.

    Attributes:
        samples: the cache split the contexts come from (`sample_info`: scenario id, step, frame of each).
        scenarios: where the source scenarios are, when not at the path the cache's manifest records.
        device: the device the generator runs on (for learned rewards).
        generator: the generator's run or checkpoint, to check a learned evaluator against (None: not checked).
    """

    samples: CachedSamples
    scenarios: str | None = None
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    generator: str | None = None


#: builds a reward from its context
RewardFactory = Callable[[RewardContext], RewardFn]


class ScenarioStore:
    """The source scenarios of a sample cache, by id.

    A converted dataset (`gendrive data convert`) is indexed by its shards' id columns and each scenario decoded
    when asked for; raw inputs are read once (with the reader options the cache was built with), keeping the
    scenarios the cache split samples.

    Args:
        samples: the cache split.
        source: overrides the source path saved in the cache's manifest.

    Raises:
        ReadError: the source is gone.
    """

    def __init__(self, samples: CachedSamples, source: str | Path | None = None) -> None:
        manifest = samples.manifest
        self.source = Path(source or manifest["source"]["path"])
        if not self.source.exists():
            raise ReadError(self.source, "the cache's source scenarios are not there; give their path (--scenarios)")
        self._rows: dict[str, tuple[Path, int]] = {}
        self._read: dict[str, Scenario] = {}
        if is_dataset_dir(self.source):
            for shard in dataset_shards(self.source):
                for row, entry in enumerate(read_shard_index(shard)):
                    self._rows[entry["scenario_id"]] = (shard, row)
        else:
            wanted = set(manifest["samples"][samples.split]["scenario_id"])
            options = manifest["options"].get("source_options") or None
            for scenario in read_scenarios(self.source, on_error=lambda _: None, source_options=options):
                if scenario.scenario_id in wanted:
                    self._read[scenario.scenario_id] = scenario

    def get(self, scenario_id: str) -> Scenario:
        """The scenario `scenario_id`.

        Raises:
            ReadError: it is not in the source (or its row does not decode).
        """
        if scenario_id in self._read:
            return self._read[scenario_id]
        if scenario_id not in self._rows:
            raise ReadError(self.source, f"no scenario {scenario_id!r}: not the source the cache was built from?")
        shard, row = self._rows[scenario_id]
        found = next(read_shard(shard, row, row + 1), None)
        if found is None:
            raise ReadError(shard, f"row {row} (scenario {scenario_id!r}) does not decode")
        return found


class PDMReward:
    """The PDM score of each generated ego plan (see the module docstring).

    Args:
        samples: the cache split the contexts come from.
        store: their source scenarios.
        config: PDM settings (tuplan_garage's by default).
        vehicle: the ego's geometry (the simulator's default, nuPlan's Pacifica).
        capacity: scenarios whose map index is kept.
    """

    def __init__(
        self,
        samples: CachedSamples,
        store: ScenarioStore,
        config: PDMConfig | None = None,
        vehicle: VehicleParameters | None = None,
        capacity: int = 32,
    ) -> None:
        self.samples, self.store = samples, store
        self.config, self.vehicle, self.capacity = config or PDMConfig(), vehicle or pacifica(), capacity
        features = samples.config
        self.horizon_s = features.future_steps * features.future_interval
        self._scorers: OrderedDict[str, tuple[Scenario, PlanScorer]] = OrderedDict()

    @classmethod
    def from_context(cls, context: RewardContext) -> PDMReward:
        return cls(context.samples, ScenarioStore(context.samples, context.scenarios))

    def _scorer(self, scenario_id: str) -> tuple[Scenario, PlanScorer]:
        """The scenario and a scorer with its map indexed (the last `capacity` kept)."""
        if scenario_id in self._scorers:
            self._scorers.move_to_end(scenario_id)
            return self._scorers[scenario_id]
        scenario = self.store.get(scenario_id)
        scorer = PlanScorer(self.config, user="the DDPO PDM reward")
        scorer.initialize(scenario)
        self._scorers[scenario_id] = (scenario, scorer)
        if len(self._scorers) > self.capacity:
            self._scorers.popitem(last=False)
        return scenario, scorer

    def score_sample(self, index: int, ego_dense: np.ndarray, start_speed: float) -> np.ndarray:
        """PDM scores of the S ego plans generated from cached sample `index`.

        Args:
            index: the sample's index in the cache split.
            ego_dense: (S, T, 4) the ego plans at every integration step, ego frame.
            start_speed: the ego's speed at the sample step [m/s].

        Returns:
            (S,) scores in [0, 1].
        """
        info = self.samples.sample_info(index)
        scenario, scorer = self._scorer(info["scenario_id"])
        now_scenario = dataclasses.replace(scenario, current_index=int(info["step"]))
        ego = initial_ego_state(now_scenario, self.vehicle)
        now = ego.time_s
        dt = self.horizon_s / ego_dense.shape[1]
        plans = ego_plans_to_trajectories(ego_dense, start_speed, np.asarray(info["frame"]), now, dt, ego)
        check_plan_start(plans, ego, now)
        # each sample is scored on its own: no centreline or collision memory from another step of the scenario
        scorer.centerline.reset()
        scorer.observer.reset()
        planner_input = PlannerInput(now_scenario, ego, stack_states([ego]), now_scenario.current_index, now)
        _, scores = scorer.score(scorer.observe(planner_input), plans)
        return scores.total

    def __call__(self, batch: dict[str, Tensor], scenes: Generation) -> Tensor:
        dense = scenes.ego_dense.float().cpu().numpy()  # (C, S, T, 4)
        speed = state_from_history(batch["agents"][:, :1].float())[:, 0, FutureFeature.SPEED].cpu().numpy()
        rows = batch[SAMPLE_INDEX].tolist()
        scores = [self.score_sample(row, dense[b], float(speed[b])) for b, row in enumerate(rows)]
        return torch.from_numpy(np.stack(scores)).float()


def learned_reward(checkpoint: str, context: RewardContext) -> RewardFn:
    """The learned scene evaluator's score R(𝒮) of every generated scene (§III-B, `gendrive.models.evaluator`),
    all C x S scenes of a step in one forward pass.

    Args:
        checkpoint: the evaluator's `gendrive train reward` run, checkpoint or `pretrained:NAME`.
        context: `generator`, when given, is checked against the generator config the evaluator was trained for.

    Raises:
        ReadError: no evaluator there; ValueError: an evaluator trained for another generator config.
    """
    path = resolve_checkpoint(checkpoint)
    if context.generator:
        check_generator(path, generator_config(resolve_checkpoint(context.generator)))
    evaluator = SceneEvaluator.from_pretrained(path, device=context.device).eval()

    def reward(batch: dict[str, Tensor], scenes: Generation) -> Tensor:
        with torch.no_grad():
            return evaluator(batch, scenes.states).score.float().cpu()

    return reward


def zero_reward(context: RewardContext) -> RewardFn:
    """The control reward `zero`: 0 for every one of the C x S scenes (the normalised advantages are then 0, and
    only Eq. (5)'s regulariser moves the denoiser)."""

    def reward(batch: dict[str, Tensor], scenes: Generation) -> Tensor:
        return torch.zeros(scenes.states.shape[:2])

    return reward


REWARDS: dict[str, RewardFactory] = {"pdm": PDMReward.from_context, "zero": zero_reward}


def register_reward(name: str, factory: RewardFactory) -> None:
    """Make `--reward NAME` build its reward with `factory` (e.g. the rule judge as `rules`)."""
    REWARDS[name] = factory


def reward_from_name(name: str, context: RewardContext) -> RewardFn:
    """The reward `name`: a registered one (`pdm`, ...), or a learned evaluator's run, checkpoint or
    `pretrained:NAME`.

    Raises:
        ValueError: an unknown name (the message lists the registered ones).
    """
    if name in REWARDS:
        return REWARDS[name](context)
    if is_pretrained(name) or Path(name).is_dir():
        return learned_reward(name, context)
    raise ValueError(
        f"unknown reward {name!r}: one of {', '.join(sorted(REWARDS))}, or a scene evaluator's run or checkpoint"
    )

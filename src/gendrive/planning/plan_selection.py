"""Stage 5 of Gen-Drive planning: choose one of the S generated ego plans.

Rules, by name (`make_selector`):

* `pdm`: the PDM score (paper Table I, "Gen-Drive (Multiple + PDM)"): each ego plan is tracked from the ego's state
  for 4 s by the controller PDM-Closed simulates its proposals with (LQR tracker, bicycle model) and scored by
  PDM-Closed's scorer against the other agents moving on at constant velocity (`gendrive.planning.pdm.PlanScorer`);
  the best is chosen, the first on ties.
* `medoid`: the consensus plan, needing no map: the plan with the smallest summed distance to the other plans
  (mean over time of the distance between rear axles at equal times); its score is minus that sum.
* `learned`: the learned scene evaluator (paper Table I, "Gen-Drive (Multiple + Learned)", §III-B,
  `gendrive.models.evaluator.SceneEvaluator`) scores the S generated scenes, the context sample and every
  agent's future, in one batched forward; the best score is chosen, the first on ties.

With one sample the rule is not run: the plan is the only one, its score NaN.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from gendrive.control.trajectory import Trajectory
from gendrive.data.scenario import Scenario
from gendrive.models.evaluator import SceneEvaluator
from gendrive.models.generator import autocast_for
from gendrive.planning.base import PlannerInput
from gendrive.planning.pdm.config import PDMConfig
from gendrive.planning.pdm.plan_scorer import PlanScorer


@dataclass(frozen=True)
class Selection:
    """The chosen plan and the score of every plan (higher is better).

    Attributes:
        index: the chosen plan.
        scores: (S,) the rule's score of each plan (NaN when there was nothing to choose).
    """

    index: int
    scores: np.ndarray


@dataclass(frozen=True, eq=False)
class GeneratedScenes:
    """What the generator produced at a planning step, for rules that score whole scenes (`learned`).

    Attributes:
        batch: the model's input sample (keys of `gendrive.features.spec`, batch axis 1), on the model's device.
        states: (1, S, N_a, T_f, 4) the S generated scenes' states, ego frame.
    """

    batch: dict[str, torch.Tensor]
    states: torch.Tensor


class PlanSelector(ABC):
    """Chooses one of S plans; `initialize` once per scenario."""

    name: str = ""

    def initialize(self, scenario: Scenario) -> None:  # noqa: B027  (optional hook)
        """Prepare for a new scenario (its first observation)."""

    @abstractmethod
    def select(
        self, planner_input: PlannerInput, plans: Trajectory, scenes: GeneratedScenes | None = None
    ) -> Selection:
        """Choose among `plans` (arrays (S, T), S >= 2), the ego plans of the generated `scenes` (which rules that
        score scenes need)."""


class PDMSelector(PlanSelector):
    """See the module docstring (`pdm`).

    Args:
        config: PDM settings (tuplan_garage's by default; the scored horizon is `proposal_horizon_s`).
    """

    name = "pdm"

    def __init__(self, config: PDMConfig | None = None) -> None:
        self.scorer = PlanScorer(config, user="Gen-Drive's PDM selection")

    def initialize(self, scenario: Scenario) -> None:
        self.scorer.initialize(scenario)

    def select(
        self, planner_input: PlannerInput, plans: Trajectory, scenes: GeneratedScenes | None = None
    ) -> Selection:
        context = self.scorer.observe(planner_input)
        _, scores = self.scorer.score(context, plans)
        return Selection(scores.best(), scores.total)


class MedoidSelector(PlanSelector):
    """See the module docstring (`medoid`)."""

    name = "medoid"

    def select(
        self, planner_input: PlannerInput, plans: Trajectory, scenes: GeneratedScenes | None = None
    ) -> Selection:
        xy = np.stack([plans.x, plans.y], axis=-1)  # (S, T, 2)
        distance = np.linalg.norm(xy[:, None] - xy[None], axis=-1).mean(axis=-1)  # (S, S)
        total = distance.sum(axis=1)
        return Selection(int(np.argmin(total)), -total)


class LearnedSelector(PlanSelector):
    """See the module docstring (`learned`).

    Args:
        evaluator: the scene evaluator's checkpoint directory (the planner checks it against its generator).
        device: where it runs (the generator's device; bf16 autocast on CUDA).
    """

    name = "learned"

    def __init__(self, evaluator: str | Path, device: torch.device | str = "cpu") -> None:
        self.device = torch.device(device)
        self.evaluator = SceneEvaluator.from_pretrained(evaluator, device=self.device).eval()

    def select(
        self, planner_input: PlannerInput, plans: Trajectory, scenes: GeneratedScenes | None = None
    ) -> Selection:
        if scenes is None:
            raise ValueError("select=learned scores the generated scenes: pass them")
        with torch.inference_mode(), autocast_for(self.device):
            score = self.evaluator(scenes.batch, scenes.states).score[0]  # (S,), every scene in one forward
        scores = score.float().cpu().numpy().astype(np.float64)
        return Selection(int(np.argmax(scores)), scores)


SELECTORS = {"pdm": PDMSelector, "medoid": MedoidSelector, "learned": LearnedSelector}


def make_selector(name: str, evaluator: str | Path | None = None, device: torch.device | str = "cpu") -> PlanSelector:
    """A new selector by rule name (`pdm`, `medoid` or `learned`); `learned` takes the scene evaluator's
    checkpoint directory and the device it runs on, the other rules take no evaluator.

    Raises:
        ValueError: an unknown rule, `learned` without an evaluator, or an evaluator for another rule.
    """
    check_rule(name, evaluator)
    if evaluator is not None:
        return LearnedSelector(evaluator, device)
    return SELECTORS[name]()


def check_rule(name: str, evaluator: str | Path | None = None) -> None:
    """Raise `ValueError` for an unknown rule, `learned` without an evaluator, or an evaluator for another rule."""
    if name not in SELECTORS:
        raise ValueError(f"unknown plan selection rule {name!r}; choose one of {sorted(SELECTORS)}")
    if (evaluator is not None) != (name == LearnedSelector.name):
        raise ValueError("a scene evaluator (evaluator=RUN) goes with select=learned, and select=learned needs one")

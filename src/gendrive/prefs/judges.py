"""Judges of pairs of generated scenes, one interface, chosen by name (`make_judge`).

A judge answers `judge(pairs) -> labels`: for each `PairToJudge` (the pair's row and its scene), one
`gendrive.train.preference_store.Label`: 'A', 'B', 'tie', or 'failed' with a reason (never a guess). A judge
is built once per worker process with its options (`make_judge(name, **options)`) and may be handed pairs of
several scenes at once. New judges (a VLM, people) subclass `Judge` and `register_judge` themselves; those in
modules of their own are listed in `JUDGE_MODULES` (`vlm`: `gendrive.prefs.vlm`), imported on first use; people
(`human`) label on the page of `gendrive prefs label`, and asking for them here says so (`PEOPLE_JUDGES`).

Two judges score each side of a pair on its own and compare the scores (`ScoreJudge`: each sample a pair refers to
is scored once per call; |score A - score B| <= `tie_margin` is a tie):

* `rules`: nuPlan's closed-loop metrics on the generated scene itself (`gendrive.prefs.scene.GeneratedScene
  .history`: the generated ego as the simulated ego, the generated agents as the other agents, 5 s from t):
  at-fault collisions, drivable area, driving direction, making progress, progress along the expert's route, TTC,
  speed limit and comfort (`gendrive.sim.metrics`, the same kernels as `gendrive eval`), combined as the
  closed-loop score is (`scenario_score`: the product of the multipliers times the 5/5/4/2 weighted mean);
* `pdm`: PDM-Closed's scorer on the two ego plans (`gendrive.planning.pdm.PlanScorer`, as the "Multiple + PDM"
  selection scores plans): each plan tracked for 4 s from the logged ego at t, scored against the agents of the
  recording moving on at constant velocity.

Tie margins (0.05 by default) are ours; the paper does not define ties.
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gendrive.data.scenario import Scenario
from gendrive.planning.pdm.plan_scorer import PlanScorer
from gendrive.prefs.jobs import error_text
from gendrive.prefs.scene import GeneratedScene
from gendrive.sim.metrics import CLS_METRICS, MapIndex, MetricContext, run_metrics, scenario_score
from gendrive.train.preference_store import Label, PairRow


@dataclass(frozen=True, eq=False)
class PairToJudge:
    """One pair to judge: its row (`a`, `b` index the scene's samples) and its scene."""

    pair: PairRow
    scene: GeneratedScene


class Judge(ABC):
    """Labels pairs of generated scenes (module docstring)."""

    #: registry name, also the `judge` column of its labels
    name: str = ""

    def settings(self) -> dict[str, Any]:
        """The options that change its labels (saved in the store: one labeller's labels share them)."""
        return {}

    @abstractmethod
    def judge(self, pairs: Sequence[PairToJudge]) -> list[Label]:
        """One label per pair, in order."""


class ScoreJudge(Judge):
    """A judge that scores each side on its own (higher is better) and compares (module docstring).

    Args:
        tie_margin: score differences up to this are ties.
    """

    def __init__(self, tie_margin: float = 0.05) -> None:
        if tie_margin < 0:
            raise ValueError(f"tie_margin must be >= 0, got {tie_margin}")
        self.tie_margin = float(tie_margin)

    def settings(self) -> dict[str, Any]:
        return {"tie_margin": self.tie_margin}

    @abstractmethod
    def score_samples(self, scene: GeneratedScene, samples: np.ndarray) -> tuple[np.ndarray, list[dict]]:
        """Scores (len(samples),) of some of a scene's samples, and what each score is made of."""

    def judge(self, pairs: Sequence[PairToJudge]) -> list[Label]:
        labels: dict[int, Label] = {}
        scenes: dict[int, list[PairToJudge]] = {}
        for p in pairs:
            scenes.setdefault(p.scene.scene_id, []).append(p)
        for group in scenes.values():
            scene = group[0].scene
            a = np.array([p.pair.a for p in group])
            b = np.array([p.pair.b for p in group])
            samples = np.unique(np.concatenate([a, b]))
            try:
                scores, details = self.score_samples(scene, samples)
            except Exception as exc:
                for p in group:
                    labels[p.pair.pair_id] = Label(p.pair.pair_id, "failed", f"{self.name}: {error_text(exc)}")
                continue
            where = {int(s): i for i, s in enumerate(samples)}
            ia, ib = np.array([where[int(i)] for i in a]), np.array([where[int(i)] for i in b])
            diff = scores[ia] - scores[ib]
            verdict = np.where(diff > self.tie_margin, "A", np.where(diff < -self.tie_margin, "B", "tie"))
            for p, v, i, j in zip(group, verdict, ia, ib, strict=True):
                info = {"score_a": float(scores[i]), "score_b": float(scores[j]), "a": details[i], "b": details[j]}
                labels[p.pair.pair_id] = Label(p.pair.pair_id, str(v), "", info)
        return [labels[p.pair.pair_id] for p in pairs]


def rules_scores(scene: GeneratedScene, samples: np.ndarray, index: MapIndex) -> tuple[np.ndarray, list[dict]]:
    """The `rules` score of some of a scene's samples: nuPlan's CLS metrics of each sample as a simulation of the
    recording, combined as the closed-loop score (module docstring; also the DDPO reward `rules`).

    Args:
        scene: the generated scene.
        samples: (n,) which of its S samples.
        index: the map index of the scene's recording.

    Returns:
        (n,) scores in [0, 1], and each sample's metric scores.
    """
    scores, details = [], []
    for j in samples:  # the metrics score one simulated scenario at a time
        results = run_metrics(MetricContext(scene.history(int(j)), index), list(CLS_METRICS))
        metric_scores = {name: r.score for name, r in results.items()}
        scores.append(scenario_score(metric_scores))
        details.append(metric_scores)
    return np.asarray(scores, dtype=np.float64), details


class RulesJudge(ScoreJudge):
    """`rules` (module docstring)."""

    name = "rules"

    def __init__(self, tie_margin: float = 0.05) -> None:
        super().__init__(tie_margin)
        self._index: tuple[Scenario, MapIndex] | None = None

    def _map_index(self, scene: GeneratedScene) -> MapIndex:
        """The map index of the scene's recording, kept for the next scene of the same one."""
        if self._index is None or self._index[0] is not scene.scenario:
            self._index = (scene.scenario, MapIndex.build(scene.scenario.map))
        return self._index[1]

    def score_samples(self, scene: GeneratedScene, samples: np.ndarray) -> tuple[np.ndarray, list[dict]]:
        return rules_scores(scene, samples, self._map_index(scene))


class PDMJudge(ScoreJudge):
    """`pdm` (module docstring)."""

    name = "pdm"

    def __init__(self, tie_margin: float = 0.05) -> None:
        super().__init__(tie_margin)
        self.scorer = PlanScorer(user="the pdm judge")

    def score_samples(self, scene: GeneratedScene, samples: np.ndarray) -> tuple[np.ndarray, list[dict]]:
        self.scorer.initialize(scene.scenario)
        context = self.scorer.observe(scene.planner_input())
        _, scores = self.scorer.score(context, scene.plans())  # all S plans in one batch
        parts = ("no_collision", "drivable_area", "driving_direction", "progress", "ttc", "comfort")
        details = [{name: float(getattr(scores, name)[j]) for name in parts} for j in samples]
        return scores.total[samples].astype(np.float64), details


JUDGES: dict[str, type[Judge]] = {"rules": RulesJudge, "pdm": PDMJudge}
#: judges in modules of their own (heavier imports), imported when first asked for by name
JUDGE_MODULES = {"vlm": "gendrive.prefs.vlm"}
#: judges that are people, not code: where their labels come from (they go to the store as this judge's labels)
PEOPLE_JUDGES = {"human": "`gendrive prefs label STORE --labeller NAME` (the page of `gendrive.prefs.label_server`)"}


def register_judge(judge: type[Judge]) -> type[Judge]:
    """Add a judge class to the registry under its `name` (rejects empty and duplicate names)."""
    if not judge.name or judge.name in JUDGES:
        raise ValueError(f"judge name {judge.name!r} is empty or already registered")
    JUDGES[judge.name] = judge
    return judge


def make_judge(name: str, **options: Any) -> Judge:
    """A new judge by name with its options (e.g. `tie_margin`).

    Raises:
        ValueError: an unknown name, or an option the judge does not take.
    """
    if name in PEOPLE_JUDGES:
        raise ValueError(
            f"judge {name!r} is people labelling pairs on a web page, not a program: run {PEOPLE_JUDGES[name]}; "
            f"their labels are then in the store as judge {name!r} (`gendrive prefs info`, `gendrive train reward "
            f"--judge {name}`)"
        )
    if name not in JUDGES and name in JUDGE_MODULES:
        importlib.import_module(JUDGE_MODULES[name])  # registers itself
    if name not in JUDGES:
        known = sorted({*JUDGES, *JUDGE_MODULES, *PEOPLE_JUDGES})
        raise ValueError(f"unknown judge {name!r}; choose one of {', '.join(known)}")
    try:
        return JUDGES[name](**options)
    except TypeError as exc:
        raise ValueError(f"judge {name!r} does not take these options {sorted(options)}: {exc}") from exc

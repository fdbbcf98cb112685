"""Judges: a generated sample as a simulation of the recording, the rules and PDM judges prefer the safe sample,
ties within the margin, failures labelled with a reason, the registry."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gendrive.prefs import judges
from gendrive.prefs.judges import Judge, PairToJudge, make_judge, register_judge
from gendrive.train.preference_store import PairRow

from .scenes import BRAKES, HITS, LEAVES_ROAD, stopped_car_scene


def pair(pair_id: int, a: int, b: int) -> PairRow:
    return PairRow(pair_id, 1, a, b, 3.0, False, False, False, False, "judge", None)


def test_a_sample_is_a_simulation_from_the_logged_ego():
    scene = stopped_car_scene()
    history = scene.history(HITS)
    s = history.scenario
    assert history.steps[0] == scene.step and len(history.steps) == 51
    assert s.num_agents == 3 and s.current_index == scene.step and s.ego_index == 0
    assert np.allclose([history.ego.center_x[0], history.ego.center_y[0]], scene.frame[:2], atol=1e-3)
    assert s.agents.valid[1:, scene.step :].all() and not s.agents.valid[1:, : scene.step].any()
    np.testing.assert_allclose(sorted(s.agents.x[1:, -1]), [80.0, 100.0], atol=1e-3)  # stopped; 8 m/s for 5 s
    np.testing.assert_allclose(history.ego.center_x[-1] - history.ego.center_x[0], 40.0, atol=0.1)
    np.testing.assert_allclose(s.agents.x[0], scene.scenario.agents.x[0, : s.num_steps])  # the expert stays


@pytest.mark.parametrize("name", ["rules", "pdm"])
def test_the_judges_prefer_the_safe_sample(name):
    scene = stopped_car_scene()
    judge = make_judge(name, tie_margin=0.05)
    pairs = [pair(1, BRAKES, HITS), pair(2, HITS, BRAKES), pair(3, BRAKES, LEAVES_ROAD), pair(4, HITS, HITS)]
    labels = judge.judge([PairToJudge(p, scene) for p in pairs])
    assert [x.pair_id for x in labels] == [1, 2, 3, 4]
    assert [x.label for x in labels] == ["A", "B", "A", "tie"]
    assert labels[0].details["score_a"] > labels[0].details["score_b"] + 0.05
    if name == "rules":
        assert labels[0].details["b"]["no_ego_at_fault_collisions"] == 0.0
        assert labels[2].details["b"]["drivable_area_compliance"] == 0.0
    else:
        assert labels[0].details["b"]["no_collision"] == 0.0


def test_a_pair_the_judge_cannot_score_is_failed_with_a_reason():
    scene = stopped_car_scene()
    broken = replace(scene, scenario=replace(scene.scenario, dt=0.2))  # steps no longer match the dynamics
    labels = make_judge("rules").judge([PairToJudge(pair(1, BRAKES, HITS), broken)])
    assert labels[0].label == "failed" and "0.2 s" in labels[0].reason and labels[0].reason.startswith("rules:")


def test_judges_are_chosen_by_name(monkeypatch):
    monkeypatch.setattr(judges, "JUDGES", dict(judges.JUDGES))  # the registration below stays in this test
    with pytest.raises(ValueError, match="unknown judge 'gpt'; choose one of human, pdm, rules"):
        make_judge("gpt")
    with pytest.raises(ValueError, match=r"judge 'human' is people .* run `gendrive prefs label STORE"):
        make_judge("human")
    with pytest.raises(ValueError, match="does not take these options"):
        make_judge("rules", temperature=0.0)

    class Coin(Judge):
        name = "coin-test"

        def judge(self, pairs):
            raise NotImplementedError

    register_judge(Coin)
    assert isinstance(make_judge("coin-test"), Coin)
    with pytest.raises(ValueError, match="already registered"):
        register_judge(Coin)

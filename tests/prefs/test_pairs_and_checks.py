"""Pairs and filters: the collision and off-road checks flag the failing samples, pairs are drawn distinct and
seeded, and the filter steps decide in the paper's order."""

from __future__ import annotations

import numpy as np

from gendrive.data.map_index import MapIndex
from gendrive.features.frames import to_global
from gendrive.prefs.checks import ego_collides, ego_off_road
from gendrive.prefs.pairs import decide, draw_pairs, pair_rng, plan_discrepancy

from .scenes import BRAKES, HITS, LEAVES_ROAD, stopped_car_scene


def test_collision_and_off_road_flag_the_failing_samples():
    scene = stopped_car_scene()
    index = MapIndex.build(scene.scenario.map)
    collides = ego_collides(scene)
    off_road = ego_off_road(scene, index)
    assert collides.tolist() == [False, True, False]
    assert off_road.tolist() == [False, False, True]
    end = to_global(scene.states[:, 0, -1, :2], scene.frame)
    assert end[HITS, 0] > 80 and end[BRAKES, 0] < 72 and end[LEAVES_ROAD, 1] < -3  # the scene is what it says


def test_an_agent_overlapping_the_ego_at_t_is_no_collision():
    scene = stopped_car_scene()
    arrays = dict(scene.arrays)
    agents = arrays["context.agents"].copy()
    agents[1:3, -1, :2] = agents[0, -1, :2] + [2.0, 0.5]  # both cars' boxes overlap the ego's at t
    arrays["context.agents"] = agents
    states = arrays["states"].copy()
    states[:, 1:3, :, :2] = states[:, :1, :, :2] + [2.0, 0.5]  # and keep overlapping it
    arrays["states"] = states
    moved = type(scene)(scene.scene_id, scene.key, scene.step, scene.scenario, arrays, scene.config)
    assert not ego_collides(moved).any()


def test_pairs_are_distinct_seeded_and_sides_shuffled():
    a, b = draw_pairs(32, 50, pair_rng(0, "scene@20"))
    assert len(a) == 50 and np.all(a != b)
    assert len({(min(x, y), max(x, y)) for x, y in zip(a, b, strict=True)}) == 50
    assert 10 < np.sum(a < b) < 40  # sides swapped about half the time
    again = draw_pairs(32, 50, pair_rng(0, "scene@20"))
    assert np.array_equal(a, again[0]) and np.array_equal(b, again[1])
    other = draw_pairs(32, 50, pair_rng(0, "scene@30"))
    assert not np.array_equal(a, other[0])
    a, b = draw_pairs(4, 50, pair_rng(1, "x"))  # fewer than asked exist: all 6
    assert len(a) == 6


def test_plan_discrepancy_is_the_mean_distance_of_the_ego_plans():
    states = np.zeros((2, 3, 4, 4))
    states[1, 0, :, 1] = [1.0, 2.0, 3.0, 4.0]
    states[1, 1:, :, :2] = 100.0  # other agents do not count
    assert plan_discrepancy(states, np.array([0]), np.array([1])).tolist() == [2.5]


def test_filters_decide_in_the_paper_order():
    #             sample: 0 ok, 1 collides, 2 off road, 3 both, 4 ok
    collides = np.array([False, True, False, True, False])
    off_road = np.array([False, False, True, True, False])
    a = np.array([0, 1, 0, 1, 2, 0, 3])
    b = np.array([4, 0, 2, 2, 0, 1, 3])
    discrepancy = np.array([5.0, 5.0, 5.0, 5.0, 5.0, 0.5, 5.0])
    decided_by, label = decide(discrepancy, collides, off_road, a, b, min_discrepancy=1.0)
    assert decided_by.tolist() == [
        "judge",
        "collision",
        "off_road",
        "both_failed",
        "off_road",
        "discrepancy",
        "both_failed",
    ]
    assert label.tolist() == [None, "B", "A", None, "B", None, None]

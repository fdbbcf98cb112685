"""Route polylines along the lanes the ego drives (`route_order="driven"`), and the older lane-by-lane order."""

from __future__ import annotations

from dataclasses import asdict, replace

import numpy as np
import pytest

from gendrive.data import Route, RouteSource
from gendrive.features import SMALL, FeatureConfig, MapFeature, SampleBuilder
from gendrive.features.route import route_ahead, route_pieces
from gendrive.testing import AgentSpec, four_way_intersection, intersection_scene, make_scenario

JUNCTION = four_way_intersection()
INC, OUT = JUNCTION.incoming, JUNCTION.outgoing
R4 = replace(SMALL, num_route_polylines=4)


def whole_edge_left_turn():
    """`intersection_scene` (the ego turning left from the west arm's inner lane) with a SUMO-like route: every
    lane of each edge, the neighbour lane of the approach listed after the ego's."""
    lanes = [INC[0, 0], INC[0, 1], JUNCTION.left[0], OUT[3, 0], OUT[3, 1]]
    scene = intersection_scene()
    return replace(scene, route=Route(lane_indices=lanes, source=int(RouteSource.MISSION)))


def route_of(sample):
    """(K, N_p, 3) the valid route pieces of a sample."""
    return sample["route_points"][sample["route_valid"].any(axis=1)]


def lanes_of(builder, step):
    """The lane of each route piece of the sample at `step`."""
    return builder.map.lane[builder.route.select(builder.build(step)["frame"][None])[0]].tolist()


def test_route_pieces_follow_the_turn_the_ego_drives_and_none_lies_behind_it():
    scene = whole_edge_left_turn()
    builder = SampleBuilder(scene, R4)
    for step in (scene.current_index, scene.current_index + 10):  # 4 m and 1 m before the stop line
        sample = builder.build(step)
        pts = route_of(sample)
        assert len(pts) == 4 and not (pts[:, :, MapFeature.X] < 0).all(axis=1).any()
        np.testing.assert_allclose(pts[1:, 0, :2], pts[:-1, -1, :2], atol=1e-3)  # one polyline, in driving order
        end = sample["future"][0, -1, :2]  # the logged 5 s end point, well into the turn
        assert np.linalg.norm(pts[..., :2].reshape(-1, 2) - end, axis=1).min() < 2.0
    assert lanes_of(builder, scene.current_index) == [INC[0, 0], JUNCTION.left[0], OUT[3, 0], OUT[3, 0]]


def test_the_lanes_order_is_every_route_lane_in_turn_as_before():
    scene = whole_edge_left_turn()
    builder = SampleBuilder(scene, replace(R4, route_order="lanes"))
    sample = builder.build(scene.current_index)
    old = route_ahead(builder.map, route_pieces(builder.map, scene.route.lane_indices), sample["frame"][:2], 4)
    assert lanes_of(builder, scene.current_index) == builder.map.lane[old].tolist()
    assert builder.map.lane[old].tolist() == [INC[0, 0], INC[0, 1], INC[0, 1], INC[0, 1]]
    pts = route_of(sample)
    assert (pts[:, :, MapFeature.X] < 0).all(axis=1).sum() == 2  # the neighbour lane's first pieces, behind
    end = sample["future"][0, -1, :2]
    assert np.linalg.norm(pts[..., :2].reshape(-1, 2) - end, axis=1).min() > 10.0  # the turn is missing


def test_past_the_routes_last_lane_the_straightest_successors_follow():
    ego = AgentSpec(path=JUNCTION.path(INC[0, 1]), path_s=20.0, speed=5.0)
    scene = make_scenario(JUNCTION.map, [ego], route_lanes=[INC[0, 1]])
    driven = SampleBuilder(scene, SMALL)
    assert lanes_of(driven, scene.current_index) == [INC[0, 1]] * 3 + [JUNCTION.straight[0, 1]] + [OUT[2, 1]] * 3
    assert set(lanes_of(SampleBuilder(scene, replace(SMALL, route_order="lanes")), scene.current_index)) == {INC[0, 1]}


def test_off_the_route_the_lanes_order_is_kept():
    ego = AgentSpec(path=JUNCTION.path(INC[0, 1]), path_s=20.0, speed=5.0)
    scene = make_scenario(JUNCTION.map, [ego], route_lanes=[INC[2, 0], JUNCTION.straight[2, 0]])  # another arm
    driven = SampleBuilder(scene, SMALL).build(scene.current_index)
    lanes = SampleBuilder(scene, replace(SMALL, route_order="lanes")).build(scene.current_index)
    assert driven["route_valid"].any()
    for key in ("route_points", "route_valid"):
        np.testing.assert_array_equal(driven[key], lanes[key])


def test_samples_built_in_one_batch_equal_samples_built_one_by_one():
    scene = whole_edge_left_turn()
    builder = SampleBuilder(scene, SMALL)
    steps = builder.valid_steps(0.5)
    for step, sample in zip(steps, builder.build_steps(steps), strict=True):
        for key, value in SampleBuilder(scene, SMALL).build(int(step)).items():
            np.testing.assert_array_equal(sample[key], value, err_msg=key)
    assert builder.build_steps(np.zeros(0, np.int64)) == []


def test_a_saved_config_without_route_order_means_the_lanes_order():
    saved = asdict(SMALL)
    assert FeatureConfig.from_dict(saved) == SMALL and SMALL.route_order == "driven"
    del saved["route_order"]  # caches and checkpoints written before the field existed
    assert FeatureConfig.from_dict(saved) == replace(SMALL, route_order="lanes")
    with pytest.raises(ValueError, match="no field"):
        FeatureConfig.from_dict({**saved, "extra": 1})
    with pytest.raises(ValueError, match="route_order"):
        replace(SMALL, route_order="nearest")

"""Signed distance to oriented road edges (the Waymo sim-agents metric's rule)."""

from __future__ import annotations

import numpy as np
import pytest

from gendrive.geometry.road_edges import RoadEdgeSet


def _edges(*polylines: list[list[float]]) -> RoadEdgeSet:
    points = np.concatenate([np.asarray(p, float) for p in polylines])
    offsets = np.concatenate([[0], np.cumsum([len(p) for p in polylines])])
    return RoadEdgeSet(points, offsets)


def _dense_reference(points: np.ndarray, polylines: list[np.ndarray]) -> np.ndarray:
    """The reference's formulation, open polylines: every point against every segment, nearest one's sign with the
    convexity rule at its ends (written independently of the module, loops allowed: tests only)."""
    out = []
    for p in points:
        best = (np.inf, 0.0)
        for line in polylines:
            d = np.diff(line, axis=0)
            for k in range(len(d)):
                s, v = line[k], d[k]
                t = np.dot(p - s, v) / np.dot(v, v)
                dist = np.linalg.norm(p - s - v * np.clip(t, 0, 1))
                side = np.sign((p - s)[0] * v[1] - (p - s)[1] * v[0])
                if t < 0 and k > 0:
                    u, su = d[k - 1], np.sign((p - line[k - 1])[0] * d[k - 1][1] - (p - line[k - 1])[1] * d[k - 1][0])
                    side = max(side, su) if u[0] * v[1] - u[1] * v[0] > 0 else min(side, su)
                elif t > 1 and k < len(d) - 1:
                    w = d[k + 1]
                    sw = np.sign((p - line[k + 1])[0] * w[1] - (p - line[k + 1])[1] * w[0])
                    side = max(side, sw) if v[0] * w[1] - v[1] * w[0] > 0 else min(side, sw)
                if dist < best[0] - 1e-12:
                    best = (dist, side)
        out.append(best[1] * best[0])
    return np.asarray(out)


def test_road_is_on_the_left_of_an_edge():
    edges = _edges([[0, 0], [10, 0]])  # driving +x, the road lies at y > 0
    d = edges.signed_distance(np.array([[5, 2.0], [5, -3.0], [5, 0.0]]))
    np.testing.assert_allclose(d, [-2.0, 3.0, 0.0])


def test_beyond_a_convex_corner_the_point_is_off_the_road():
    # the edge turns left at (10, 0): the road is the quarter-plane x < 10, y > 0 seen from the corner
    edges = _edges([[0, 0], [10, 0], [10, 10]])
    d = edges.signed_distance(np.array([[12, -2.0], [8, 2.0]]))
    assert d[0] == pytest.approx(np.hypot(2, 2))  # outside both segments' ends: off the road
    assert d[1] < 0


def test_inside_a_concave_corner_the_point_is_on_the_road():
    # the edge turns right at (10, 0): the road wraps around the corner
    edges = _edges([[0, 0], [10, 0], [10, -10]])
    d = edges.signed_distance(np.array([[12, 2.0], [8, -2.0]]))
    assert d[0] == pytest.approx(-np.hypot(2, 2))
    assert d[1] > 0


def test_a_closed_counterclockwise_ring_holds_the_road_inside():
    ring = [[0, 0], [10, 0], [10, 10], [0, 10], [0, 0]]
    edges = _edges(ring)
    d = edges.signed_distance(np.array([[5, 5.0], [-1, -1.0], [11, 5.0], [0.5, 9.5]]))
    assert d[0] == pytest.approx(-5.0)
    assert d[1] == pytest.approx(np.sqrt(2))  # beyond the start vertex: the ring's last segment decides with it
    assert d[2] == pytest.approx(1.0)
    assert d[3] == pytest.approx(-0.5)


def test_matches_the_dense_reference_on_random_polylines():
    rng = np.random.default_rng(0)
    lines = [np.cumsum(rng.normal(0, 3, size=(n, 2)), axis=0) + rng.uniform(-30, 30, 2) for n in (6, 9, 4)]
    lines = [np.vstack([line, line[-1] + [0.0, 5.0]]) for line in lines]  # ends apart: open polylines
    assert all(np.linalg.norm(line[0] - line[-1]) > 1.0 for line in lines)
    edges = _edges(*lines)
    points = rng.uniform(-40, 40, size=(300, 2))
    np.testing.assert_allclose(edges.signed_distance(points), _dense_reference(points, lines), atol=1e-9)


def test_degenerate_segments_are_dropped_and_an_empty_set_says_nothing_is_road():
    edges = _edges([[0, 0], [0, 0], [10, 0]])
    assert len(edges) == 1
    assert edges.signed_distance(np.array([[5, -1.0]]))[0] == pytest.approx(1.0)
    empty = RoadEdgeSet(np.zeros((0, 2)), np.zeros(1, np.int64))
    assert np.isinf(empty.signed_distance(np.zeros((2, 2)))).all()

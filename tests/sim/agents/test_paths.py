import numpy as np

from gendrive.sim.agents import logged_paths
from gendrive.testing import AgentSpec, make_scenario, straight_road


def scene():
    """Agent 1 drives a quarter circle of radius 30 m at 8 m/s, agent 2 stands still, agent 3 enters at step 50."""
    arc = 30.0 * np.stack([np.sin(np.linspace(0, np.pi / 2, 200)), 1 - np.cos(np.linspace(0, np.pi / 2, 200))], -1)
    return make_scenario(
        straight_road(length=400.0),
        [
            AgentSpec(x=0.0, speed=5.0),
            AgentSpec(path=arc, path_s=0.0, speed=8.0),
            AgentSpec(x=50.0, y=3.5, heading=0.3, speed=0.0),
            AgentSpec(x=100.0, speed=10.0, valid_from=50),
        ],
    )


def build(s, spacing=1.0):
    rows = np.array([1, 2, 3])
    return logged_paths(s.agents, rows, np.array([20, 20, 50]), extension=50.0, spacing=spacing)


def test_vertices_are_the_logged_path_every_spacing_then_its_straight_continuation():
    s = scene()
    paths = build(s)
    lengths = np.hypot(np.diff(s.agents.x[1, 20:]), np.diff(s.agents.y[1, 20:])).sum()
    assert abs(paths.length[0] - lengths) < 1e-9
    assert paths.length[1] == 0.0
    x, y, heading = paths.pose(np.array([0, 0, 1, 2]), np.array([0.0, paths.length[0] + 20.0, 7.0, 0.0]))
    assert (x[0], y[0]) == (s.agents.x[1, 20], s.agents.y[1, 20])
    end = np.array([s.agents.x[1, -1], s.agents.y[1, -1]]) + 20.0 * np.array([np.cos(heading[1]), np.sin(heading[1])])
    np.testing.assert_allclose([x[1], y[1]], end, atol=1e-6)
    np.testing.assert_allclose(heading[2], 0.3, atol=1e-6)  # a standing agent keeps its logged heading
    assert x[3] == s.agents.x[3, 50]  # a late agent's path starts where it enters


def test_window_bounds_are_the_extremes_of_the_window():
    paths = build(scene())
    start = np.array([3.3, 0.0, 12.0])
    for size in (1, 5, 40, 10_000):
        bounds = paths.window_bounds(start, size)
        for p in range(3):
            first = int(np.floor(start[p]))
            k = slice(first, min(first + size + 1, paths.num_vertices))
            expected = [paths.x[p, k].min(), paths.x[p, k].max(), paths.y[p, k].min(), paths.y[p, k].max()]
            assert np.all(bounds[::2, p] <= np.array(expected)[::2] + 1e-12)  # never narrower
            assert np.all(bounds[1::2, p] >= np.array(expected)[1::2] - 1e-12)
            np.testing.assert_allclose(bounds[:, p], expected, atol=size * paths.spacing)


def test_projection_finds_arc_length_and_signed_offset():
    paths = build(scene(), spacing=0.5)
    theta = np.array([0.3, 0.9])  # points 2 m left of the circle, at arc lengths 30 theta from its start (now)
    on = 30.0 * np.stack([np.sin(theta), 1 - np.cos(theta)], -1)
    left = np.stack([-np.sin(theta), np.cos(theta)], -1)
    s, lateral, heading = paths.project(np.zeros(2, int), np.zeros(2), 100, on + 2.0 * left)
    np.testing.assert_allclose(s, 30.0 * theta, atol=0.05)
    np.testing.assert_allclose(lateral, 2.0, atol=0.02)
    np.testing.assert_allclose(heading, theta, atol=0.02)


def test_nearest_logged_vertex_matches_brute_force():
    paths = build(scene())
    points = np.array([[10.0, 2.0], [50.5, 3.5], [120.0, 0.2], [-40.0, 40.0]])
    dist, arc = paths.nearest_logged_vertex(points, 3.0)
    for p in range(3):
        logged = np.arange(paths.num_vertices) <= paths.length[p] / paths.spacing + 1
        d = np.hypot(paths.x[p, logged][:, None] - points[:, 0], paths.y[p, logged][:, None] - points[:, 1])
        expected = np.where(d.min(axis=0) <= 3.0, d.min(axis=0), np.inf)
        np.testing.assert_allclose(dist[p], expected)
        near = np.isfinite(expected)
        np.testing.assert_array_equal(arc[p, near], d.argmin(axis=0)[near] * paths.spacing)

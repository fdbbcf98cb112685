import numpy as np

from gendrive.data.resample import finite_difference_velocity, resample_tracks, uniform_grid


def test_2hz_to_10hz_interpolates_positions_and_headings_across_pi():
    times = np.array([0.0, 0.5, 1.0])
    x = np.array([[0.0, 5.0, 10.0]])
    heading = np.array([[3.0, -3.0, -2.9]])  # crosses the +-pi seam between the first two samples
    out, valid = resample_tracks(times, {"x": x, "heading": heading}, np.ones((1, 3), bool), np.arange(11) * 0.1)
    np.testing.assert_allclose(out["x"][0], np.arange(11), atol=1e-9)
    assert valid.all()
    mid = out["heading"][0, 2]  # t = 0.2: 40% of the way from 3.0 to -3.0 + 2pi
    np.testing.assert_allclose(mid, 3.0 + 0.4 * (2 * np.pi - 6.0), atol=1e-9)


def test_resampling_never_bridges_a_gap_or_extrapolates():
    times = np.array([0.0, 0.5, 1.0, 1.5])
    valid = np.array([[True, False, True, True]])
    out, ok = resample_tracks(times, {"x": np.array([[0.0, 99.0, 2.0, 3.0]])}, valid, np.arange(0, 2.01, 0.1))
    t = np.arange(0, 2.01, 0.1)
    assert not ok[0, (t > 0.01) & (t < 0.99)].any()  # the gap around the invalid sample stays invalid
    assert ok[0, np.isclose(t, 1.2)].all()
    assert not ok[0, t > 1.51].any()  # beyond the last sample
    assert np.all(out["x"][~ok] == 0)


def test_finite_difference_velocity_is_exact_for_constant_velocity():
    t = np.arange(20) * 0.1
    x = np.stack([3.0 * t, -1.0 * t])
    y = np.stack([0.5 * t, 2.0 * t])
    valid = np.ones((2, 20), bool)
    valid[1, 10] = False
    vx, vy = finite_difference_velocity(x, y, valid, 0.1)
    np.testing.assert_allclose(vx[0], 3.0)
    np.testing.assert_allclose(vy[1][valid[1]], 2.0)
    assert vx[1, 10] == 0.0


def _jittered_10hz(num_steps: int = 91, jitter: float = 0.004, seed: int = 0) -> np.ndarray:
    """Stamps of a 10 Hz log whose clock jitters by up to `jitter` seconds, the last one early."""
    times = np.arange(num_steps) * 0.1 + np.random.default_rng(seed).uniform(-jitter, jitter, num_steps)
    times[0], times[-1] = 0.0, (num_steps - 1) * 0.1 - jitter
    return times


def test_a_jittered_10hz_log_keeps_every_logged_step_and_position():
    times = _jittered_10hz()
    assert len(np.arange(0.0, times[-1] + 1e-6, 0.1)) == 90  # a grid that ends at the last stamp drops it
    rng = np.random.default_rng(1)
    x, heading = rng.normal(size=(3, 91)).cumsum(axis=1), rng.uniform(-np.pi, np.pi, (3, 91))
    valid = np.ones((3, 91), bool)
    valid[1, 40:50] = False
    stamps, grid, snapped = uniform_grid(times, 0.1)
    assert snapped and len(grid) == 91
    np.testing.assert_allclose(grid, np.arange(91) * 0.1, atol=1e-12)
    out, ok = resample_tracks(stamps, {"x": x, "heading": heading}, valid, grid)
    np.testing.assert_array_equal(ok, valid)
    np.testing.assert_array_equal(out["x"][valid], x[valid])  # the logged values, not interpolated ones
    np.testing.assert_allclose(out["heading"][valid], heading[valid], atol=1e-12)


def test_a_missing_step_is_filled_and_a_drifting_clock_is_resampled():
    times = np.delete(_jittered_10hz(), 30)  # one sweep missed: its grid step is interpolated
    x = np.arange(91.0)[None]
    stamps, grid, snapped = uniform_grid(times, 0.1)
    out, ok = resample_tracks(stamps, {"x": np.delete(x, 30, axis=1)}, np.ones((1, 90), bool), grid, max_gap=0.25)
    assert snapped and len(grid) == 91 and ok.all()
    np.testing.assert_array_equal(out["x"], x)
    drifting = np.arange(91) * 0.1005  # 4.5 ms late per 10 steps: 45 ms off by the end
    stamps, grid, snapped = uniform_grid(drifting, 0.1)
    assert not snapped and np.array_equal(stamps, drifting)
    assert grid[-1] <= drifting[-1] and len(grid) == 91
    assert not uniform_grid(np.arange(0, 2, 0.05), 0.1)[2]  # 20 Hz: two stamps to a step

import numpy as np
import pytest

from gendrive.sim.stats import (
    BootstrapConfig,
    bootstrap_interval,
    paired_comparison,
    resample_counts,
    sign_flip_p_value,
)


def _scores(n: int, seed: int = 0) -> np.ndarray:
    """Scenario scores shaped like a benchmark's: many near 1, a fifth at 0."""
    rng = np.random.default_rng(seed)
    return np.where(rng.random(n) < 0.2, 0.0, rng.beta(8, 2, n))


def test_resampled_counts_draw_n_items_per_resample():
    counts = resample_counts(7, BootstrapConfig(resamples=500, seed=3))
    assert counts.shape == (500, 7) and (counts.sum(axis=1) == 7).all() and counts.min() >= 0
    assert abs(counts.mean() - 1.0) < 1e-12 and counts.std() > 0.5


def test_bootstrap_interval_covers_the_mean():
    values = _scores(300)
    low, high = bootstrap_interval(values)
    assert low < values.mean() < high
    assert high - low < 0.15


def test_bootstrap_interval_shrinks_with_more_scenarios():
    small = np.diff(bootstrap_interval(_scores(50)))[0]
    large = np.diff(bootstrap_interval(_scores(800)))[0]
    assert large < 0.5 * small  # width ~ 1 / sqrt(n): 4x the scenarios, about half the width


def test_bootstrap_interval_is_deterministic_under_the_seed():
    values = _scores(100)
    same = [bootstrap_interval(values, BootstrapConfig(seed=5)) for _ in range(2)]
    np.testing.assert_array_equal(same[0], same[1])
    assert not np.array_equal(same[0], bootstrap_interval(values, BootstrapConfig(seed=6)))


def test_columns_get_the_intervals_they_get_alone():
    values = np.stack([_scores(60, 1), _scores(60, 2)], axis=1)
    both = bootstrap_interval(values)
    np.testing.assert_allclose(both[:, 1], bootstrap_interval(values[:, 1]))
    assert both.shape == (2, 2)


def test_95_percent_intervals_cover_the_true_mean_about_95_percent_of_the_time():
    rng = np.random.default_rng(0)
    config = BootstrapConfig(resamples=2000)
    covered = []
    for _ in range(200):
        values = rng.normal(0.5, 0.2, 60)
        low, high = bootstrap_interval(values, config)
        covered.append(low <= 0.5 <= high)
    assert 0.88 <= np.mean(covered) <= 0.99


def test_one_scenario_gives_a_point_interval_and_none_is_an_error():
    np.testing.assert_array_equal(bootstrap_interval(np.array([0.4])), [0.4, 0.4])
    with pytest.raises(ValueError, match="at least one"):
        bootstrap_interval(np.array([]))


def test_sign_flip_test_rejects_a_shift_and_rarely_rejects_noise():
    rng = np.random.default_rng(1)
    config = BootstrapConfig(resamples=2000)
    assert sign_flip_p_value(rng.normal(0.05, 0.05, 50), config) < 0.01
    rejections = [sign_flip_p_value(rng.normal(0.0, 0.05, 50), config) < 0.05 for _ in range(200)]
    assert 0.01 <= np.mean(rejections) <= 0.10


def test_identical_runs_have_p_one():
    assert sign_flip_p_value(np.zeros(30)) == 1.0
    comparison = paired_comparison(np.full(30, 0.7), np.full(30, 0.7))
    assert comparison.difference == 0.0 and comparison.interval == (0.0, 0.0) and not comparison.significant


def test_paired_comparison_sees_a_small_shift_that_unpaired_intervals_miss():
    a = _scores(200)
    b = np.clip(a + 0.02 + np.random.default_rng(2).normal(0, 0.02, 200), 0, 1)
    comparison = paired_comparison(a, b)
    assert comparison.significant and comparison.interval[0] > 0 and comparison.p_value < 0.001
    low_b, _ = bootstrap_interval(b)
    _, high_a = bootstrap_interval(a)
    assert low_b < high_a  # the runs' own intervals overlap: pairing is what tells them apart


def test_settings_are_checked():
    with pytest.raises(ValueError, match="confidence"):
        BootstrapConfig(confidence=95)
    with pytest.raises(ValueError, match="one length"):
        paired_comparison(np.zeros(3), np.zeros(4))

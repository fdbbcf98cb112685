"""Uncertainty of benchmark figures: seeded, vectorised bootstrap intervals and a paired sign-flip test.

A benchmark score is a mean over scenarios, and scenarios differ far more from one another than planners do, so a
score alone cannot tell a difference from noise. Two tools answer that:

* `bootstrap_interval`: the percentile bootstrap (Efron & Tibshirani, *An Introduction to the Bootstrap*, 1993,
  ch. 13) of a mean. All B resamples are drawn at once as a (B, n) matrix of counts (how often each scenario is
  drawn in each resample), so the B resampled means are one matrix product.
* `paired_comparison`: two planners on the same scenarios. The per-scenario differences d_i = b_i - a_i carry the
  comparison (scenario difficulty cancels); their mean gets a bootstrap interval and a two-sided sign-flip
  (paired permutation) test: under the null hypothesis that the two planners are exchangeable on every scenario,
  each d_i is as likely to be -d_i, so the observed |mean(d)| is ranked among B means of randomly sign-flipped
  differences (one (B, n) matrix of signs). The p-value counts the observed statistic among the permutations,
  (1 + #{|null| >= |observed|}) / (B + 1), so it is never 0 (Phipson & Smyth 2010).

Memory is B x n numbers per call (10,000 x 300 float64: 24 MB).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class BootstrapConfig:
    """How intervals and tests are computed (saved in every summary and comparison).

    Attributes:
        resamples: B, bootstrap resamples, and sign flips of the paired test.
        confidence: two-sided level of the percentile intervals (0.95: the 2.5 % and 97.5 % quantiles).
        seed: seed of the resampling; the same seed gives the same intervals and p-values.
    """

    resamples: int = 10_000
    confidence: float = 0.95
    seed: int = 0

    def __post_init__(self) -> None:
        if self.resamples < 1:
            raise ValueError(f"resamples must be >= 1, got {self.resamples}")
        if not 0.0 < self.confidence < 1.0:
            raise ValueError(f"confidence must be in (0, 1), got {self.confidence}")

    def to_dict(self) -> dict:
        return asdict(self)


def resample_counts(n: int, config: BootstrapConfig) -> np.ndarray:
    """How often each of n items is drawn in each of B bootstrap resamples (drawn with replacement, n per row).

    Args:
        n: number of items (scenarios), >= 1.
        config: B and the seed.

    Returns:
        (B, n) int64 counts; every row sums to n.
    """
    rng = np.random.default_rng(config.seed)
    draws = rng.integers(0, n, size=(config.resamples, n))
    rows = np.arange(config.resamples)[:, None] * n
    return np.bincount((draws + rows).ravel(), minlength=config.resamples * n).reshape(config.resamples, n)


def bootstrap_interval(values: np.ndarray, config: BootstrapConfig = BootstrapConfig()) -> np.ndarray:
    """Percentile bootstrap interval of the mean of each column.

    Args:
        values: (n,) or (n, K) per-scenario values, n >= 1.
        config: resamples, level and seed.

    Returns:
        (2,) [low, high] for a (n,) input, (2, K) for a (n, K) input.
    """
    values = np.asarray(values, dtype=np.float64)
    n = values.shape[0]
    if n == 0:
        raise ValueError("a bootstrap interval needs at least one value")
    means = resample_counts(n, config) @ values.reshape(n, -1) / n  # (B, K)
    alpha = 1.0 - config.confidence
    interval = np.quantile(means, [alpha / 2, 1.0 - alpha / 2], axis=0)
    return interval.reshape((2, *values.shape[1:]))


def sign_flip_p_value(differences: np.ndarray, config: BootstrapConfig = BootstrapConfig()) -> float:
    """Two-sided p-value of the paired sign-flip test that the mean of `differences` is 0 (module docstring).

    Args:
        differences: (n,) paired differences d_i, n >= 1.
        config: B (number of sign flips) and the seed (its own stream, independent of the bootstrap's).

    Returns:
        p in (0, 1]; 1 when every difference is 0.
    """
    d = np.asarray(differences, dtype=np.float64)
    rng = np.random.default_rng(np.random.SeedSequence([config.seed, 1]))
    signs = rng.integers(0, 2, size=(config.resamples, len(d))).astype(np.float64) * 2.0 - 1.0
    null = np.abs(signs @ d) / len(d)
    observed = abs(float(d.mean()))
    tolerance = 1e-12 * max(1.0, observed)  # ties (e.g. all-zero differences) count as at least as extreme
    return float((1 + np.count_nonzero(null >= observed - tolerance)) / (config.resamples + 1))


@dataclass(frozen=True)
class PairedComparison:
    """B against A on the same scenarios.

    Attributes:
        count: paired scenarios n.
        mean_a, mean_b: the two means over those scenarios.
        difference: mean of b_i - a_i (= mean_b - mean_a).
        interval: bootstrap interval of `difference` (low, high).
        p_value: two-sided sign-flip test of a zero mean difference.
        significant: p_value < 1 - confidence.
    """

    count: int
    mean_a: float
    mean_b: float
    difference: float
    interval: tuple[float, float]
    p_value: float
    significant: bool

    def to_dict(self) -> dict:
        return {**asdict(self), "interval": list(self.interval)}


def paired_comparison(a: np.ndarray, b: np.ndarray, config: BootstrapConfig = BootstrapConfig()) -> PairedComparison:
    """Compare paired per-scenario values: mean difference b - a, its bootstrap interval and the sign-flip test.

    Args:
        a, b: (n,) values of runs A and B on the same n scenarios (same order), n >= 1.
        config: resamples, level and seed.

    Returns:
        The comparison.
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1 or len(a) == 0:
        raise ValueError(f"paired values must be two non-empty vectors of one length, got {a.shape} and {b.shape}")
    d = b - a
    low, high = bootstrap_interval(d, config)
    p = sign_flip_p_value(d, config)
    return PairedComparison(
        count=len(d),
        mean_a=float(a.mean()),
        mean_b=float(b.mean()),
        difference=float(d.mean()),
        interval=(float(low), float(high)),
        p_value=p,
        significant=p < 1.0 - config.confidence,
    )

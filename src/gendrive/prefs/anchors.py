"""Anchor goals (§III-D "Pairwise preference data collection"): K-means over the ego's end states in a sample cache.

The paper extracts "32 5-second anchor goals from data utilizing the K-means algorithm" and steers one generated
scene towards each. Here the data are the ego's logged positions (x, y) at the last future step (T_f x 0.5 s =
5 s) of every sample of one split of a sample cache, in the sample's ego frame; samples whose ego is not observed
then are left out. K-means: k-means++ seeding (Arthur & Vassilvitskii 2007) and Lloyd iterations, vectorised
numpy, from one seeded `numpy.random.Generator`, so a seed gives the same anchors on every machine; a cluster that
empties is re-seeded at the point farthest from its centre. The anchors are sorted by angle around the ego then
by distance, so that anchor j means the same direction for every seed that finds the same clusters.

An anchor file (`anchors.json`) holds the anchors, the points per cluster, the mean heading and speed of each
cluster's end states, the settings and the cache's feature config: generation refuses a cache or a model with
another feature config.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gendrive.data.errors import ReadError
from gendrive.features.codec import sample_codecs
from gendrive.features.dataset import CachedSamples
from gendrive.features.spec import FeatureConfig, FutureFeature
from gendrive.geometry.angles import wrap_angle

KIND = "gendrive prefs anchors"
FILE = "anchors.json"


@dataclass(frozen=True)
class Anchors:
    """K anchor goals in the ego frame.

    Attributes:
        goals: (K, 2) end positions x, y [m], ego frame at the sample time.
        counts: (K,) end states in each cluster.
        heading: (K,) circular mean heading of each cluster's end states [rad].
        speed: (K,) mean speed of each cluster's end states [m/s].
        feature_config: the config of the cache the anchors come from.
        settings: how they were computed (cache, split, k, seed, iterations, samples used, inertia).
    """

    goals: np.ndarray
    counts: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    feature_config: FeatureConfig
    settings: dict[str, Any]

    def __len__(self) -> int:
        return len(self.goals)

    def to_json(self) -> dict[str, Any]:
        return {
            "kind": KIND,
            "feature_config": dataclasses.asdict(self.feature_config),
            "settings": self.settings,
            "goals": self.goals.tolist(),
            "counts": self.counts.tolist(),
            "heading": self.heading.tolist(),
            "speed": self.speed.tolist(),
        }

    def save(self, path: str | Path) -> None:
        """Write the anchor file atomically."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_json(), indent=1) + "\n")
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | Path) -> Anchors:
        """Read an anchor file.

        Raises:
            ReadError: missing or not an anchor file.
        """
        path = Path(path)
        try:
            data = json.loads(path.read_text())
            if data.get("kind") != KIND:
                raise ValueError(f"its kind is {data.get('kind')!r}")
            return cls(
                goals=np.asarray(data["goals"], np.float64).reshape(-1, 2),
                counts=np.asarray(data["counts"], np.int64),
                heading=np.asarray(data["heading"], np.float64),
                speed=np.asarray(data["speed"], np.float64),
                feature_config=FeatureConfig.from_dict(data["feature_config"]),
                settings=data["settings"],
            )
        except FileNotFoundError as exc:
            raise ReadError(path, "no anchor file here (`gendrive prefs generate` writes one)") from exc
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            raise ReadError(path, f"not a gendrive anchor file ({type(exc).__name__}: {exc})") from exc

    def check_config(self, config: FeatureConfig, what: str) -> None:
        """Raise `ValueError` naming the differing fields when `config` (of `what`) is not the anchors' config."""
        if config != self.feature_config:
            mine, theirs = dataclasses.asdict(self.feature_config), dataclasses.asdict(config)
            diff = ", ".join(f"{k}: {mine[k]!r} vs {theirs[k]!r}" for k in mine if mine[k] != theirs[k])
            raise ValueError(
                f"the anchors come from a cache of another feature config than {what} ({diff}); compute anchors "
                "from a cache with the same config"
            )


def ego_end_states(cache: str | Path, split: str) -> tuple[np.ndarray, FeatureConfig]:
    """The ego's logged state at the last future step of every sample of a cache split where it is observed.

    Reads only the `future` and `future_valid` arrays (memory-mapped), not whole samples.

    Returns:
        ((P, 4) end states x, y [m], heading [rad], speed [m/s] in each sample's ego frame, the cache's config).
    """
    data = CachedSamples(cache, split)
    future = np.asarray(data.arrays["future"][:, 0, -1], np.float64)  # (B, 4), ego at T_f
    valid = sample_codecs(data.config)["future_valid"].decode({"": np.asarray(data.arrays["future_valid"])})
    return future[valid[:, 0, -1]], data.config


def kmeans(points: np.ndarray, k: int, seed: int, iterations: int = 100) -> tuple[np.ndarray, np.ndarray, float]:
    """K-means++ seeding then Lloyd iterations (see the module docstring).

    Args:
        points: (P, D) points, P >= k.
        k: clusters.
        seed: seed of the k-means++ draws.
        iterations: at most this many Lloyd iterations (it stops when the assignment no longer changes).

    Returns:
        (centres (k, D), assignment (P,), inertia: the sum of squared distances to the assigned centres).
    """
    points = np.asarray(points, np.float64)
    if len(points) < k:
        raise ValueError(f"K-means with k = {k} needs at least {k} points, got {len(points)}")
    rng = np.random.default_rng(seed)
    centres = np.empty((k, points.shape[1]))
    centres[0] = points[rng.integers(len(points))]
    nearest = ((points - centres[0]) ** 2).sum(-1)
    for j in range(1, k):  # k-means++: each next centre drawn with probability proportional to d^2
        total = nearest.sum()
        pick = rng.choice(len(points), p=nearest / total) if total > 0 else rng.integers(len(points))
        centres[j] = points[pick]
        nearest = np.minimum(nearest, ((points - centres[j]) ** 2).sum(-1))
    assignment = np.full(len(points), -1)
    for _ in range(iterations):
        d2 = ((points[:, None] - centres[None]) ** 2).sum(-1)  # (P, k)
        new = d2.argmin(1)
        if np.array_equal(new, assignment):
            break
        assignment = new
        counts = np.bincount(assignment, minlength=k)
        sums = np.zeros_like(centres)
        np.add.at(sums, assignment, points)
        empty = counts == 0
        centres[~empty] = sums[~empty] / counts[~empty, None]
        if empty.any():  # re-seed empty clusters at the worst-fitting points
            worst = np.argsort(-d2[np.arange(len(points)), assignment], kind="stable")[: int(empty.sum())]
            centres[empty] = points[worst]
    inertia = float(((points - centres[assignment]) ** 2).sum())
    return centres, assignment, inertia


def compute_anchors(cache: str | Path, split: str = "train", k: int = 32, seed: int = 0) -> Anchors:
    """Anchor goals from the ego end states of a cache split (see the module docstring).

    Raises:
        ValueError: fewer usable samples than k.
    """
    states, config = ego_end_states(cache, split)
    if len(states) < k:
        raise ValueError(
            f"{cache} ({split}): {len(states)} samples with the ego observed at the horizon, fewer than the k = {k} "
            "anchors asked for; use a larger cache or a smaller --clusters"
        )
    xy = states[:, [FutureFeature.X, FutureFeature.Y]]
    centres, assignment, inertia = kmeans(xy, k, seed)
    order = np.lexsort((np.hypot(centres[:, 0], centres[:, 1]), np.round(np.arctan2(centres[:, 1], centres[:, 0]), 6)))
    relabel = np.empty(k, np.int64)
    relabel[order] = np.arange(k)
    assignment, centres = relabel[assignment], centres[order]
    counts = np.bincount(assignment, minlength=k)
    heading = states[:, FutureFeature.HEADING]
    sin, cos = np.zeros(k), np.zeros(k)
    np.add.at(sin, assignment, np.sin(heading))
    np.add.at(cos, assignment, np.cos(heading))
    speed = np.bincount(assignment, weights=states[:, FutureFeature.SPEED], minlength=k) / np.maximum(counts, 1)
    settings = {
        "cache": str(Path(cache).resolve()),
        "split": split,
        "k": k,
        "seed": seed,
        "samples": len(states),
        "horizon_s": config.future_steps * config.future_interval,
        "inertia": inertia,
    }
    return Anchors(centres, counts, wrap_angle(np.arctan2(sin, cos)), speed, config, settings)

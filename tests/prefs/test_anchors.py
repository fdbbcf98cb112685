"""Anchor goals: K-means is deterministic under a seed and finds separated clusters; anchors from a cache carry its
feature config, which generation checks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gendrive.data.errors import ReadError
from gendrive.features import SMALL
from gendrive.features.dataset import CachedSamples
from gendrive.prefs.anchors import Anchors, compute_anchors, ego_end_states, kmeans

from .conftest import K


def blobs(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    centres = np.array([[40.0, 0.0], [20.0, 15.0], [20.0, -15.0], [5.0, 0.0]])
    rng = np.random.default_rng(seed)
    return np.concatenate([c + rng.normal(scale=0.5, size=(50, 2)) for c in centres]), centres


def test_kmeans_finds_separated_clusters():
    points, centres = blobs()
    found, assignment, inertia = kmeans(points, 4, seed=3)
    nearest = np.linalg.norm(found[:, None] - centres[None], axis=-1).min(axis=1)
    assert nearest.max() < 0.3
    assert sorted(np.bincount(assignment)) == [50, 50, 50, 50]
    assert inertia == pytest.approx(((points - found[assignment]) ** 2).sum())


def test_kmeans_is_deterministic_under_a_seed():
    points, _ = blobs()
    a, b = kmeans(points, 6, seed=1), kmeans(points, 6, seed=1)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    with pytest.raises(ValueError, match="at least 300 points"):
        kmeans(points, 300, seed=0)


def test_anchors_come_from_the_ego_end_states_of_a_cache(prefs_cache, tmp_path):
    states, config = ego_end_states(prefs_cache, "train")
    batch = CachedSamples(prefs_cache, "train").read(slice(None))
    observed = batch["future_valid"][:, 0, -1]  # samples near a recording's end see the ego for less than 5 s
    assert config == SMALL and len(states) == observed.sum() < len(observed)
    np.testing.assert_allclose(states, batch["future"][observed, 0, -1], atol=1e-6)
    anchors = compute_anchors(prefs_cache, "train", k=K, seed=0)
    again = compute_anchors(prefs_cache, "train", k=K, seed=0)
    np.testing.assert_array_equal(anchors.goals, again.goals)
    assert anchors.goals.shape == (K, 2) and anchors.counts.sum() == len(states)
    anchors.save(tmp_path / "anchors.json")
    loaded = Anchors.load(tmp_path / "anchors.json")
    np.testing.assert_allclose(loaded.goals, anchors.goals)
    assert loaded.feature_config == SMALL and loaded.settings["split"] == "train"


def test_a_cache_or_model_of_another_config_is_refused(prefs_cache, tmp_path):
    anchors = compute_anchors(prefs_cache, "train", k=K, seed=0)
    with pytest.raises(ValueError, match=r"another feature config than the model x.*num_agents: 32 vs 64"):
        anchors.check_config(dataclasses.replace(SMALL, num_agents=64), "the model x")
    with pytest.raises(ValueError, match="fewer than the k = 1000"):
        compute_anchors(prefs_cache, "train", k=1000)
    (tmp_path / "bad.json").write_text('{"kind": "something else"}')
    with pytest.raises(ReadError, match="not a gendrive anchor file"):
        Anchors.load(tmp_path / "bad.json")

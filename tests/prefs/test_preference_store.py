"""The preference store: feature-config and settings checks, transactions, labels side by side, the trainer's read
API and hashed scene files."""

from __future__ import annotations

import dataclasses
import sqlite3

import numpy as np
import pytest

from gendrive.data.errors import ReadError
from gendrive.features import SMALL
from gendrive.testing import random_sample
from gendrive.train.preference_store import (
    CONTEXT,
    DATABASE,
    Label,
    PreferenceStore,
    StoreError,
    write_scene_file,
)

S = 3


def scene_arrays(seed: int) -> dict[str, np.ndarray]:
    """A context sample and S random generated futures (the scene file's arrays)."""
    f = SMALL
    rng = np.random.default_rng(seed)
    arrays = {CONTEXT + k: v for k, v in random_sample(f, seed=seed).items()}
    arrays.update(
        states=rng.normal(size=(S, f.num_predicted, f.future_steps, 4)).astype(np.float32),
        actions=rng.normal(size=(S, f.num_predicted, f.future_steps, 2)).astype(np.float32),
        ego_dense=rng.normal(size=(S, f.future_steps * 5, 4)).astype(np.float32),
        agent_valid=np.ones(f.num_predicted, bool),
        anchors=rng.normal(size=(S, 2)).astype(np.float32),
    )
    return arrays


def filled_store(root, scenes: int = 2) -> PreferenceStore:
    """A store with `scenes` scenes, each with pairs (0, 1) to the judges and (2, 0) decided by collision."""
    store = PreferenceStore.open(root, SMALL, create=True)
    store.add_scenarios([(f"s{i}", "here", b"payload %d" % i) for i in range(scenes)])
    for i in range(scenes):
        key = f"s{i}@20"
        file = store.scene_file(key)
        sha = write_scene_file(file, scene_arrays(i))
        scene_id = store.add_scene(key, f"s{i}", 20, "val", i, file, sha, S, {"plan_spread": 1.0})
        flags = {"a_collision": False, "a_off_road": False, "b_collision": False, "b_off_road": False}
        store.add_pairs(
            scene_id,
            [
                {"a": 0, "b": 1, "discrepancy": 3.0, **flags, "decided_by": "judge", "filter_label": None},
                {
                    "a": 2,
                    "b": 0,
                    "discrepancy": 4.0,
                    **{**flags, "a_collision": True},
                    "decided_by": "collision",
                    "filter_label": "B",
                },
            ],
        )
    return store


def test_a_store_from_another_feature_config_is_refused(tmp_path):
    PreferenceStore.open(tmp_path, SMALL, create=True).close()
    other = dataclasses.replace(SMALL, num_agents=48)
    with pytest.raises(StoreError, match=r"another feature config.*num_agents: 32 here, 48 asked"):
        PreferenceStore.open(tmp_path, other)
    with PreferenceStore.open(tmp_path) as store:
        assert store.feature_config == SMALL


def test_no_store_and_a_foreign_database_get_clear_errors(tmp_path):
    with pytest.raises(StoreError, match="no preference store here"):
        PreferenceStore.open(tmp_path / "nothing")
    sqlite3.connect(tmp_path / DATABASE).execute("CREATE TABLE t (x)").connection.commit()
    with pytest.raises(StoreError, match="without a meta table"):
        PreferenceStore.open(tmp_path)


def test_the_database_is_in_wal_mode(tmp_path):
    with PreferenceStore.open(tmp_path, SMALL, create=True) as store:
        assert store.connection.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_a_failed_transaction_writes_nothing(tmp_path):
    store = filled_store(tmp_path)
    pair = store.pairs(decided_by="judge")[0]
    with pytest.raises(sqlite3.IntegrityError):  # the second label of the same (pair, judge, labeller) fails
        store.add_labels("rules", "auto", [Label(pair.pair_id, "A"), Label(pair.pair_id, "B")])
    assert store.labels() == []


def test_settings_of_a_stage_are_fixed_by_its_first_run(tmp_path):
    store = filled_store(tmp_path)
    store.check_settings("pairs", {"pairs": 50, "seed": 0})
    store.check_settings("pairs", {"pairs": 50, "seed": 0})
    with pytest.raises(StoreError, match=r"other settings.*pairs: 50 here, 20 asked"):
        store.check_settings("pairs", {"pairs": 20, "seed": 0})


def test_judges_and_labellers_label_the_same_pairs_side_by_side(tmp_path):
    store = filled_store(tmp_path)
    judged = store.pairs(decided_by="judge")
    store.add_labels("rules", "auto", [Label(p.pair_id, "A", details={"score_a": 1.0}) for p in judged])
    store.add_labels("human", "ana", [Label(judged[0].pair_id, "B")])
    store.add_labels("human", "ben", [Label(judged[0].pair_id, "tie")])
    assert store.unlabelled_pairs("human", "ana") == judged[1:]
    assert store.unlabelled_pairs("rules", "auto") == []
    rows = store.labels()
    assert [(r["judge"], r["labeller"], r["label"]) for r in rows] == [
        ("rules", "auto", "A"),
        ("rules", "auto", "A"),
        ("human", "ana", "B"),
        ("human", "ben", "tie"),
    ]
    assert rows[0]["details"] == {"score_a": 1.0} and rows[0]["created"].endswith("+00:00")
    store.add_labels("human", "ana", [Label(judged[0].pair_id, "A")], replace=True)
    assert [r["label"] for r in store.labels("human") if r["labeller"] == "ana"] == ["A"]
    with pytest.raises(ValueError, match="needs a reason"):
        Label(1, "failed")


def test_training_pairs_give_the_scenes_and_the_preferred_side(tmp_path):
    store = filled_store(tmp_path, scenes=2)
    judged = store.pairs(decided_by="judge")
    store.add_labels("rules", "auto", [Label(judged[0].pair_id, "B"), Label(judged[1].pair_id, "tie")])
    pairs = store.training_pairs("rules")
    # scene 0: its judged pair (B) and its collision pair; scene 1: its collision pair (its tie is left out)
    assert len(pairs) == 3
    assert list(pairs.preferred) == [1, 1, 1] and list(pairs.decided_by) == ["judge", "collision", "collision"]
    assert list(pairs.labeller) == ["auto", "filter", "filter"]
    f = SMALL
    assert pairs.scenes.shape == (2, S, f.num_predicted, f.future_steps, 4)
    assert pairs.contexts["agents"].shape == (2, f.num_agents, f.history_steps, 7)
    assert pairs.states_a.shape == (3, f.num_predicted, f.future_steps, 4)
    first = store.scene_arrays(store.scenes()[0])
    np.testing.assert_array_equal(pairs.states_a[1], first["states"][2])
    np.testing.assert_array_equal(pairs.contexts["map_points"][0], first[CONTEXT + "map_points"])
    with_ties = store.training_pairs("rules", include_filtered=False, include_ties=True)
    assert list(with_ties.preferred) == [1, -1]
    assert len(store.training_pairs("vlm", include_filtered=False)) == 0


def test_a_changed_scene_file_is_refused(tmp_path):
    store = filled_store(tmp_path, scenes=1)
    scene = store.scenes()[0]
    with open(tmp_path / scene.file, "ab") as f:
        f.write(b"x")
    with pytest.raises(ReadError, match="changed since it was stored"):
        store.scene_arrays(scene)


def test_scenario_bytes_are_kept_once_and_checked(tmp_path):
    store = filled_store(tmp_path, scenes=1)
    store.add_scenarios([("s0", "elsewhere", b"other bytes")])  # already stored: kept as first stored
    assert store.scenario_payload("s0") == b"payload 0"
    with pytest.raises(StoreError, match="not in the store"):
        store.scenario_payload("missing")

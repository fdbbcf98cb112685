"""People labelling a store at once: atomic claims (threads and processes never share a pair), claims that
expire, answers under judge `human`, skips, undo, progress, revocable tokens."""

from __future__ import annotations

import json
import multiprocessing
import sqlite3
import threading

import pytest

from gendrive.train import labeller_tokens
from gendrive.train.label_queue import ClaimError, LabelQueue, Progress, check_labeller_name
from gendrive.train.preference_store import DATABASE, PreferenceStore, StoreError

from .test_preference_store import filled_store


class Clock:
    """A clock the test moves by hand [s]."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def label_everything(root: str, labeller: str, start: threading.Barrier | None = None) -> list[int]:
    """Claim and answer pairs as `labeller` through its own connection until none is left; the pairs it got."""
    got = []
    with PreferenceStore.open(root) as store:
        queue = LabelQueue(store)
        if start is not None:
            start.wait()
        while (pair := queue.claim(labeller)) is not None:
            got.append(pair.pair_id)
            queue.answer(labeller, pair.pair_id, "A")
    return got


def human_rows(root) -> list[tuple[int, str, str]]:
    with sqlite3.connect(root / DATABASE) as c:
        query = "SELECT pair_id, labeller, label FROM labels WHERE judge = 'human' ORDER BY pair_id"
        return c.execute(query).fetchall()


def test_a_claim_is_renewed_answered_and_stored_under_judge_human(tmp_path):
    store = filled_store(tmp_path, scenes=3)
    judged = [p.pair_id for p in store.pairs(decided_by="judge")]
    clock = Clock()
    queue = LabelQueue(store, clock=clock)
    first = queue.claim("ana")
    assert first is not None and first.pair_id == judged[0] and first.decided_by == "judge"
    clock.now += 7.5
    assert queue.claim("ana") == first  # a reloaded page shows the same pair
    queue.answer("ana", first.pair_id, "B")
    [label] = store.labels("human")
    assert (label["pair_id"], label["labeller"], label["label"]) == (first.pair_id, "ana", "B")
    assert label["details"] == {"seconds": 7.5} and label["created"].endswith("+00:00")
    assert queue.progress("ana") == Progress(labelled=1, skipped=0, open=2, pairs=3, done=1)
    with pytest.raises(ClaimError, match="not held by 'ana'"):
        queue.answer("ana", first.pair_id, "A")  # answered already: no claim left
    with pytest.raises(ClaimError, match="nothing recorded"):
        queue.answer("ana", judged[2], "A")  # never handed to ana
    with pytest.raises(ValueError, match="answer must be one of"):
        queue.answer("ana", judged[1], "C")
    assert len(store.labels("human")) == 1


def test_two_threads_labelling_at_once_never_get_the_same_pair(tmp_path):
    filled_store(tmp_path, scenes=24).close()
    start = threading.Barrier(2)
    results: dict[str, list[int]] = {}

    def work(name: str) -> None:
        results[name] = label_everything(str(tmp_path), name, start)

    threads = [threading.Thread(target=work, args=(name,)) for name in ("ana", "ben")]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert set(results["ana"]).isdisjoint(results["ben"])
    rows = human_rows(tmp_path)
    assert len(rows) == 24 and len({r[0] for r in rows}) == 24  # every pair labelled once, by one of them
    assert sorted(results["ana"] + results["ben"]) == [r[0] for r in rows]


def test_two_processes_labelling_at_once_never_get_the_same_pair(tmp_path):
    filled_store(tmp_path, scenes=24).close()
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        got = pool.starmap(label_everything, [(str(tmp_path), "ana"), (str(tmp_path), "ben")])
    assert set(got[0]).isdisjoint(got[1])
    rows = human_rows(tmp_path)
    assert len({r[0] for r in rows}) == len(rows) == 24
    assert {r[1] for r in rows if r[0] in got[0]} <= {"ana"}


def test_an_abandoned_claim_expires_and_a_late_answer_is_refused(tmp_path):
    store = filled_store(tmp_path, scenes=2)
    clock = Clock()
    queue = LabelQueue(store, claim_ttl=60.0, clock=clock)
    held = queue.claim("ana")  # ana closes the page
    other = queue.claim("ben")
    assert other.pair_id != held.pair_id
    queue.answer("ben", other.pair_id, "tie")
    assert queue.claim("ben") is None  # ana's claim is still live
    clock.now += 61.0
    assert queue.claim("ben") == held
    with pytest.raises(ClaimError, match="handed to somebody else"):
        queue.answer("ana", held.pair_id, "A")
    queue.answer("ben", held.pair_id, "A")
    assert [(r[1], r[2]) for r in human_rows(tmp_path)] == [("ben", "A"), ("ben", "tie")]


def test_an_expired_claim_nobody_took_can_still_be_answered(tmp_path):
    store = filled_store(tmp_path, scenes=1)
    clock = Clock()
    queue = LabelQueue(store, claim_ttl=60.0, clock=clock)
    pair = queue.claim("ana")
    clock.now += 3600.0
    queue.answer("ana", pair.pair_id, "A")
    assert human_rows(tmp_path) == [(pair.pair_id, "ana", "A")]


def test_a_skip_is_no_label_and_passes_the_pair_to_the_others(tmp_path):
    store = filled_store(tmp_path, scenes=2)
    queue = LabelQueue(store)
    skipped = queue.claim("ana")
    queue.answer("ana", skipped.pair_id, "skip")
    assert store.labels("human") == [] and len(store.training_pairs("human", include_filtered=False)) == 0
    assert queue.claim("ana").pair_id != skipped.pair_id
    queue.release("ana")
    assert queue.claim("ben") == skipped
    progress = queue.progress("ana")
    assert (progress.labelled, progress.skipped, progress.open) == (0, 1, 1)  # the pair ana gave back


def test_undo_removes_the_latest_answer_and_hands_its_pair_back(tmp_path):
    store = filled_store(tmp_path, scenes=3)
    queue = LabelQueue(store)
    assert queue.undo("ana") is None
    first = queue.claim("ana")
    queue.answer("ana", first.pair_id, "A")
    second = queue.claim("ana")
    queue.answer("ana", second.pair_id, "skip")
    third = queue.claim("ana")
    assert queue.undo("ana") == (second.pair_id, "skip")
    assert queue.claim("ana") == second  # third's claim is given up
    assert queue.claim("ben") == third
    assert queue.undo("ana") == (first.pair_id, "A")
    assert store.labels("human") == []
    assert queue.claim("ana") == first
    queue.answer("ana", first.pair_id, "B")
    assert [(r[0], r[2]) for r in human_rows(tmp_path)] == [(first.pair_id, "B")]


def test_labels_per_pair_lets_that_many_people_label_each_pair(tmp_path):
    store = filled_store(tmp_path, scenes=2)
    queue = LabelQueue(store, labels_per_pair=2)
    ana, ben, cat = queue.claim("ana"), queue.claim("ben"), queue.claim("cat")
    assert ana == ben and cat.pair_id != ana.pair_id
    queue.answer("ana", ana.pair_id, "A")
    queue.answer("ben", ben.pair_id, "tie")
    assert queue.progress("cat").done == 1
    assert queue.claim("ana").pair_id == cat.pair_id


def test_labeller_names_are_checked():
    assert check_labeller_name("ana.k@lab-1") == "ana.k@lab-1"
    for bad in ("", "-x", "a b", "ana/../x", "x" * 65):
        with pytest.raises(ValueError, match="use 1-64 letters"):
            check_labeller_name(bad)
    with pytest.raises(ValueError, match="reserved"):
        check_labeller_name("filter")


def test_tokens_name_their_labeller_until_revoked_and_are_kept_hashed(tmp_path):
    store = filled_store(tmp_path, scenes=1)
    first, second = labeller_tokens.issue(store, "ana"), labeller_tokens.issue(store, "ana")
    ben = labeller_tokens.issue(store, "ben")
    assert first != second and len(first) >= 40
    assert labeller_tokens.labeller_of(store, first) == labeller_tokens.labeller_of(store, second) == "ana"
    assert labeller_tokens.labeller_of(store, "guess") is None
    assert first.encode() not in (tmp_path / DATABASE).read_bytes()
    assert labeller_tokens.revoke(store, "ana") == 2
    assert labeller_tokens.labeller_of(store, first) is None and labeller_tokens.labeller_of(store, ben) == "ben"


def test_a_store_whose_feature_config_this_gendrive_does_not_know_is_refused(tmp_path):
    filled_store(tmp_path, scenes=1).close()
    with sqlite3.connect(tmp_path / DATABASE) as c:
        config = json.loads(c.execute("SELECT value FROM meta WHERE key = 'feature_config'").fetchone()[0])
        config["lidar_beams"] = 64
        c.execute("UPDATE meta SET value = ? WHERE key = 'feature_config'", (json.dumps(config),))
    with pytest.raises(StoreError, match=r"prefs.sqlite: the store's feature config is not one.*lidar_beams"):
        PreferenceStore.open(tmp_path)

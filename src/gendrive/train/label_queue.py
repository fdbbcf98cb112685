"""People labelling the pairs of a preference store at the same time (`gendrive prefs label`): claims, answers,
undo and progress, in the store's database.

A labeller is handed one pair at a time by `LabelQueue.claim`: the first pair left to the judges (`decided_by =
'judge'`, by fewest human labels, then pair id) that they have neither labelled nor skipped and that fewer than
`labels_per_pair` people hold, counting both the pair's human labels and the live claims of the others. The claim is
a row of `label_claims` written in the same `BEGIN IMMEDIATE` transaction that looked for the pair, so two people
claiming at once never get the same pair. A claim expires after `claim_ttl` seconds (a labeller who closes the page
mid-pair blocks nobody for longer); an expired claim still lets its labeller answer until somebody else is handed
the pair (that removes it), and a claim renews when its labeller asks again.

Answers: 'A', 'B' and 'tie' are labels of judge `HUMAN` under the labeller's name (table `labels`, UTC timestamp,
details: the seconds between claim and answer), so they sit beside the other judges' labels in `gendrive prefs
info` and `PreferenceStore.training_pairs('human')`; a skip is a row of `label_skips` (the pair goes to the others,
the labeller does not see it again, the trainer never reads it). `undo` removes the labeller's latest answer
(label or skip) and hands that pair back to them.

The tables are created on first use (`CREATE TABLE IF NOT EXISTS`), so any existing store can be labelled.
"""

from __future__ import annotations

import json
import re
import sqlite3
import time
from collections.abc import Callable
from dataclasses import dataclass

from gendrive.train.preference_store import PairRow, PreferenceStore, now_utc

#: the judge name of people's labels
HUMAN = "human"
#: what a labeller may answer: a preference, a tie, or skip (no label)
ANSWERS = ("A", "B", "tie", "skip")
#: seconds a claimed pair stays reserved for its labeller [s]
CLAIM_TTL = 300.0
#: labeller names the page accepts (`filter` and `auto` name the filters' and the automatic judges' labels)
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.@-]{0,63}")
RESERVED_NAMES = ("filter", "auto")

_SCHEMA = (
    "CREATE TABLE IF NOT EXISTS label_claims (pair_id INTEGER NOT NULL REFERENCES pairs(pair_id), "
    "labeller TEXT NOT NULL, claimed REAL NOT NULL, expires REAL NOT NULL, PRIMARY KEY (pair_id, labeller))",
    "CREATE TABLE IF NOT EXISTS label_skips (pair_id INTEGER NOT NULL REFERENCES pairs(pair_id), "
    "labeller TEXT NOT NULL, created TEXT NOT NULL, PRIMARY KEY (pair_id, labeller))",
)

#: pairs labeller :x may be handed now (named parameters :x, :now, :k)
_OPEN_TO_LABELLER = """
p.decided_by = 'judge'
AND NOT EXISTS (SELECT 1 FROM labels l WHERE l.pair_id = p.pair_id AND l.judge = 'human' AND l.labeller = :x)
AND NOT EXISTS (SELECT 1 FROM label_skips s WHERE s.pair_id = p.pair_id AND s.labeller = :x)
AND (SELECT COUNT(*) FROM labels l WHERE l.pair_id = p.pair_id AND l.judge = 'human')
  + (SELECT COUNT(*) FROM label_claims c WHERE c.pair_id = p.pair_id AND c.labeller != :x AND c.expires > :now) < :k
"""


class ClaimError(ValueError):
    """An answer for a pair the labeller does not hold (never handed to them, or handed to somebody else after
    their claim expired); nothing was recorded."""


def check_labeller_name(name: str) -> str:
    """`name` if it can name a labeller (letters, digits, `_.@-`, at most 64, not a reserved name).

    Raises:
        ValueError: otherwise, saying why.
    """
    if not NAME_PATTERN.fullmatch(name or ""):
        raise ValueError(f"labeller name {name!r}: use 1-64 letters, digits or _.@- (starting with a letter or digit)")
    if name in RESERVED_NAMES:
        raise ValueError(f"labeller name {name!r} is reserved (it names the filters' or the judges' labels)")
    return name


@dataclass(frozen=True)
class Progress:
    """How far the labelling is.

    Attributes:
        labelled: pairs the labeller answered A / B / tie.
        skipped: pairs the labeller skipped.
        open: pairs the labeller could still be handed (not counting the ones others hold right now).
        pairs: pairs left to the judges in the store.
        done: of those, pairs with `labels_per_pair` human labels.
    """

    labelled: int
    skipped: int
    open: int
    pairs: int
    done: int


class LabelQueue:
    """Hands out the pairs of a store to labellers and records their answers (module docstring).

    Args:
        store: an open store (its connection is used by one thread).
        labels_per_pair: how many people should label each pair (1: everyone labels other pairs).
        claim_ttl: seconds a claim holds [s].
        clock: the time in seconds (tests pass their own).
    """

    def __init__(
        self,
        store: PreferenceStore,
        labels_per_pair: int = 1,
        claim_ttl: float = CLAIM_TTL,
        clock: Callable[[], float] = time.time,
    ) -> None:
        if labels_per_pair < 1:
            raise ValueError(f"labels_per_pair must be >= 1, got {labels_per_pair}")
        if claim_ttl <= 0:
            raise ValueError(f"claim_ttl must be > 0, got {claim_ttl}")
        self.store = store
        self.labels_per_pair = int(labels_per_pair)
        self.claim_ttl = float(claim_ttl)
        self.clock = clock
        tables = {r[0] for r in store.connection.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if not {"label_claims", "label_skips"} <= tables:
            with store.transaction() as c:
                for statement in _SCHEMA:
                    c.execute(statement)

    def _params(self, labeller: str) -> dict[str, object]:
        return {"x": check_labeller_name(labeller), "now": self.clock(), "k": self.labels_per_pair}

    def claim(self, labeller: str) -> PairRow | None:
        """The pair `labeller` should answer now, reserved for them; None when none is left to them.

        Their live or expired claim is renewed while the pair is still open to them (a reloaded page shows the
        same pair); otherwise their claims are dropped and the next open pair is claimed.
        """
        params = self._params(labeller)
        expires = float(params["now"]) + self.claim_ttl
        with self.store.transaction() as c:
            held = c.execute(
                "SELECT c.pair_id FROM label_claims c JOIN pairs p ON p.pair_id = c.pair_id "
                f"WHERE c.labeller = :x AND {_OPEN_TO_LABELLER} ORDER BY c.claimed DESC LIMIT 1",
                params,
            ).fetchone()
            if held is not None:
                c.execute(
                    "UPDATE label_claims SET expires = ? WHERE pair_id = ? AND labeller = ?",
                    (expires, held[0], labeller),
                )
                return self.store.pairs(pair_id=held[0])[0]
            c.execute("DELETE FROM label_claims WHERE labeller = ?", (labeller,))
            row = c.execute(
                f"SELECT p.pair_id FROM pairs p WHERE {_OPEN_TO_LABELLER} ORDER BY "
                "(SELECT COUNT(*) FROM labels l WHERE l.pair_id = p.pair_id AND l.judge = 'human'), p.pair_id "
                "LIMIT 1",
                params,
            ).fetchone()
            if row is None:
                return None
            self._hand_over(c, row[0], labeller, float(params["now"]))
        return self.store.pairs(pair_id=row[0])[0]

    def _hand_over(self, c: sqlite3.Connection, pair_id: int, labeller: str, now: float) -> None:
        """Claim `pair_id` for `labeller` (inside a transaction), removing the expired claims of others on it."""
        c.execute(
            "DELETE FROM label_claims WHERE pair_id = ? AND labeller != ? AND expires <= ?", (pair_id, labeller, now)
        )
        c.execute(
            "INSERT OR REPLACE INTO label_claims (pair_id, labeller, claimed, expires) VALUES (?, ?, ?, ?)",
            (pair_id, labeller, now, now + self.claim_ttl),
        )

    def answer(self, labeller: str, pair_id: int, answer: str) -> None:
        """Record `labeller`'s answer ('A', 'B', 'tie' or 'skip') on the pair they hold, and release it.

        Raises:
            ValueError: an unknown answer or labeller name.
            ClaimError: they hold no claim on the pair (nothing recorded).
        """
        if answer not in ANSWERS:
            raise ValueError(f"answer must be one of {ANSWERS}, got {answer!r}")
        params = self._params(labeller)
        with self.store.transaction() as c:
            claim = c.execute(
                "SELECT claimed FROM label_claims WHERE pair_id = ? AND labeller = ?", (int(pair_id), labeller)
            ).fetchone()
            if claim is None:
                raise ClaimError(
                    f"pair {pair_id} is not held by {labeller!r} (never handed to them, or handed to somebody else "
                    "after their claim expired); nothing recorded"
                )
            c.execute("DELETE FROM label_claims WHERE pair_id = ? AND labeller = ?", (int(pair_id), labeller))
            if answer == "skip":
                c.execute(
                    "INSERT INTO label_skips (pair_id, labeller, created) VALUES (?, ?, ?)",
                    (int(pair_id), labeller, now_utc()),
                )
                return
            details = {"seconds": round(float(params["now"]) - claim[0], 3)}
            c.execute(
                "INSERT INTO labels (pair_id, judge, labeller, label, reason, details, created) "
                "VALUES (?, ?, ?, ?, '', ?, ?)",
                (int(pair_id), HUMAN, labeller, answer, json.dumps(details), now_utc()),
            )

    def undo(self, labeller: str) -> tuple[int, str] | None:
        """Remove `labeller`'s latest answer (label or skip) and hand that pair back to them.

        Returns:
            (pair id, the answer removed), or None when they have answered nothing.
        """
        params = self._params(labeller)
        with self.store.transaction() as c:
            last = c.execute(
                "SELECT pair_id, label, created FROM labels WHERE judge = 'human' AND labeller = :x "
                "UNION ALL SELECT pair_id, 'skip', created FROM label_skips WHERE labeller = :x "
                "ORDER BY created DESC LIMIT 1",
                params,
            ).fetchone()
            if last is None:
                return None
            pair_id, answer = int(last[0]), str(last[1])
            if answer == "skip":
                c.execute("DELETE FROM label_skips WHERE pair_id = ? AND labeller = ?", (pair_id, labeller))
            else:
                c.execute(
                    "DELETE FROM labels WHERE pair_id = ? AND judge = 'human' AND labeller = ?", (pair_id, labeller)
                )
            c.execute("DELETE FROM label_claims WHERE labeller = ?", (labeller,))
            self._hand_over(c, pair_id, labeller, float(params["now"]))
        return pair_id, answer

    def release(self, labeller: str) -> None:
        """Drop `labeller`'s claims (the page was closed): their pair goes to the next who asks."""
        check_labeller_name(labeller)
        with self.store.transaction() as c:
            c.execute("DELETE FROM label_claims WHERE labeller = ?", (labeller,))

    def progress(self, labeller: str) -> Progress:
        """`Progress` of `labeller` and of the store."""
        params = self._params(labeller)

        def one(query: str) -> int:
            return int(self.store.connection.execute(query, params).fetchone()[0])

        return Progress(
            labelled=one("SELECT COUNT(*) FROM labels WHERE judge = 'human' AND labeller = :x"),
            skipped=one("SELECT COUNT(*) FROM label_skips WHERE labeller = :x"),
            open=one(f"SELECT COUNT(*) FROM pairs p WHERE {_OPEN_TO_LABELLER}"),
            pairs=one("SELECT COUNT(*) FROM pairs WHERE decided_by = 'judge'"),
            done=one(
                "SELECT COUNT(*) FROM pairs p WHERE p.decided_by = 'judge' AND :k <= "
                "(SELECT COUNT(*) FROM labels l WHERE l.pair_id = p.pair_id AND l.judge = 'human')"
            ),
        )

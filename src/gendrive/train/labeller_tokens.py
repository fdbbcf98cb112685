"""Per-labeller access tokens of the labelling page, kept revocable in the preference store.

A labelling page bound to an interface other than loopback admits a request only with a live token; the token
names the labeller (a person cannot answer under another's name). A token is 32 random bytes (URL-safe base64),
shown once when it is issued; the store keeps only its SHA-256 (table `labeller_tokens`), so a copied store gives
nobody access. `revoke` ends every token of a labeller at once; the page checks the table on every request, so a
revocation from another process takes effect at the next request.
"""

from __future__ import annotations

import hashlib
import secrets

from gendrive.train.label_queue import check_labeller_name
from gendrive.train.preference_store import PreferenceStore, now_utc

_SCHEMA = (
    "CREATE TABLE IF NOT EXISTS labeller_tokens (sha256 TEXT PRIMARY KEY, labeller TEXT NOT NULL, "
    "created TEXT NOT NULL, revoked TEXT)"
)


def _digest(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def _ensure_table(store: PreferenceStore) -> None:
    tables = {r[0] for r in store.connection.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    if "labeller_tokens" not in tables:
        with store.transaction() as c:
            c.execute(_SCHEMA)


def issue(store: PreferenceStore, labeller: str) -> str:
    """A new token for `labeller` (their earlier ones stay valid until revoked); the only time it is seen."""
    check_labeller_name(labeller)
    _ensure_table(store)
    token = secrets.token_urlsafe(32)
    with store.transaction() as c:
        c.execute(
            "INSERT INTO labeller_tokens (sha256, labeller, created) VALUES (?, ?, ?)",
            (_digest(token), labeller, now_utc()),
        )
    return token


def revoke(store: PreferenceStore, labeller: str) -> int:
    """Revoke every live token of `labeller`; returns how many."""
    _ensure_table(store)
    with store.transaction() as c:
        cursor = c.execute(
            "UPDATE labeller_tokens SET revoked = ? WHERE labeller = ? AND revoked IS NULL", (now_utc(), labeller)
        )
    return cursor.rowcount


def labeller_of(store: PreferenceStore, token: str) -> str | None:
    """The labeller a live token names; None for an unknown or revoked token."""
    _ensure_table(store)
    row = store.connection.execute(
        "SELECT labeller FROM labeller_tokens WHERE sha256 = ? AND revoked IS NULL", (_digest(token),)
    ).fetchone()
    return None if row is None else str(row[0])

"""The preference store: generated scenes, their pairs and the labels of every judge and labeller, in SQLite.

Built by `gendrive prefs` (`gendrive.prefs`: generation, pair filters, judges) and read by the reward-model
trainer (`PreferenceStore.training_pairs`). A store is a folder:

* `prefs.sqlite`: the database, in WAL mode (readers never block the writer; several processes may label at once);
* `scenes/<name>.npz`: the arrays of one generated scene (`SCENE_ARRAYS`), written atomically before its row, its
  SHA-256 kept in the row and checked on every read.

Tables (every write is one transaction: a job killed at any moment leaves whole scenes, whole per-scene pair sets
and whole per-scene label sets, and a rerun carries on from what is committed):

* `meta`: the store kind and format, the feature config of every scene (a store is refused by a job whose feature
  config differs), and the settings of each stage (`generate`, `pairs`; a rerun with other settings is refused);
* `scenarios`: the source scenario of scenes, once per id, as `gendrive.data.serialize` bytes with their SHA-256
  (so the judges, the renderer and the labelling page need nothing but the store);
* `scenes`: one generated scene per (scenario id, step): its file, hash, the cache sample it was generated from
  and its generation statistics (JSON);
* `pairs`: two of a scene's samples (`a`, `b`), their ego-plan discrepancy, each side's collision and off-road
  flags, and which filter step decided the pair (`DECIDED_BY`); `filter_label` is the label a filter gave;
* `labels`: one per (pair, judge, labeller): 'A', 'B', 'tie' or 'failed' (with its reason), details (JSON) and
  a UTC timestamp;
* `failures`: items a stage could not process, with the reason (count in = count out + count failed); the
  transaction that stores an item's later success removes its failures, so the table lists what is still missing
  (stages `generate` and `pairs` by scene key, `judge.<judge>.<labeller>` by scene key);
* `label_claims`, `label_skips`, `labeller_tokens`: the labelling page's claims, skips and access tokens
  (`gendrive.train.label_queue`, `gendrive.train.labeller_tokens`; created on first use).

The store imports nothing above `gendrive.features` (the reward trainer in `gendrive.train` reads it).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sqlite3
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gendrive.data.errors import ReadError
from gendrive.features.spec import FeatureConfig

if TYPE_CHECKING:  # the store itself needs no torch: only `scene_arrays` takes a generation
    from gendrive.models.generator import Generation

KIND = "gendrive preference store"
FORMAT_VERSION = 1
DATABASE = "prefs.sqlite"
SCENES_DIR = "scenes"
#: the labels a judge or labeller may give
LABELS = ("A", "B", "tie", "failed")
#: which step of the paper's filter order (§III-D) decided a pair: `discrepancy` (dropped: the two ego plans are
#: too alike), `collision` / `off_road` (exactly one side fails that check; the other side is preferred),
#: `both_failed` (dropped: both sides fail a check), `judge` (left to the judges)
DECIDED_BY = ("discrepancy", "collision", "off_road", "both_failed", "judge")
#: prefix of the context sample's arrays in a scene file (`context.agents`, ...)
CONTEXT = "context."
#: the generated arrays of a scene file (S samples, N_a agents, T_f steps); the context sample's arrays (the
#: `gendrive.features.spec` keys, without a batch axis) are stored under `CONTEXT` + key
SCENE_ARRAYS = {
    "states": "(S, N_a, T_f, 4) float32 generated states (x, y [m], heading [rad], speed [m/s]), ego frame",
    "actions": "(S, N_a, T_f, 2) float32 generated actions (acceleration [m/s^2], yaw rate [rad/s])",
    "ego_dense": "(S, T_f x 5, 4) float32 the ego plans at every 0.1 s integration step, ego frame",
    "agent_valid": "(N_a,) bool: which generated agents are real (the rest is padding)",
    "anchors": "(S, 2) float32 the goal (x, y) [m] sample j was guided towards, ego frame",
}


def scene_arrays(context: dict[str, np.ndarray], scenes: Generation, row: int) -> dict[str, np.ndarray]:
    """A scene file's arrays (all of `SCENE_ARRAYS` but `anchors`): context `row`'s sample (the
    `gendrive.features.spec` keys, without a batch axis) under `CONTEXT` and its S generated futures, as numpy."""
    arrays = {CONTEXT + k: np.asarray(v) for k, v in context.items()}
    arrays.update(
        states=scenes.states[row].float().cpu().numpy(),
        actions=scenes.actions[row].float().cpu().numpy(),
        ego_dense=scenes.ego_dense[row].float().cpu().numpy(),
        agent_valid=scenes.agent_valid[row].cpu().numpy(),
    )
    return arrays


_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS scenarios (
    scenario_id TEXT PRIMARY KEY, source TEXT NOT NULL, payload BLOB NOT NULL, sha256 TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS scenes (
    scene_id INTEGER PRIMARY KEY, key TEXT NOT NULL UNIQUE,
    scenario_id TEXT NOT NULL REFERENCES scenarios(scenario_id), step INTEGER NOT NULL,
    split TEXT NOT NULL, sample_index INTEGER NOT NULL, file TEXT NOT NULL, sha256 TEXT NOT NULL,
    num_samples INTEGER NOT NULL, stats TEXT NOT NULL, created TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS pairs (
    pair_id INTEGER PRIMARY KEY, scene_id INTEGER NOT NULL REFERENCES scenes(scene_id),
    a INTEGER NOT NULL, b INTEGER NOT NULL, discrepancy REAL NOT NULL,
    a_collision INTEGER NOT NULL, a_off_road INTEGER NOT NULL, b_collision INTEGER NOT NULL,
    b_off_road INTEGER NOT NULL, decided_by TEXT NOT NULL, filter_label TEXT, created TEXT NOT NULL,
    UNIQUE (scene_id, a, b)
);
CREATE INDEX IF NOT EXISTS pairs_by_scene ON pairs (scene_id);
CREATE TABLE IF NOT EXISTS labels (
    label_id INTEGER PRIMARY KEY, pair_id INTEGER NOT NULL REFERENCES pairs(pair_id),
    judge TEXT NOT NULL, labeller TEXT NOT NULL, label TEXT NOT NULL CHECK (label IN ('A', 'B', 'tie', 'failed')),
    reason TEXT NOT NULL, details TEXT NOT NULL, created TEXT NOT NULL,
    UNIQUE (pair_id, judge, labeller)
);
CREATE TABLE IF NOT EXISTS failures (
    failure_id INTEGER PRIMARY KEY, stage TEXT NOT NULL, item TEXT NOT NULL, reason TEXT NOT NULL,
    created TEXT NOT NULL
);
"""


class StoreError(ValueError):
    """The folder is not a preference store, or not one this job may use (another feature config, other
    settings); the message says what differs and what to do."""


def now_utc() -> str:
    """The current UTC time, ISO 8601 with microseconds (the timestamps of every row)."""
    return datetime.now(UTC).isoformat(timespec="microseconds")


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_scene_file(path: str | Path, arrays: dict[str, np.ndarray]) -> str:
    """Write a scene's arrays (`SCENE_ARRAYS` and the `CONTEXT` sample) to `path` atomically; return its SHA-256.

    Raises:
        ValueError: a generated array is missing.
    """
    missing = [key for key in SCENE_ARRAYS if key not in arrays]
    if missing:
        raise ValueError(f"scene arrays lack {missing}")
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)
    os.replace(tmp, path)
    return file_sha256(path)


def read_scene_file(path: str | Path, sha256: str | None = None) -> dict[str, np.ndarray]:
    """A scene file's arrays, checked against its recorded SHA-256 when given.

    Raises:
        ReadError: missing, unreadable, or changed since it was recorded.
    """
    path = Path(path)
    if not path.is_file():
        raise ReadError(path, "scene file missing from the preference store (was the store folder copied whole?)")
    if sha256 is not None and file_sha256(path) != sha256:
        raise ReadError(path, "scene file changed since it was stored (SHA-256 differs); regenerate the scene")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {key: data[key] for key in data.files}
    except (OSError, ValueError) as exc:
        raise ReadError(path, f"not a readable scene file: {exc}") from exc


@dataclass(frozen=True)
class SceneRow:
    """A stored scene (a row of `scenes`).

    Attributes:
        scene_id: its id in the store.
        key: `<scenario id>@<step>`.
        scenario_id, step: the source scenario and the step the scene starts at.
        split, sample_index: the cache sample it was generated from.
        file: its arrays, relative to the store folder.
        sha256: the file's hash.
        num_samples: S.
        stats: generation statistics (JSON).
    """

    scene_id: int
    key: str
    scenario_id: str
    step: int
    split: str
    sample_index: int
    file: str
    sha256: str
    num_samples: int
    stats: dict[str, Any]


@dataclass(frozen=True)
class PairRow:
    """A drawn pair (a row of `pairs`); `a`, `b` index the scene's S samples, the flags are per side."""

    pair_id: int
    scene_id: int
    a: int
    b: int
    discrepancy: float
    a_collision: bool
    a_off_road: bool
    b_collision: bool
    b_off_road: bool
    decided_by: str
    filter_label: str | None


@dataclass(frozen=True)
class Label:
    """A judge's or labeller's answer on one pair.

    Attributes:
        pair_id: the pair.
        label: 'A', 'B', 'tie' or 'failed'.
        reason: why (always given for 'failed').
        details: what the judge based it on (scores, tokens, ...), JSON-serialisable.
    """

    pair_id: int
    label: str
    reason: str = ""
    details: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.label not in LABELS:
            raise ValueError(f"label must be one of {LABELS}, got {self.label!r}")
        if self.label == "failed" and not self.reason:
            raise ValueError("a failed label needs a reason")


@dataclass(frozen=True)
class TrainingPairs:
    """Decided pairs for the reward model (Eq. (4): the preferred scene S_a against the rejected S_r).

    C distinct scenes (generation contexts) hold S generated samples each; P pairs index into them.

    Attributes:
        pair_id: (P,) int64 store pair ids.
        scene_index: (P,) int64 row of each pair's scene in `contexts` / `scenes` / `agent_valid` / `scene_keys`.
        sample_a, sample_b: (P,) int64 which of the scene's S samples are side A and side B.
        preferred: (P,) int8: 0 (A preferred), 1 (B preferred), -1 (a tie; only with `include_ties`).
        decided_by: (P,) str: `judge`, or the filter step that decided the pair (`collision`, `off_road`).
        labeller: (P,) str: who labelled it (the judge's labeller; `filter` for filter-decided pairs).
        scene_keys: (C,) str `<scenario id>@<step>`.
        contexts: `gendrive.features.spec` key -> (C, ...) the context samples the scenes were generated from
            (e.g. `agents` (C, N, T_h, D_o), `map_points` (C, M, N_p, D_p), `frame` (C, 3)).
        scenes: (C, S, N_a, T_f, 4) float32 generated states (x, y [m], heading [rad], speed [m/s]), ego frame.
        agent_valid: (C, N_a) bool, real generated agents.
    """

    pair_id: np.ndarray
    scene_index: np.ndarray
    sample_a: np.ndarray
    sample_b: np.ndarray
    preferred: np.ndarray
    decided_by: np.ndarray
    labeller: np.ndarray
    scene_keys: np.ndarray
    contexts: dict[str, np.ndarray]
    scenes: np.ndarray
    agent_valid: np.ndarray

    def __len__(self) -> int:
        return len(self.pair_id)

    @property
    def states_a(self) -> np.ndarray:
        """(P, N_a, T_f, 4) side A's generated scene of every pair."""
        return self.scenes[self.scene_index, self.sample_a]

    @property
    def states_b(self) -> np.ndarray:
        """(P, N_a, T_f, 4) side B's generated scene of every pair."""
        return self.scenes[self.scene_index, self.sample_b]


def _config_differences(saved: dict[str, Any], wanted: dict[str, Any]) -> str:
    keys = sorted(set(saved) | set(wanted))
    return ", ".join(
        f"{k}: {saved.get(k)!r} here, {wanted.get(k)!r} asked" for k in keys if saved.get(k) != wanted.get(k)
    )


class PreferenceStore:
    """A preference store folder (see the module docstring). Use `open`; close with `close` or a `with` block.

    Attributes:
        root: the store folder.
        feature_config: the feature config of every scene in it.
    """

    def __init__(self, root: Path, connection: sqlite3.Connection, feature_config: FeatureConfig) -> None:
        self.root = root
        self.connection = connection
        self.feature_config = feature_config

    # -- opening ---------------------------------------------------------------------------------------------

    @classmethod
    def open(
        cls, root: str | Path, feature_config: FeatureConfig | None = None, create: bool = False
    ) -> PreferenceStore:
        """Open (or with `create`, create) the store in folder `root`.

        Args:
            root: the store folder.
            feature_config: the feature config the caller's scenes have; a store holding another one is refused.
                Required with `create` for a new store.
            create: create the store when the folder holds none.

        Raises:
            StoreError: no store there (and not `create`), a database of another kind, or another feature config.
        """
        root = Path(root)
        path = root / DATABASE
        if not path.exists():
            if not create:
                raise StoreError(
                    f"{root}: no preference store here (no {DATABASE}); create one with `gendrive prefs generate`"
                )
            if feature_config is None:
                raise StoreError(f"{root}: a new preference store needs the feature config of its scenes")
            (root / SCENES_DIR).mkdir(parents=True, exist_ok=True)
        connection = sqlite3.connect(path, timeout=60.0, isolation_level=None)
        try:
            connection.execute("PRAGMA journal_mode=WAL")
            connection.execute("PRAGMA synchronous=FULL")
            connection.execute("PRAGMA foreign_keys=ON")
            meta = cls._read_meta(connection, path)
            if not meta:
                if feature_config is None:
                    raise StoreError(f"{path}: an empty database, not a preference store")
                with _transaction(connection):
                    for statement in _SCHEMA.strip().split(";"):
                        if statement.strip():
                            connection.execute(statement)
                    meta = {
                        "kind": KIND,
                        "format_version": FORMAT_VERSION,
                        "feature_config": dataclasses.asdict(feature_config),
                        "created": now_utc(),
                    }
                    connection.executemany(
                        "INSERT INTO meta (key, value) VALUES (?, ?)", [(k, json.dumps(v)) for k, v in meta.items()]
                    )
            if meta.get("kind") != KIND:
                raise StoreError(f"{path}: not a preference store (its kind is {meta.get('kind')!r})")
            if meta.get("format_version") != FORMAT_VERSION:
                raise StoreError(
                    f"{path}: preference store format {meta.get('format_version')}, this gendrive reads "
                    f"{FORMAT_VERSION}"
                )
            try:
                saved = FeatureConfig.from_dict(meta["feature_config"])
            except (KeyError, TypeError, ValueError) as exc:
                raise StoreError(
                    f"{path}: the store's feature config is not one this gendrive reads ({exc}); it was built by "
                    "another version or for other features"
                ) from exc
            if feature_config is not None and saved != feature_config:
                diff = _config_differences(dataclasses.asdict(saved), dataclasses.asdict(feature_config))
                raise StoreError(
                    f"{root}: this preference store holds scenes of another feature config ({diff}); use another "
                    "store folder for these scenes, or the cache / model they were generated with"
                )
        except sqlite3.DatabaseError as exc:
            connection.close()
            raise StoreError(f"{path}: not a readable SQLite database ({exc})") from exc
        except StoreError:
            connection.close()
            raise
        return cls(root, connection, saved)

    @staticmethod
    def _read_meta(connection: sqlite3.Connection, path: Path) -> dict[str, Any]:
        tables = {r[0] for r in connection.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if not tables:
            return {}
        if "meta" not in tables:
            raise StoreError(f"{path}: an SQLite database without a meta table, not a preference store")
        return {k: json.loads(v) for k, v in connection.execute("SELECT key, value FROM meta")}

    def close(self) -> None:
        self.connection.close()

    def __enter__(self) -> PreferenceStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """One write transaction (BEGIN IMMEDIATE ... COMMIT, rolled back on an exception)."""
        with _transaction(self.connection):
            yield self.connection

    # -- settings --------------------------------------------------------------------------------------------

    def meta(self, key: str, default: Any = None) -> Any:
        row = self.connection.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return json.loads(row[0]) if row else default

    def check_settings(self, stage: str, settings: dict[str, Any]) -> None:
        """Record the settings of a stage on its first run; refuse a later run of it with other settings.

        Raises:
            StoreError: the stage ran here before with other settings (naming what differs).
        """
        settings = json.loads(json.dumps(settings))
        key = f"settings.{stage}"
        with self.transaction() as c:
            row = c.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
            if row is None:
                c.execute("INSERT INTO meta (key, value) VALUES (?, ?)", (key, json.dumps(settings)))
                return
        saved = json.loads(row[0])
        if saved != settings:
            diff = _config_differences(saved, settings)
            raise StoreError(
                f"{self.root}: `{stage}` ran in this store with other settings ({diff}); rerun it with the same "
                "settings to resume, or use another store folder"
            )

    # -- scenarios and scenes --------------------------------------------------------------------------------

    def scenario_ids(self) -> set[str]:
        return {r[0] for r in self.connection.execute("SELECT scenario_id FROM scenarios")}

    def add_scenarios(self, rows: Iterable[tuple[str, str, bytes]]) -> int:
        """Store source scenarios (scenario id, where it was read from, `encode_scenario` bytes) not yet stored."""
        values = [(sid, source, payload, hashlib.sha256(payload).hexdigest()) for sid, source, payload in rows]
        with self.transaction() as c:
            c.executemany("INSERT OR IGNORE INTO scenarios VALUES (?, ?, ?, ?)", values)
        return len(values)

    def scenario_payload(self, scenario_id: str) -> bytes:
        """The stored scenario's bytes (checked against their hash).

        Raises:
            StoreError: not stored, or its bytes no longer match their hash.
        """
        row = self.connection.execute(
            "SELECT payload, sha256 FROM scenarios WHERE scenario_id = ?", (scenario_id,)
        ).fetchone()
        if row is None:
            raise StoreError(f"{self.root}: scenario {scenario_id!r} is not in the store")
        if hashlib.sha256(row[0]).hexdigest() != row[1]:
            raise StoreError(f"{self.root}: the stored bytes of scenario {scenario_id!r} do not match their hash")
        return bytes(row[0])

    def scene_file(self, key: str) -> Path:
        """Where the arrays of scene `key` go (a name derived from the key, inside `scenes/`)."""
        return self.root / SCENES_DIR / f"{hashlib.sha1(key.encode()).hexdigest()[:20]}.npz"

    def scene_keys(self) -> set[str]:
        return {r[0] for r in self.connection.execute("SELECT key FROM scenes")}

    def add_scene(
        self,
        key: str,
        scenario_id: str,
        step: int,
        split: str,
        sample_index: int,
        file: Path,
        sha256: str,
        num_samples: int,
        stats: dict[str, Any],
    ) -> int:
        """Record a scene whose file is written (`write_scene_file`); returns its id."""
        with self.transaction() as c:
            cursor = c.execute(
                "INSERT INTO scenes (key, scenario_id, step, split, sample_index, file, sha256, num_samples, stats, "
                "created) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    key,
                    scenario_id,
                    int(step),
                    split,
                    int(sample_index),
                    str(Path(file).relative_to(self.root)),
                    sha256,
                    int(num_samples),
                    json.dumps(stats),
                    now_utc(),
                ),
            )
            c.execute("DELETE FROM failures WHERE stage = 'generate' AND item = ?", (key,))
        return int(cursor.lastrowid)

    def scenes(self, scene_ids: Sequence[int] | None = None) -> list[SceneRow]:
        """Stored scenes (all, or those of `scene_ids`), by id."""
        query = (
            "SELECT scene_id, key, scenario_id, step, split, sample_index, file, sha256, num_samples, stats FROM scenes"
        )
        rows = self.connection.execute(query + " ORDER BY scene_id").fetchall()
        wanted = None if scene_ids is None else set(int(i) for i in scene_ids)
        return [SceneRow(*r[:9], stats=json.loads(r[9])) for r in rows if wanted is None or r[0] in wanted]

    def scene_arrays(self, scene: SceneRow) -> dict[str, np.ndarray]:
        """The arrays of a stored scene (hash checked; `ReadError` naming the file otherwise)."""
        return read_scene_file(self.root / scene.file, scene.sha256)

    # -- pairs -----------------------------------------------------------------------------------------------

    def scenes_with_pairs(self) -> set[int]:
        return {r[0] for r in self.connection.execute("SELECT DISTINCT scene_id FROM pairs")}

    def add_pairs(self, scene_id: int, pairs: Sequence[dict[str, Any]]) -> None:
        """Record all the drawn pairs of one scene in one transaction (dicts with the `PairRow` fields but ids).

        Raises:
            ValueError: an unknown `decided_by`.
        """
        for p in pairs:
            if p["decided_by"] not in DECIDED_BY:
                raise ValueError(f"decided_by must be one of {DECIDED_BY}, got {p['decided_by']!r}")
        created = now_utc()
        with self.transaction() as c:
            c.executemany(
                "INSERT INTO pairs (scene_id, a, b, discrepancy, a_collision, a_off_road, b_collision, b_off_road, "
                "decided_by, filter_label, created) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [
                    (
                        int(scene_id),
                        int(p["a"]),
                        int(p["b"]),
                        float(p["discrepancy"]),
                        int(p["a_collision"]),
                        int(p["a_off_road"]),
                        int(p["b_collision"]),
                        int(p["b_off_road"]),
                        p["decided_by"],
                        p.get("filter_label"),
                        created,
                    )
                    for p in pairs
                ],
            )
            c.execute(
                "DELETE FROM failures WHERE stage = 'pairs' AND item = (SELECT key FROM scenes WHERE scene_id = ?)",
                (int(scene_id),),
            )

    def pairs(
        self, decided_by: str | None = None, scene_id: int | None = None, pair_id: int | None = None
    ) -> list[PairRow]:
        """Stored pairs (optionally only those one step decided, of one scene, or the one of `pair_id`), by id."""
        query, args = "SELECT " + ", ".join(f.name for f in dataclasses.fields(PairRow)) + " FROM pairs WHERE 1", []
        if pair_id is not None:
            query, args = query + " AND pair_id = ?", [*args, int(pair_id)]
        if decided_by is not None:
            query, args = query + " AND decided_by = ?", [*args, decided_by]
        if scene_id is not None:
            query, args = query + " AND scene_id = ?", [*args, int(scene_id)]
        rows = self.connection.execute(query + " ORDER BY pair_id", args).fetchall()
        return [
            PairRow(r[0], r[1], r[2], r[3], r[4], bool(r[5]), bool(r[6]), bool(r[7]), bool(r[8]), r[9], r[10])
            for r in rows
        ]

    def unlabelled_pairs(self, judge: str, labeller: str) -> list[PairRow]:
        """Pairs left to the judges (`decided_by = 'judge'`) without a label from (judge, labeller), by id."""
        labelled = {
            r[0]
            for r in self.connection.execute(
                "SELECT pair_id FROM labels WHERE judge = ? AND labeller = ?", (judge, labeller)
            )
        }
        return [p for p in self.pairs(decided_by="judge") if p.pair_id not in labelled]

    # -- labels ----------------------------------------------------------------------------------------------

    def add_labels(self, judge: str, labeller: str, labels: Sequence[Label], replace: bool = False) -> None:
        """Record labels of one judge and labeller in one transaction.

        Args:
            judge: the judge's name (`rules`, `pdm`, `vlm`, `human`, ...).
            labeller: who gave them (a person's name, a model, `auto`).
            labels: the labels.
            replace: overwrite an earlier label of the same (pair, judge, labeller); otherwise that is an error.

        Raises:
            sqlite3.IntegrityError: a label exists and not `replace`, or an unknown pair.
        """
        if not judge or not labeller:
            raise ValueError("labels need a judge and a labeller name")
        verb = "INSERT OR REPLACE" if replace else "INSERT"
        created = now_utc()
        with self.transaction() as c:
            c.executemany(
                f"{verb} INTO labels (pair_id, judge, labeller, label, reason, details, created) "
                "VALUES (?, ?, ?, ?, ?, ?, ?)",
                [(int(x.pair_id), judge, labeller, x.label, x.reason, json.dumps(x.details), created) for x in labels],
            )
            ids = ",".join(str(int(x.pair_id)) for x in labels) or "NULL"
            c.execute(
                "DELETE FROM failures WHERE stage = ? AND item IN (SELECT s.key FROM scenes s JOIN pairs p ON "
                f"p.scene_id = s.scene_id WHERE p.pair_id IN ({ids}))",
                (f"judge.{judge}.{labeller}",),
            )

    def labels(self, judge: str | None = None) -> list[dict[str, Any]]:
        """Every label (of one judge when given) as a dict of its columns, by id."""
        query = "SELECT pair_id, judge, labeller, label, reason, details, created FROM labels"
        rows = self.connection.execute(
            query + (" WHERE judge = ?" if judge else "") + " ORDER BY label_id", (judge,) if judge else ()
        ).fetchall()
        names = ("pair_id", "judge", "labeller", "label", "reason", "details", "created")
        return [{**dict(zip(names, r, strict=True)), "details": json.loads(r[5])} for r in rows]

    def side_scores(self, judge: str) -> dict[int, tuple[float, float]]:
        """pair id -> (score of side A, score of side B) that a scoring judge recorded in its labels' details
        (`score_a`, `score_b`; e.g. the `pdm` judge's PDM scores); pairs without both, and failed labels, left out.
        """
        rows = self.connection.execute(
            "SELECT pair_id, json_extract(details, '$.score_a'), json_extract(details, '$.score_b') FROM labels "
            "WHERE judge = ? AND label != 'failed'",
            (judge,),
        ).fetchall()
        return {int(p): (float(a), float(b)) for p, a, b in rows if a is not None and b is not None}

    # -- failures --------------------------------------------------------------------------------------------

    def add_failure(self, stage: str, item: str, reason: str) -> None:
        with self.transaction() as c:
            c.execute(
                "INSERT INTO failures (stage, item, reason, created) VALUES (?, ?, ?, ?)",
                (stage, item, reason, now_utc()),
            )

    def failures(self, stage: str | None = None) -> list[dict[str, str]]:
        query = "SELECT stage, item, reason, created FROM failures"
        rows = self.connection.execute(
            query + (" WHERE stage = ?" if stage else "") + " ORDER BY failure_id", (stage,) if stage else ()
        ).fetchall()
        return [dict(zip(("stage", "item", "reason", "created"), r, strict=True)) for r in rows]

    # -- the reward trainer's view ---------------------------------------------------------------------------

    def training_pairs(
        self,
        judge: str,
        labeller: str | None = None,
        include_filtered: bool = True,
        include_ties: bool = False,
    ) -> TrainingPairs:
        """The decided pairs of one judge, with the arrays of their scenes (see `TrainingPairs` for the shapes).

        Args:
            judge: whose labels decide the pairs the filters left to the judges.
            labeller: only this labeller's labels (None: every labeller's, one row per label; a pair two people
                labelled appears twice).
            include_filtered: also the pairs the collision / off-road filter decided (the paper's dataset holds
                them: they are the obvious failure cases), with `labeller` `filter`.
            include_ties: keep ties (`preferred` -1); 'failed' labels are never included.

        Returns:
            `TrainingPairs`, pairs ordered by pair id (filter-decided and judged pairs interleaved).
        """
        query = (
            "SELECT p.pair_id, p.scene_id, p.a, p.b, l.label, p.decided_by, l.labeller FROM pairs p JOIN labels l "
            "ON l.pair_id = p.pair_id WHERE p.decided_by = 'judge' AND l.judge = ? AND l.label != 'failed'"
        )
        args: list[Any] = [judge]
        if labeller is not None:
            query, args = query + " AND l.labeller = ?", [*args, labeller]
        rows = self.connection.execute(query, args).fetchall()
        if include_filtered:
            rows += self.connection.execute(
                "SELECT pair_id, scene_id, a, b, filter_label, decided_by, 'filter' FROM pairs "
                "WHERE filter_label IS NOT NULL"
            ).fetchall()
        rows = [r for r in rows if include_ties or r[4] != "tie"]
        rows.sort(key=lambda r: (r[0], r[6]))
        scene_ids = sorted({r[1] for r in rows})
        scenes = self.scenes(scene_ids)
        arrays = [self.scene_arrays(s) for s in scenes]
        row_of = {s.scene_id: i for i, s in enumerate(scenes)}
        shapes = self.feature_config.shapes()
        f = self.feature_config
        if arrays:
            contexts = {key: np.stack([a[CONTEXT + key] for a in arrays]) for key in shapes}
            generated = np.stack([a["states"] for a in arrays]).astype(np.float32)
            agent_valid = np.stack([a["agent_valid"] for a in arrays])
        else:
            contexts = {key: np.zeros((0, *shape)) for key, shape in shapes.items()}
            generated = np.zeros((0, 0, f.num_predicted, f.future_steps, f.future_dim), np.float32)
            agent_valid = np.zeros((0, f.num_predicted), bool)
        preferred = {"A": 0, "B": 1, "tie": -1}
        return TrainingPairs(
            pair_id=np.array([r[0] for r in rows], dtype=np.int64),
            scene_index=np.array([row_of[r[1]] for r in rows], dtype=np.int64),
            sample_a=np.array([r[2] for r in rows], dtype=np.int64),
            sample_b=np.array([r[3] for r in rows], dtype=np.int64),
            preferred=np.array([preferred[r[4]] for r in rows], dtype=np.int8),
            decided_by=np.array([r[5] for r in rows], dtype=str),
            labeller=np.array([r[6] for r in rows], dtype=str),
            scene_keys=np.array([s.key for s in scenes], dtype=str),
            contexts=contexts,
            scenes=generated,
            agent_valid=agent_valid,
        )


@contextmanager
def _transaction(connection: sqlite3.Connection) -> Iterator[None]:
    connection.execute("BEGIN IMMEDIATE")
    try:
        yield
    except BaseException:
        connection.execute("ROLLBACK")
        raise
    connection.execute("COMMIT")

"""`gendrive prefs info`: what a preference store holds, and how far its judges agree.

* scenes and generated samples, with the mean generation statistics (`gendrive.prefs.generate.scene_stats`);
* pairs per filter step (`DECIDED_BY`) and the filters' own A / B labels;
* labels per labeller column (`judge/labeller`): counts of A, B, tie and failed;
* the agreement matrix: for every two columns, the pairs both labelled (neither 'failed') and the share of them
  given the same label (ties included), and Cohen's kappa over the three answers A / B / tie;
* failures per stage.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gendrive.train.preference_store import DECIDED_BY, PreferenceStore

ANSWERS = ("A", "B", "tie")


def cohen_kappa(x: np.ndarray, y: np.ndarray) -> float | None:
    """Cohen's kappa of two labellers' answers (arrays of 'A' / 'B' / 'tie'); None when undefined."""
    if len(x) == 0:
        return None
    observed = float(np.mean(x == y))
    px = np.array([np.mean(x == a) for a in ANSWERS])
    py = np.array([np.mean(y == a) for a in ANSWERS])
    expected = float(px @ py)
    return None if expected >= 1.0 else (observed - expected) / (1.0 - expected)


def store_summary(store: PreferenceStore) -> dict[str, Any]:
    """The figures of the module docstring, JSON-serialisable."""
    scenes = store.scenes()
    stats = [s.stats for s in scenes]
    pairs = store.pairs()
    steps = {step: sum(p.decided_by == step for p in pairs) for step in DECIDED_BY}
    filter_labels = {side: sum(p.filter_label == side for p in pairs) for side in ("A", "B")}
    columns: dict[str, dict[int, str]] = {}
    for label in store.labels():
        columns.setdefault(f"{label['judge']}/{label['labeller']}", {})[label["pair_id"]] = label["label"]
    counts = {
        name: {a: sum(v == a for v in col.values()) for a in (*ANSWERS, "failed")} for name, col in columns.items()
    }
    agreement: dict[str, dict[str, dict[str, Any]]] = {}
    for a, col_a in columns.items():
        agreement[a] = {}
        for b, col_b in columns.items():
            common = sorted(p for p in col_a.keys() & col_b.keys() if "failed" not in (col_a[p], col_b[p]))
            x = np.array([col_a[p] for p in common], dtype=str)
            y = np.array([col_b[p] for p in common], dtype=str)
            agreement[a][b] = {
                "pairs": len(common),
                "agreement": float(np.mean(x == y)) if common else None,
                "kappa": cohen_kappa(x, y),
            }
    failures: dict[str, int] = {}
    for f in store.failures():
        failures[f["stage"]] = failures.get(f["stage"], 0) + 1
    return {
        "store": str(store.root),
        "feature_config": store.meta("feature_config"),
        "scenes": len(scenes),
        "samples": int(sum(s.num_samples for s in scenes)),
        "generation": {k: float(np.mean([s[k] for s in stats])) for k in stats[0]} if stats else {},
        "pairs": len(pairs),
        "pairs_by_step": steps,
        "filter_labels": filter_labels,
        "labels": counts,
        "agreement": agreement,
        "failures": failures,
        "settings": {k: store.meta(f"settings.{k}") for k in ("generate", "pairs")},
    }

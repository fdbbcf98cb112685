"""Where does a trained scene evaluator disagree with the judge it learned from? Held-out pairs, broken down.

Usage:
    python benchmarks/evaluator_errors.py --pairs runs/prefs-ema20k \
        --evaluator runs/reward-ema20k/checkpoints/step-00001200 [--judge rules] [--val-fraction 0.1] [--seed 0] \
        [--out benchmarks/results/evaluator_errors.json]

The held-out pairs are those `gendrive train reward` held out (`PairDataset.held_out` with the run's fraction and
seed: pass the run's; `--not-in STORE` leaves out the contexts another store holds). Over the decided ones it
reports the evaluator's pair accuracy (`gendrive.train.reward.pair_agreement`, equal scores counting 1/2, as in
val.json):

* of the filter-decided pairs, by what failed on the losing side: a collision only, leaving the road only, both;
* of the judge's pairs (`rules` or `pdm`: the judges whose labels record both sides' scores and sub-scores), by the
  score margin |score A - score B| and by the sub-score whose difference between the sides is the largest (what
  decided the pair).

Writes the JSON with the machine facts.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sqlite3
import time
from contextlib import closing
from pathlib import Path

import numpy as np
import torch

from gendrive.models.evaluator import SceneEvaluator
from gendrive.train.preference_store import DATABASE, PreferenceStore
from gendrive.train.reward import FILTER_JUDGE, PairDataset, Preference, pair_agreement
from machine_facts import machine

OUT = Path(__file__).parent / "results" / "evaluator_errors.json"
MARGINS = (0.05, 0.1, 0.2, 0.4, 1.0)  # bin edges of the judge's score margin (0.05: the default tie margin)


def score_differences(model: SceneEvaluator, pairs: PairDataset, rows: np.ndarray, batch: int = 64) -> np.ndarray:
    """(len(rows),) R(A) - R(B) of the pairs `rows`."""
    parts = []
    with torch.no_grad():
        for start in range(0, len(rows), batch):
            b = pairs.batch(rows[start : start + batch])
            score = model(b.context, b.scenes).score
            parts.append((score[:, 0] - score[:, 1]).numpy())
    return np.concatenate(parts) if parts else np.zeros(0)


def accuracy(correct: list[float] | np.ndarray) -> dict:
    """The mean of per-pair agreements (1 right, 0 wrong, 1/2 equal scores) and the pair count."""
    correct = np.asarray(correct, dtype=float)
    return {"pairs": len(correct), "accuracy": float(correct.mean()) if len(correct) else None}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pairs", type=Path, required=True, help="the preference store the evaluator trained on")
    parser.add_argument("--evaluator", type=Path, required=True, help="an evaluator checkpoint directory")
    parser.add_argument("--judge", default="rules")
    parser.add_argument("--val-fraction", type=float, default=0.1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--not-in",
        type=Path,
        help="leave out the held-out contexts this store also holds (one another evaluator trained on), so that two "
        "evaluators are compared on pairs neither saw",
    )
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    torch.set_num_threads(1)
    facts_before, started = machine(), time.perf_counter()

    pairs = PairDataset.from_store(args.pairs, judges=[args.judge])
    rows = np.flatnonzero(pairs.held_out(args.val_fraction, args.seed))
    rows = rows[pairs.preferred[rows] != Preference.TIE]
    if args.not_in is not None:
        with PreferenceStore.open(args.not_in) as other:
            seen = other.scene_keys()
        rows = rows[~np.isin(pairs.context_keys[pairs.context[rows]], list(seen))]
    model = SceneEvaluator.from_pretrained(args.evaluator).eval()
    diff = score_differences(model, pairs, rows)
    correct = pair_agreement(torch.from_numpy(diff), torch.from_numpy(pairs.preferred[rows])).numpy()
    keys = [(str(pairs.context_keys[pairs.context[r]]), int(pairs.sample_a[r]), int(pairs.sample_b[r])) for r in rows]

    with closing(sqlite3.connect(args.pairs / DATABASE)) as db:
        base = "FROM pairs p JOIN scenes s ON s.scene_id = p.scene_id"
        details = {
            (key, a, b): json.loads(text)
            for key, a, b, text in db.execute(
                f"SELECT s.key, p.a, p.b, l.details {base} JOIN labels l ON l.pair_id = p.pair_id WHERE l.judge = ?",
                (args.judge,),
            )
        }
        failed = {
            (key, a, b): (ac or bc, ao or bo)
            for key, a, b, ac, ao, bc, bo in db.execute(
                f"SELECT s.key, p.a, p.b, a_collision, a_off_road, b_collision, b_off_road {base} "
                "WHERE filter_label IS NOT NULL"
            )
        }

    judged = pairs.judge[rows] == args.judge
    by_failure: dict[str, list[float]] = {}
    for key, ok in zip(np.array(keys, dtype=object)[~judged], correct[~judged], strict=True):
        collision, off_road = failed[tuple(key)]
        kind = "collision and off-road" if collision and off_road else ("collision" if collision else "off-road")
        by_failure.setdefault(kind, []).append(float(ok))
    margins, deciding, judged_ok = [], [], correct[judged]
    for key in np.array(keys, dtype=object)[judged]:
        info = details[tuple(key)]
        margins.append(abs(info["score_a"] - info["score_b"]))
        gaps = {name: abs(info["a"][name] - info["b"][name]) for name in info["a"]}
        deciding.append(max(gaps, key=gaps.get))
    margins = np.asarray(margins)
    by_margin = {
        f"{lo:g}-{hi:g}": accuracy(judged_ok[(margins > lo) & (margins <= hi)])
        for lo, hi in itertools.pairwise(MARGINS)
    }
    by_metric = {
        name: accuracy(judged_ok[np.array(deciding) == name])
        for name in sorted(set(deciding), key=lambda m: -deciding.count(m))
    }

    report = {
        "command": "python benchmarks/evaluator_errors.py "
        + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items()),
        "evaluator_parameters": model.num_parameters(),
        "held_out_decided_pairs": len(rows),
        "held_out_contexts": len(set(pairs.context[rows].tolist())),
        FILTER_JUDGE: {**accuracy(correct[~judged]), "by_failure": {k: accuracy(v) for k, v in by_failure.items()}},
        args.judge: {**accuracy(judged_ok), "by_margin": by_margin, "by_deciding_metric": by_metric},
        "seconds": time.perf_counter() - started,
        "machine_before": facts_before,
        "machine_after": machine(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1) + "\n")
    print(json.dumps({k: report[k] for k in (FILTER_JUDGE, args.judge)}, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

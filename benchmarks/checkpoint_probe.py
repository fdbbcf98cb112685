"""What the open-loop checkpoint probes share (`lane_return.py`, `turn_fidelity.py`): the seeded validation batch
they all read and their result file, one entry per checkpoint, kept across runs.

Import it from a benchmark script (`from checkpoint_probe import ...`): the scripts run as
`python benchmarks/NAME.py`, so this folder is on `sys.path`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from gendrive.features.dataset import CachedSamples


def validation_batch(cache: str, samples: int, seed: int) -> dict[str, torch.Tensor]:
    """`samples` validation samples of `cache` (all when it has fewer), drawn with `seed`, in cache order."""
    data = CachedSamples(cache, "val")
    rows = np.sort(np.random.default_rng(seed).choice(len(data), min(samples, len(data)), replace=False))
    return {k: torch.as_tensor(v) for k, v in data.read(rows).items()}


def write_runs(out: Path, settings: dict, machine: dict, results: list[dict]) -> None:
    """Write `out` with these results, replacing a stored entry of the same checkpoint and keeping the others."""
    previous = json.loads(out.read_text()) if out.exists() else {}
    runs = {r["checkpoint"]: r for r in previous.get("runs", [])} | {r["checkpoint"]: r for r in results}
    out.write_text(json.dumps({"settings": settings, "machine": machine, "runs": list(runs.values())}, indent=2) + "\n")

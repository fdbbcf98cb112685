"""Published checkpoints shipped with the package, loaded by name: `--checkpoint pretrained:NAME`.

A published checkpoint is a folder `gendrive/models/weights/NAME/` holding

- `model.safetensors`: the weights, stored in fp16 when `export_pretrained(..., fp16=True)` (the model's float32
  parameters take them back exactly as rounded: `load_state_dict` copies with a cast);
- `config.json`: the resolved model config (features included) and the training arguments, as every checkpoint;
- `recipe.json`: where the weights came from: the run, its step, the data recipe and the exact commands that
  reproduce it, and the validation figures of that step;
- `training_log.jsonl`: the run's logged scalars, so the curve behind the weights ships with them.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from gendrive.data.errors import ReadError

PREFIX = "pretrained:"
#: the published base generator the preference and fine-tuning stages start from by default (and the demo shows)
DEFAULT_PRETRAINED = "sumo-small-v2"
WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
WEIGHTS_FILE = "model.safetensors"
CONFIG_FILE = "config.json"
RECIPE_FILE = "recipe.json"
LOG_FILE = "training_log.jsonl"


def available_pretrained() -> list[str]:
    """Names of the published checkpoints."""
    if not WEIGHTS_DIR.is_dir():
        return []
    return sorted(p.name for p in WEIGHTS_DIR.iterdir() if (p / WEIGHTS_FILE).is_file())


def is_pretrained(spec: str | Path) -> bool:
    return str(spec).startswith(PREFIX)


def pretrained_path(spec: str) -> Path:
    """The folder of `pretrained:NAME`.

    Raises:
        ReadError: no published checkpoint of that name (the message lists the ones there are).
    """
    name = str(spec)[len(PREFIX) :] if is_pretrained(spec) else str(spec)
    folder = WEIGHTS_DIR / name
    if not (folder / WEIGHTS_FILE).is_file():
        names = ", ".join(available_pretrained()) or "none"
        raise ReadError(folder, f"no published checkpoint {name!r} (published: {names})")
    return folder


def export_pretrained(checkpoint: str | Path, name: str, recipe: dict[str, Any], fp16: bool = True) -> Path:
    """Publish a training checkpoint as `pretrained:NAME` (see the module docstring).

    Args:
        checkpoint: a checkpoint directory (`model.safetensors` + `config.json`).
        name: the published name (a folder name).
        recipe: where the weights came from (written to `recipe.json`, with the source checkpoint's path).
        fp16: store the weights in float16 (half the size; the rounding is the only change).

    Returns:
        The published folder.
    """
    from safetensors.torch import load_file, save_file  # torch only when exporting: the CLI imports this module

    checkpoint = Path(checkpoint)
    weights = load_file(checkpoint / WEIGHTS_FILE)
    if fp16:
        weights = {k: v.half() if v.is_floating_point() else v for k, v in weights.items()}
    folder = WEIGHTS_DIR / name
    folder.mkdir(parents=True, exist_ok=True)
    save_file({k: v.contiguous() for k, v in weights.items()}, folder / WEIGHTS_FILE)
    shutil.copyfile(checkpoint / CONFIG_FILE, folder / CONFIG_FILE)
    run = checkpoint.parent.parent  # RUN/checkpoints/step-XXXXXXXX
    metrics = run / "metrics.jsonl"
    if metrics.is_file():
        shutil.copyfile(metrics, folder / LOG_FILE)
    stored = {"source_checkpoint": str(checkpoint), "weights_dtype": "float16" if fp16 else "float32", **recipe}
    (folder / RECIPE_FILE).write_text(json.dumps(stored, indent=2) + "\n")
    return folder

"""Training checkpoints: safetensors + JSON only (no pickle), written atomically, the latest one found on resume.

A checkpoint is a directory `RUN/checkpoints/step-00001000/` holding

- `model.safetensors` and `config.json` (`GenDrive.save_pretrained`: the resolved model config, plus the training
  arguments under "train"), so that `GenDrive.from_pretrained(checkpoint)` loads it directly;
- `optimizer.safetensors` (every tensor of the optimizer state) and `optimizer.json` (the rest: param groups and
  the non-tensor state entries);
- `state.json` (the training step and anything else the loop wants back);
- with a weight average (`gendrive.train.weight_average`), `model.safetensors` holds the average, the weights to
  plan with, and `online.safetensors` the optimizer's own weights, which a resumed run trains on.

It is written into `step-XXXXXXXX.tmp/` and renamed into place, so a directory without the suffix is complete.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from gendrive.data.errors import ReadError
from gendrive.features.spec import FeatureConfig
from gendrive.models.config import ModelConfig, config_differences
from gendrive.models.generator import WEIGHTS_FILE, GenDrive, load_weights, read_weights, save_weights
from gendrive.models.growth import grow_state, grows
from gendrive.models.hub import is_pretrained, pretrained_path

PREFIX = "step-"
ONLINE_WEIGHTS = "online.safetensors"


def checkpoint_dir(run: str | Path, step: int) -> Path:
    return Path(run) / "checkpoints" / f"{PREFIX}{step:08d}"


def save_checkpoint(
    run: str | Path,
    step: int,
    model: GenDrive,
    optimizer: torch.optim.Optimizer,
    config: dict[str, Any],
    state: dict[str, Any],
    keep: int = 3,
    average: torch.nn.Module | None = None,
) -> Path:
    """Write the checkpoint of `step` and delete all but the `keep` newest ones.

    Args:
        run: the run directory.
        step: optimizer steps done.
        model: the (unwrapped) model.
        optimizer: its optimizer.
        config: extra sections of `config.json` (e.g. {"train": ...}).
        state: JSON-serialisable training state.
        keep: checkpoints to keep (0 keeps all).
        average: the weight average, written as the checkpoint's model (`model` then goes to online.safetensors).

    Returns:
        The checkpoint directory.
    """
    final = checkpoint_dir(run, step)
    tmp = final.with_name(final.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    (model if average is None else average).save_pretrained(tmp, extra_config=config)
    if average is not None:
        save_weights(model, tmp / ONLINE_WEIGHTS)
    tensors, meta = _flatten_optimizer(optimizer.state_dict())
    save_file(tensors, tmp / "optimizer.safetensors")
    (tmp / "optimizer.json").write_text(json.dumps(meta))
    (tmp / "state.json").write_text(json.dumps({"step": step, **state}, indent=2) + "\n")
    shutil.rmtree(final, ignore_errors=True)
    tmp.rename(final)
    if keep > 0:
        for old in list_checkpoints(run)[:-keep]:
            shutil.rmtree(old, ignore_errors=True)
    return final


def list_checkpoints(run: str | Path) -> list[Path]:
    """Complete checkpoints of a run, oldest first."""
    folder = Path(run) / "checkpoints"
    if not folder.is_dir():
        return []
    found = [
        p for p in folder.iterdir() if p.is_dir() and p.name.startswith(PREFIX) and p.name[len(PREFIX) :].isdigit()
    ]
    return sorted(found, key=lambda p: int(p.name[len(PREFIX) :]))


def latest_checkpoint(run: str | Path) -> Path | None:
    found = list_checkpoints(run)
    return found[-1] if found else None


def check_cache_features(model: FeatureConfig, cache: FeatureConfig, checkpoint: str | Path, data: str) -> None:
    """Refuse a cache whose samples are not the ones the model of `checkpoint` reads.

    Raises:
        ValueError: naming the feature fields that differ.
    """
    differences = config_differences(model, cache)
    if differences:
        raise ValueError(
            f"{checkpoint}: the model reads other samples than the cache {data} holds ({'; '.join(differences)}); "
            "cache the data with the model's feature config"
        )


def load_init_weights(model: GenDrive, init: Path, init_config: ModelConfig) -> None:
    """A warm start (`train base --init`): the weights of checkpoint `init` (the weight average where its run kept
    one) into `model`; a model with more encoder layers or denoiser blocks than `init_config` is grown from them
    (`gendrive.models.growth`). Other config changes that keep the weights' shapes (dropout, loss weights) apply.

    Raises:
        ReadError: weights that cannot be read or do not fit the model.
        ValueError: a deeper model that cannot be grown from them (the reason named).
    """
    if not grows(init_config, model.config):
        load_weights(model, init / WEIGHTS_FILE)
        return
    source = read_weights(init / WEIGHTS_FILE)
    try:
        grown = grow_state(source, init_config, model.state_dict(), model.config)
    except ValueError as exc:
        raise ValueError(f"--init {init}: {exc}") from exc
    model.load_state_dict(grown)


def load_checkpoint(
    path: str | Path,
    model: GenDrive,
    optimizer: torch.optim.Optimizer | None = None,
    average: torch.nn.Module | None = None,
) -> dict:
    """Load weights (and optimizer state, and the weight average) into existing objects; returns `state.json`.

    `model` gets the optimizer's weights (online.safetensors when the checkpoint has them, else model.safetensors);
    `average` gets model.safetensors, so an average started on a run saved without one starts from its weights.
    """
    path = Path(path)
    try:
        online = path / ONLINE_WEIGHTS
        model.load_state_dict(load_file(online if online.exists() else path / "model.safetensors"))
        if average is not None:
            average.load_state_dict(load_file(path / "model.safetensors"))
        if optimizer is not None:
            meta = json.loads((path / "optimizer.json").read_text())
            optimizer.load_state_dict(_unflatten_optimizer(load_file(path / "optimizer.safetensors"), meta))
        return json.loads((path / "state.json").read_text())
    except (OSError, ValueError, KeyError, RuntimeError) as exc:
        raise ReadError(path, f"cannot resume from this checkpoint: {exc}") from exc


def _flatten_optimizer(state_dict: dict) -> tuple[dict[str, torch.Tensor], dict]:
    tensors, plain = {}, {}
    for index, entries in state_dict["state"].items():
        for name, value in entries.items():
            if isinstance(value, torch.Tensor):
                tensors[f"{index}.{name}"] = value.detach().cpu().contiguous()
            else:
                plain[f"{index}.{name}"] = value
    return tensors, {"param_groups": state_dict["param_groups"], "plain": plain}


def _unflatten_optimizer(tensors: dict[str, torch.Tensor], meta: dict) -> dict:
    state: dict[int, dict[str, Any]] = {}
    for key, value in [*tensors.items(), *meta["plain"].items()]:
        index, name = key.split(".", 1)
        state.setdefault(int(index), {})[name] = value
    # JSON turned tuples (AdamW's betas) into lists; every list-valued hyperparameter but "params" was a tuple
    groups = [
        {k: tuple(v) if isinstance(v, list) and k != "params" else v for k, v in g.items()}
        for g in meta["param_groups"]
    ]
    return {"state": state, "param_groups": groups}


def resolve_checkpoint(path: str | Path) -> Path:
    """The checkpoint directory of `path`: a published checkpoint for `pretrained:NAME` (`gendrive.models.hub`),
    itself when it holds `model.safetensors`, else the newest checkpoint of the run directory `path`.

    Raises:
        ReadError: none of these.
    """
    if is_pretrained(path):
        return pretrained_path(str(path))
    path = Path(path)
    if (path / WEIGHTS_FILE).is_file():
        return path
    latest = latest_checkpoint(path)
    if latest is None:
        raise ReadError(path, f"no {WEIGHTS_FILE} and no checkpoints/step-* inside: not a gendrive checkpoint or run")
    return latest

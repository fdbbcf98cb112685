"""`ModelConfig`: every size and constant of the Gen-Drive generator, with the paper's and a small CPU preset.

The sample sizes (N, M, N_p, R, N_a, T_h, T_f) live in the nested `gendrive.features.FeatureConfig`, so that a
model and the samples it reads are always described by one object. `apply_overrides` turns `--set key=value`
strings (dotted for nested fields: `features.num_agents=64`) into a new frozen config.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from dataclasses import dataclass, field
from typing import Any, ClassVar, TypeVar

from gendrive.features.spec import SMALL, FeatureConfig

T = TypeVar("T")


#: the shared layers' sizes of the `small` presets (width, heads, k, relation MLP; `gendrive.features.SMALL` samples)
SMALL_LAYERS: dict[str, Any] = {
    "features": SMALL,
    "d_model": 64,
    "num_heads": 4,
    "dropout": 0.0,
    "knn": 32,
    "relation_hidden": 64,
}


@dataclass(frozen=True)
class LayerSizes:
    """Sizes and constants of the layers the generator and the scene evaluator share (`gendrive.models.encoder`).

    Defaults are the paper's (§III-F "Model Parameters"); where the paper is silent the value comes from VBD
    (Huang et al. 2024, repository qiaozhijian/VBD, config/VBD.yaml) and says so.

    Attributes:
        features: the sample sizes (N, M, N_p, R, N_a, T_h, T_f and the sampling intervals).
        d_model: D, the hidden width of every token.
        num_heads: attention heads (8 as in VBD's modules.py).
        mlp_ratio: hidden width of the MLPs as a multiple of D (4, as in VBD).
        dropout: dropout on attention outputs and MLPs (0.1, as in VBD).
        knn: each query-centric token attends to its `knn` nearest scene elements (agents and polylines, by the
            distance between their anchor points), itself included; the denoiser's agent-scene cross-attention
            uses the same neighbours. The paper does not state a neighbourhood; QCNet and VBD bound it to keep the
            pairwise cost linear in N + M. 64 at paper size: (N+M) x 64 pairs instead of (N+M)^2 = 450^2.
        fourier_bands: Fourier frequency bands per relative-position coordinate.
        relation_hidden: hidden width of the relative-pose embedding MLP (Fourier features -> hidden -> D); it runs
            on every (element, neighbour) pair, (N+M) x knn = 28,800 pairs at paper size, so it is kept narrow.
        relation_wavelengths: (shortest, longest) Fourier wavelength for relative positions [m].
        heading_harmonics: harmonics n of cos(n Δheading), sin(n Δheading) in the relation features.
        position_scale: positions are divided by this before entering a network [m].
        speed_scale: speeds are divided by this before entering any network [m/s].
    """

    features: FeatureConfig = field(default_factory=FeatureConfig)
    d_model: int = 256
    num_heads: int = 8
    mlp_ratio: int = 4
    dropout: float = 0.1
    knn: int = 64
    fourier_bands: int = 8
    relation_hidden: int = 128
    relation_wavelengths: tuple[float, float] = (2.0, 400.0)
    heading_harmonics: int = 3
    position_scale: float = 20.0
    speed_scale: float = 10.0

    #: the names `preset` accepts, each a classmethod of the config
    PRESETS: ClassVar[tuple[str, ...]] = ("paper", "small")

    def __post_init__(self) -> None:
        if self.d_model % self.num_heads:
            raise ValueError(f"d_model {self.d_model} is not divisible by num_heads {self.num_heads}")
        if self.knn < 1:
            raise ValueError("knn must be positive")

    def layer_sizes(self) -> dict[str, Any]:
        """This config's `LayerSizes` fields by name."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(LayerSizes)}

    @classmethod
    def preset(cls: type[L], name: str) -> L:
        """One of `PRESETS` by name."""
        if name not in cls.PRESETS:
            raise ValueError(f"unknown {cls.__name__} preset {name!r}; choose one of {sorted(cls.PRESETS)}")
        return getattr(cls, name)()

    def to_dict(self) -> dict[str, Any]:
        return config_to_dict(self)

    @classmethod
    def from_dict(cls: type[L], data: dict[str, Any]) -> L:
        return config_from_dict(cls, data)


L = TypeVar("L", bound=LayerSizes)


@dataclass(frozen=True)
class ModelConfig(LayerSizes):
    """Sizes and constants of the scene encoder, denoiser, dynamics and diffusion schedule (and, from
    `LayerSizes`, of the layers they are built from).

    Attributes:
        encoder_layers: query-centric Transformer encoder layers (6).
        decoder_layers: denoiser blocks (6), each [agent-future self-attention, agent-scene cross-attention,
            ego-route cross-attention, MLP].
        diffusion_steps: K, the number of diffusion steps (10), with the paper's cosine noise schedule.
        cosine_offset: s of the cosine schedule (0.008, Nichol & Dhariwal 2021).
        max_beta: clip of each beta_k (0.999, Nichol & Dhariwal 2021).
        clip_sample: the predicted clean actions are clipped to [-clip_sample, clip_sample] (normalised units) in
            each reverse step (VBD's `clamp_value` 5.0); 0 disables it.
        action_mean: mean of (acceleration [m/s^2], yaw rate [rad/s]) for normalisation (VBD: 0, 0).
        action_std: std of (acceleration [m/s^2], yaw rate [rad/s]) for normalisation (VBD: 1.0, 0.15).
        integration_dt: the dynamics model integrates each held action at this step [s] (0.1).
        ego_loss_weight: weight of the ego's steps in the Eq. (3) loss relative to the other agents' (1: Eq. (3)
            as the paper writes it, the default; other values are a stated deviation, see `denoising_loss`).
    """

    encoder_layers: int = 6
    decoder_layers: int = 6
    diffusion_steps: int = 10
    cosine_offset: float = 0.008
    max_beta: float = 0.999
    clip_sample: float = 5.0
    action_mean: tuple[float, float] = (0.0, 0.0)
    action_std: tuple[float, float] = (1.0, 0.15)
    integration_dt: float = 0.1
    ego_loss_weight: float = 1.0

    PRESETS: ClassVar[tuple[str, ...]] = ("paper", "medium", "small")

    def __post_init__(self) -> None:
        super().__post_init__()
        substeps = self.features.future_interval / self.integration_dt
        if abs(substeps - round(substeps)) > 1e-6 or round(substeps) < 1:
            raise ValueError(
                f"future_interval {self.features.future_interval} s is not a multiple of integration_dt "
                f"{self.integration_dt} s"
            )
        if self.features.num_predicted > self.features.num_agents:
            raise ValueError("num_predicted (N_a) cannot exceed num_agents (N)")
        if self.ego_loss_weight <= 0:
            raise ValueError(f"ego_loss_weight must be positive, got {self.ego_loss_weight}")
        if self.diffusion_steps < 1:
            raise ValueError("diffusion_steps must be positive")

    @property
    def substeps(self) -> int:
        """Integration steps per held action (0.5 s / 0.1 s = 5)."""
        return round(self.features.future_interval / self.integration_dt)

    @classmethod
    def paper(cls) -> ModelConfig:
        """The paper's sizes: 6 + 6 layers, D = 256, N = 100, M = 350, R = 30, N_a = 50, T_f = 10, K = 10."""
        return cls()

    @classmethod
    def medium(cls) -> ModelConfig:
        """Between `small` and `paper` (not in the paper): `small`'s samples, D = 128, 8 heads, 4 + 4 layers and
        k = 64 neighbours (2.4 M parameters against small's 0.35 M and paper's 13.7 M)."""
        return cls(**(SMALL_LAYERS | {"d_model": 128, "num_heads": 8, "knn": 64}), encoder_layers=4, decoder_layers=4)

    @classmethod
    def small(cls) -> ModelConfig:
        """A model that trains on a 2-core CPU in minutes, on `gendrive.features.SMALL` samples."""
        return cls(**SMALL_LAYERS, encoder_layers=2, decoder_layers=2)


@dataclass(frozen=True)
class EvaluatorConfig(LayerSizes):
    """Sizes and constants of the scene evaluator R (§III-B "Scene Evaluator", `gendrive.models.evaluator`).

    The paper gives the depths (§III-F: 3 query-centric encoder layers, 3 cross-attention decoder layers); where it
    is silent the width and the attention constants are the generator's (`LayerSizes`), which the evaluator's
    layers are built from (`layer_config`). Its `features` are the sample sizes of the generator whose scenes are
    scored (N_a, T_f, M, N_p, ...): a trained evaluator takes them from its generator; `position_scale` also sets
    the units the reconstructed ego positions are predicted in.

    Attributes:
        encoder_layers: query-centric encoder layers over the N_a + M tokens of each scene (3).
        decoder_layers: cross-attention layers, the ego's token attending to its scene's N_a + M tokens (3).
        future_relations: a deviation, off in the paper's config: the decoder's relation of each element to the ego
            also embeds that element's pose in the ego's frame at every future step (max over the steps), see
            `gendrive.models.evaluator.time_aligned_poses`; the paper's decoder sees the poses at t only.
        route: off in the paper's config: the decoder's ego token also attends to the R route polylines (the
            paper's evaluator reads agents and "the vector map"; its route polylines are listed with the map).
    """

    encoder_layers: int = 3
    decoder_layers: int = 3
    future_relations: bool = False
    route: bool = False

    def __post_init__(self) -> None:
        if self.encoder_layers < 1 or self.decoder_layers < 1:
            raise ValueError("the evaluator needs at least one encoder and one decoder layer")
        self.layer_config()  # the shared layers' own checks (width divisible by heads, k >= 1, ...)

    def layer_config(self) -> ModelConfig:
        """The `ModelConfig` the shared layers of `gendrive.models.encoder` are built from, with this config's
        `LayerSizes`. Its `features.history_steps` is T_f: the evaluator runs the generator's trajectory encoder
        over the T_f future states of each agent."""
        features = dataclasses.replace(self.features, history_steps=self.features.future_steps)
        return ModelConfig(**(self.layer_sizes() | {"features": features}))

    @classmethod
    def paper(cls) -> EvaluatorConfig:
        """The paper's depths (3 + 3 layers) at the generator's paper width (D = 256) and sample sizes."""
        return cls()

    @classmethod
    def small(cls) -> EvaluatorConfig:
        """The paper's depths at the small generator's width, on `gendrive.features.SMALL` samples."""
        return cls(**SMALL_LAYERS)


def config_differences(expected: Any, actual: Any) -> list[str]:
    """The fields where two (nested) config dataclasses differ, as `dotted.name: expected != actual` lines."""
    a, b = _flatten(config_to_dict(expected)), _flatten(config_to_dict(actual))
    return [f"{key}: {a.get(key)!r} != {b.get(key)!r}" for key in sorted(set(a) | set(b)) if a.get(key) != b.get(key)]


def _flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def config_to_dict(config: Any) -> dict[str, Any]:
    """A (nested) dataclass as a JSON-serialisable dict."""
    return json.loads(json.dumps(dataclasses.asdict(config)))


def config_from_dict(cls: type[T], data: dict[str, Any]) -> T:
    """Rebuild a (nested) frozen dataclass from `config_to_dict` output; unknown keys raise `ValueError`."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"{cls.__name__} has no field(s) {sorted(unknown)}")
    kwargs = {}
    for name, value in data.items():
        kind = hints[name]
        if kind is FeatureConfig:  # it knows what a field missing from an old saved config means
            kwargs[name] = FeatureConfig.from_dict(value)
        elif dataclasses.is_dataclass(kind):
            kwargs[name] = config_from_dict(kind, value)
        elif typing.get_origin(kind) is tuple:
            kwargs[name] = tuple(value)
        else:
            kwargs[name] = value
    return cls(**kwargs)


def _parse(kind: Any, text: str, key: str) -> Any:
    """Parse one `--set` value as the field's type (bool, int, float, str, homogeneous tuples, optional)."""
    origin = typing.get_origin(kind)
    try:
        if kind is bool:
            if text.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError(text)
            return text.lower() in ("true", "1", "yes")
        if kind in (int, float, str):
            return kind(text)
        if origin is tuple:
            args = typing.get_args(kind)
            parts = [p.strip() for p in text.strip("()[] ").split(",") if p.strip()]
            if args[-1] is not Ellipsis and len(parts) != len(args):
                raise ValueError(f"expected {len(args)} comma-separated values")
            return tuple(_parse(args[0], p, key) for p in parts)
        if origin in (typing.Union, types.UnionType):
            if text.lower() in ("none", "null"):
                return None
            return _parse(next(a for a in typing.get_args(kind) if a is not type(None)), text, key)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"--set {key}={text}: cannot parse as {kind}: {exc}") from exc
    raise ValueError(f"--set {key}: fields of type {kind} cannot be set from the command line")


def apply_overrides(config: T, overrides: list[str] | tuple[str, ...]) -> T:
    """Return `config` with `key=value` overrides applied; dotted keys reach nested dataclasses.

    Example:
        >>> cfg = apply_overrides(ModelConfig.small(), ["d_model=96", "features.num_agents=48"])
        >>> cfg.d_model, cfg.features.num_agents
        (96, 48)
    """
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"--set expects key=value, got {item!r}")
        key, text = item.split("=", 1)
        config = _override_one(config, key.strip().split("."), text.strip(), key.strip())
    return config


def _override_one(config: T, path: list[str], text: str, key: str) -> T:
    hints = typing.get_type_hints(type(config))
    names = [f.name for f in dataclasses.fields(config)]
    name = path[0]
    if name not in names:
        raise ValueError(f"--set {key}: {type(config).__name__} has no field {name!r} (fields: {', '.join(names)})")
    if len(path) > 1:
        child = getattr(config, name)
        if not dataclasses.is_dataclass(child):
            raise ValueError(f"--set {key}: {name!r} is not a nested config")
        return dataclasses.replace(config, **{name: _override_one(child, path[1:], text, key)})
    return dataclasses.replace(config, **{name: _parse(hints[name], text, key)})

"""Ego-state perturbation of training batches: teach the generator to steer back to its lane.

Why (a deviation from the paper, which trains on nuPlan without augmentation, §III-F): SUMO's vehicles drive on
their lane centrelines exactly, so a model trained on SUMO alone never sees an ego off its lane and never learns to
return. Measured on 256 validation samples of the 10k-scenario cache with `pretrained:sumo-small-v1`: with the ego
moved 1 m to the side, its generated 5 s end point moves back by 0.14-0.40 m only (the log would have it return
the whole metre), and in closed loop on the SUMO benchmark the ego drifts off the road in 54% of the scenarios
(85% of the high-speed ones). Closed-loop driving policies learnt by imitation correct this with perturbed start
states whose targets return to the log (ChauffeurNet, Bansal et al. 2019 §4.1; PlanTF, Cheng et al. 2024,
"state perturbation").

The transform, per selected sample, with a random pose P = (0, δy, δθ) in the old ego frame:

* the ego is placed at P: P becomes the new ego frame (origin at the ego's box centre, x forward). The ego's whole
  history moves with it (it has been driving beside its lane), so in the new frame it is unchanged;
* everything else (other agents' histories and futures, map and route polylines) is mapped into the new frame:
  p' = R(-δθ) (p - (0, δy)), heading' = heading - δθ, velocities rotated by -δθ; padding stays as it was;
* the ego's target future returns to the log: in the old frame, q_i = s_i x_i + (1 - s_i) P∘x_i with x_i the
  logged position at t_i = i Δ, P∘x_i the log carried along at the perturbed pose, and the smoothstep
  s_i = 3u² - 2u³, u = min(t_i / T_r, 1) (T_r = `return_s`): the target starts at the ego and is back on the log
  by T_r. Its headings are the logged ones turned by the change of the path's direction
  (atan2 of the central differences of q minus those of x), its speeds the logged ones; then q is mapped into
  the new frame as the rest;
* `frame` becomes the global pose of the new frame, so everything still maps back to the same global points.

Only moving egos (speed >= `min_speed` at t) with a fully observed future are perturbed: a unicycle at rest cannot
step sideways.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import Tensor

from gendrive.features.spec import AgentFeature, FutureFeature, MapFeature
from gendrive.models.frames import rotate, wrap_angle


@dataclass(frozen=True)
class EgoPerturbation:
    """How training batches are perturbed (module docstring); `probability` 0 turns it off.

    Attributes:
        probability: share of the (eligible) samples perturbed.
        lateral: δy ~ U(-lateral, lateral) [m].
        heading: δθ ~ U(-heading, heading) [rad].
        return_s: T_r, when the target is back on the log [s].
        min_speed: egos slower than this at t are left alone [m/s].
    """

    probability: float = 0.0
    lateral: float = 1.0
    heading: float = 0.1
    return_s: float = 3.0
    min_speed: float = 2.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.probability <= 1.0:
            raise ValueError(f"perturbation probability must be in [0, 1], got {self.probability}")
        if self.lateral < 0 or self.heading < 0 or self.return_s <= 0 or self.min_speed < 0:
            raise ValueError(f"perturbation sizes must be >= 0 and return_s > 0, got {asdict(self)}")


def _to_new_frame(xy: Tensor, heading: Tensor, pose: Tensor) -> tuple[Tensor, Tensor]:
    """Points (..., 2) and headings (...) of the old ego frame in the frame of `pose` (B, 3), B leading."""
    shape = (pose.shape[0],) + (1,) * (xy.dim() - 2)
    origin, angle = pose[:, :2].reshape((*shape, 2)), pose[:, 2].reshape(shape)
    return rotate(xy - origin, -angle), wrap_angle(heading - angle)


def _compose(pose: Tensor, xy: Tensor) -> Tensor:
    """P∘x: points (B, ..., 2) given in the frame of `pose` (B, 3), in the old frame."""
    shape = (pose.shape[0],) + (1,) * (xy.dim() - 2)
    return rotate(xy, pose[:, 2].reshape(shape)) + pose[:, :2].reshape((*shape, 2))


def _chord_direction(xy: Tensor) -> Tensor:
    """Direction of a path (B, T + 1, 2) (origin first) at its T later points: central differences, one-sided last."""
    ahead = torch.cat([xy[:, 2:], xy[:, -1:]], dim=1)
    d = ahead - xy[:, :-1]
    return torch.atan2(d[..., 1], d[..., 0])


def returning_future(future: Tensor, pose: Tensor, interval: float, return_s: float) -> Tensor:
    """The ego's target (B, T_f, 4) in the old frame: from the ego at `pose` back onto the logged `future`."""
    B, T = future.shape[:2]
    t = interval * torch.arange(1, T + 1, dtype=future.dtype, device=future.device)
    u = (t / return_s).clamp(max=1.0)
    s = (3 * u**2 - 2 * u**3)[None, :, None]  # (1, T, 1)
    logged = future[..., [FutureFeature.X, FutureFeature.Y]]
    carried = _compose(pose, logged)
    q = s * logged + (1 - s) * carried
    start = torch.zeros(B, 1, 2, dtype=future.dtype, device=future.device)
    turn = _chord_direction(torch.cat([pose[:, None, :2], q], 1)) - _chord_direction(torch.cat([start, logged], 1))
    heading = wrap_angle(future[..., FutureFeature.HEADING] + turn)
    return torch.cat([q, heading[..., None], future[..., [FutureFeature.SPEED]]], dim=-1)


def perturb_ego(batch: dict[str, Tensor], config: EgoPerturbation, interval: float, generator: torch.Generator):
    """A copy of `batch` with some samples' egos moved off their logged pose (module docstring).

    Args:
        batch: B samples (`gendrive.features.spec` keys, B leading).
        config: the perturbation.
        interval: Δ, the future sample spacing [s].
        generator: the source of the draws (on the CPU: the same perturbations on any device).

    Returns:
        (batch, perturbed): the new batch (the input is not modified) and (B,) bool, which samples moved.
    """
    agents = batch["agents"]
    B, device = agents.shape[0], agents.device
    draws = torch.rand(B, 3, generator=generator, dtype=torch.float64).to(device)
    ego = agents[:, 0, -1]
    speed = torch.hypot(ego[:, AgentFeature.VX], ego[:, AgentFeature.VY])
    eligible = (speed >= config.min_speed) & batch["future_valid"][:, 0].all(-1) & batch["agents_valid"][:, 0, -1]
    chosen = eligible & (draws[:, 0] < config.probability)
    if not bool(chosen.any()):
        return batch, chosen
    pose = torch.zeros(B, 3, dtype=agents.dtype, device=device)
    pose[:, 1] = (2 * draws[:, 1] - 1).to(agents.dtype) * config.lateral
    pose[:, 2] = (2 * draws[:, 2] - 1).to(agents.dtype) * config.heading
    pose = pose * chosen[:, None]
    out = dict(batch)

    # other agents' histories: positions, headings, velocities (padding kept as it was)
    others = agents[:, 1:]
    xy, heading = _to_new_frame(others[..., [AgentFeature.X, AgentFeature.Y]], others[..., AgentFeature.HEADING], pose)
    velocity = rotate(others[..., [AgentFeature.VX, AgentFeature.VY]], -pose[:, 2].reshape(B, 1, 1))
    moved = others.clone()
    moved[..., [AgentFeature.X, AgentFeature.Y]] = xy
    moved[..., AgentFeature.HEADING] = heading
    moved[..., [AgentFeature.VX, AgentFeature.VY]] = velocity
    keep = ~batch["agents_valid"][:, 1:, :, None]
    out["agents"] = torch.cat([agents[:, :1], torch.where(keep, others, moved)], dim=1)

    # map and route polylines
    for key, valid in (("map_points", "map_valid"), ("route_points", "route_valid")):
        points = batch[key]
        xy, heading = _to_new_frame(points[..., [MapFeature.X, MapFeature.Y]], points[..., MapFeature.HEADING], pose)
        moved = torch.cat([xy, heading[..., None], points[..., MapFeature.HEADING + 1 :]], dim=-1)
        out[key] = torch.where(batch[valid][..., None], moved, points)

    # futures: the ego's returns to the log, the others' are only re-expressed
    future = batch["future"].clone()
    future[:, 0] = returning_future(future[:, 0], pose, interval, config.return_s)
    xy = future[..., [FutureFeature.X, FutureFeature.Y]]
    xy, heading = _to_new_frame(xy, future[..., FutureFeature.HEADING], pose)
    moved = torch.cat([xy, heading[..., None], future[..., FutureFeature.HEADING + 1 :]], dim=-1)
    out["future"] = torch.where(batch["future_valid"][..., None], moved, batch["future"])

    # the new frame's global pose
    frame = batch["frame"]
    offset = rotate(pose[:, :2].to(frame.dtype), frame[:, 2])
    moved = torch.cat([frame[:, :2] + offset, wrap_angle(frame[:, 2:] + pose[:, 2:].to(frame.dtype))], dim=1)
    out["frame"] = torch.where(chosen[:, None], moved, frame)
    return out, chosen

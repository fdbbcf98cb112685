"""The ego frame of a sample and the map back from sample coordinates to the scenario's global frame.

A sample's `frame` is (x, y, heading) of the ego's box centre at the sample time, in the global frame [m, m, rad].
Sample coordinates are `gendrive.geometry.to_local` of global ones; these functions invert that, batched: a
`frame` of shape (..., 3) applies to every point of an array whose leading axes match its own, so a batch of
samples maps back in one call (`to_global(batch["future"][..., :2], batch["frame"])`).
"""

from __future__ import annotations

import numpy as np

from gendrive.data.scenario import Scenario
from gendrive.geometry.angles import wrap_angle
from gendrive.geometry.frames import from_local


def ego_frame(scenario: Scenario, step: int | np.ndarray) -> np.ndarray:
    """(3,) float64 global x, y [m] and heading [rad] of the ego at `step`; (S, 3) for (S,) steps."""
    agents, ego = scenario.agents, scenario.ego_index
    return np.stack([agents.x[ego, step], agents.y[ego, step], agents.heading[ego, step]], axis=-1).astype(np.float64)


def _broadcast(frame: np.ndarray, ndim: int) -> np.ndarray:
    """Insert axes after the frame's leading axes so it broadcasts against an array of `ndim` leading axes."""
    frame = np.asarray(frame, dtype=np.float64)
    extra = ndim - (frame.ndim - 1)
    if extra < 0:
        raise ValueError(f"frame has {frame.ndim - 1} leading axes, more than the array's {ndim}")
    return frame.reshape(frame.shape[:-1] + (1,) * extra + (3,))


def to_global(xy: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Map sample points back to the global frame.

    Args:
        xy: (..., 2) points in the ego frame [m], e.g. `future[..., :2]` of shape (B, N_a, T_f, 2).
        frame: (3,) or (B, 3) sample frames, leading axes matching the first axes of `xy`.

    Returns:
        (..., 2) float64 global points [m].
    """
    f = _broadcast(frame, np.ndim(xy) - 1)
    return from_local(xy, f[..., :2], f[..., 2])


def heading_to_global(heading: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Map sample headings (...,) [rad] back to global headings, wrapped to [-pi, pi)."""
    f = _broadcast(frame, np.ndim(heading))
    return wrap_angle(np.asarray(heading, dtype=np.float64) + f[..., 2])

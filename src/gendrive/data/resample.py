"""Resampling agent tracks onto a uniform time grid (gendrive's 10 Hz).

`uniform_grid` gives the grid from a log's first stamp. A log at the grid's rate whose clock jitters (every stamp
within `SNAP_TOLERANCE` of its own grid step) is snapped: its stamps are taken as their grid steps, so resampling
copies every logged sample, the last one included, instead of interpolating between them and ending a step short
when the last stamp comes a little early. Any other log keeps its stamps and the grid ends at the last one.

Positions and velocities are interpolated linearly in time, headings on the unwrapped angle; a step of the new
grid is valid only when both neighbouring source samples are valid and no more than `max_gap` seconds apart, so
interpolation never bridges a track's absence. Velocities that the source lacks can be derived by central finite
differences (`finite_difference_velocity`).
"""

from __future__ import annotations

import numpy as np

from gendrive.geometry.angles import unwrap_angle, wrap_angle

#: [s] how far a stamp may be from its grid step for a log to be snapped: a few milliseconds of clock jitter
#: (Argoverse 2 sweeps are within 1.05 ms of a 10 Hz grid from the first sweep in both logs here), a tenth of
#: gendrive's 0.1 s step
SNAP_TOLERANCE = 0.01


def uniform_grid(
    times: np.ndarray, dt: float, tolerance: float = SNAP_TOLERANCE
) -> tuple[np.ndarray, np.ndarray, bool]:
    """The grid `times[0] + k dt` to resample a log onto, and the stamps to resample from.

    Args:
        times: (T,) source sample times [s], increasing, T >= 1.
        dt: grid step [s].
        tolerance: the largest distance [s] of a stamp from its grid step for the log to be snapped.

    Returns:
        (stamps (T,), grid (T',), snapped). Snapped (every stamp within `tolerance` of a grid step of its own): the
        stamps are their grid steps and the grid runs to the last one, so `resample_tracks(stamps, ..., grid)`
        copies every sample (a missing step in between is interpolated like any other). Otherwise: `times` as
        given and a grid that ends at or before the last stamp.
    """
    times = np.asarray(times, dtype=np.float64)
    steps = np.round((times - times[0]) / dt)
    on_grid = times[0] + dt * steps
    if np.all(np.abs(times - on_grid) <= tolerance) and np.all(np.diff(steps) >= 1):
        return on_grid, times[0] + dt * np.arange(int(steps[-1]) + 1), True
    return times, np.arange(times[0], times[-1] + 1e-6, dt), False


def resample_tracks(
    times: np.ndarray,
    values: dict[str, np.ndarray],
    valid: np.ndarray,
    new_times: np.ndarray,
    max_gap: float = 0.55,
    angle_keys: tuple[str, ...] = ("heading",),
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Interpolate (A, T) arrays sampled at `times` onto `new_times`.

    Args:
        times: (T,) source sample times [s], increasing.
        values: name -> (A, T) arrays; names in `angle_keys` are interpolated as angles.
        valid: (A, T) bool.
        new_times: (T',) target times [s].
        max_gap: the largest gap [s] between two valid samples that may be interpolated across.
        angle_keys: which entries of `values` are angles [rad].

    Returns:
        (resampled values (A, T'), valid (A, T')).
    """
    times = np.asarray(times, dtype=np.float64)
    new_times = np.asarray(new_times, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    # right neighbour index of every new time, and the fractional position between it and the left neighbour
    right = np.clip(np.searchsorted(times, new_times, side="left"), 0, len(times) - 1)
    exact = np.isclose(times[right], new_times, rtol=0.0, atol=1e-6)  # no relative slack: times grow
    left = np.where(exact, right, np.clip(right - 1, 0, len(times) - 1))
    span = times[right] - times[left]
    frac = np.where(span > 0, (new_times - times[left]) / np.where(span > 0, span, 1.0), 0.0)
    inside = (new_times >= times[0] - 1e-6) & (new_times <= times[-1] + 1e-6)
    ok = valid[:, left] & valid[:, right] & inside[None] & (span <= max_gap + 1e-6)[None]
    out = {}
    for name, arr in values.items():
        arr = np.asarray(arr, dtype=np.float64)
        if name in angle_keys:
            # unwrap only across valid samples: invalid entries copy their previous valid value first
            filled = _forward_fill(arr, valid)
            arr = unwrap_angle(filled, axis=1)
        res = arr[:, left] * (1.0 - frac) + arr[:, right] * frac
        if name in angle_keys:
            res = wrap_angle(res)
        out[name] = np.where(ok, res, 0.0)
    return out, ok


def _forward_fill(arr: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Replace invalid entries with the last valid value along axis 1 (the first valid one before it starts)."""
    idx = np.where(valid, np.arange(arr.shape[1])[None], 0)
    np.maximum.accumulate(idx, axis=1, out=idx)
    filled = np.take_along_axis(arr, idx, axis=1)
    first = np.argmax(valid, axis=1)
    before = np.arange(arr.shape[1])[None] < first[:, None]
    return np.where(before, arr[np.arange(len(arr)), first][:, None], filled)


def finite_difference_velocity(
    x: np.ndarray, y: np.ndarray, valid: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Velocities from positions by central differences (one-sided at a track's ends and gaps).

    Args:
        x, y: (A, T) positions [m].
        valid: (A, T) bool.
        dt: step [s].

    Returns:
        vx, vy: (A, T) [m/s]; 0 where the agent is valid at a single isolated step or invalid.
    """
    valid = np.asarray(valid, dtype=bool)
    prev_ok = np.zeros_like(valid)
    prev_ok[:, 1:] = valid[:, 1:] & valid[:, :-1]
    next_ok = np.zeros_like(valid)
    next_ok[:, :-1] = valid[:, :-1] & valid[:, 1:]
    out = []
    for p in (np.asarray(x, np.float64), np.asarray(y, np.float64)):
        back = np.zeros_like(p)
        back[:, 1:] = p[:, 1:] - p[:, :-1]
        fwd = np.zeros_like(p)
        fwd[:, :-1] = p[:, 1:] - p[:, :-1]
        both = prev_ok & next_ok
        v = np.where(both, (back + fwd) / (2 * dt), np.where(prev_ok, back / dt, np.where(next_ok, fwd / dt, 0.0)))
        out.append(np.where(valid, v, 0.0))
    return out[0], out[1]

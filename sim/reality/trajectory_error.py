"""How far a simulated trajectory is from a tracked one (both (t_s, x_m, y_m) at 5 Hz, in the
robot's start frame, as ``sim.physics.evaluator`` and ``tracking.track`` write them).

Three numbers, each in metres:

* :func:`mean_position_error`: the mean distance between the two paths at the same instants,
  sample by sample (what ``sim.calibrate`` minimises: it sees timing as well as shape);
* :func:`final_position_error`: the distance between where the two runs end;
* :func:`dtw_distance`: the dynamic-time-warping distance between the two point sequences,
  divided by the length of the warping path, i.e. the mean distance between matched points
  when each path may run ahead of the other: a shape distance that forgives a robot for being
  slower (Berndt and Clifford, *Using dynamic time warping to find patterns in time series*,
  KDD workshop 1994).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def _xy(trajectory: Sequence[Sequence[float]]) -> np.ndarray:
    a = np.asarray(trajectory, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] < 3 or len(a) == 0:
        raise ValueError("trajectory: expected a non-empty sequence of (t, x, y) samples")
    return a[:, 1:3]


def mean_position_error(simulated: Sequence[Sequence[float]], real: Sequence[Sequence[float]]) -> float:
    """Mean distance at matching samples (the shorter trajectory sets how many); an unstable,
    truncated simulation is compared as if it stood still at its last sample."""
    a, b = _xy(simulated), _xy(real)
    if len(a) < len(b):
        a = np.vstack([a, np.repeat(a[-1:], len(b) - len(a), axis=0)])
    n = len(b)
    return float(np.mean(np.hypot(*(a[:n] - b).T)))


def aligned_position_error(
    simulated: Sequence[Sequence[float]], real: Sequence[Sequence[float]], shifts_s: Sequence[float]
) -> tuple[float, float]:
    """(error, shift): the smallest mean distance between the real samples at t and the
    simulated path at t + shift (linear interpolation; held at its ends) over ``shifts_s``.

    The tracker starts a run at the first motion it sees, a little after the robot's brain
    started (a slow first step is invisible for a few frames); the shift absorbs that offset so
    that it is not mistaken for physics.
    """
    sim = np.asarray(simulated, dtype=np.float64)
    ref = np.asarray(real, dtype=np.float64)
    if sim.ndim != 2 or ref.ndim != 2 or len(sim) == 0 or len(ref) == 0:
        raise ValueError("trajectory: expected a non-empty sequence of (t, x, y) samples")
    times = ref[:, 0][None, :] + np.asarray(shifts_s, dtype=np.float64)[:, None]
    x = np.interp(times, sim[:, 0], sim[:, 1])
    y = np.interp(times, sim[:, 0], sim[:, 2])
    errors = np.hypot(x - ref[None, :, 1], y - ref[None, :, 2]).mean(axis=1)
    k = int(np.argmin(errors))
    return float(errors[k]), float(shifts_s[k])


def windowed_position_error(
    simulated: Sequence[Sequence[float]],
    real: Sequence[Sequence[float]],
    shifts_s: Sequence[float],
    window_s: float,
    *,
    robust: bool = True,
) -> tuple[float, float]:
    """(error, shift): like :func:`aligned_position_error`, but on the path cut into windows of
    ``window_s`` seconds (consecutive: one ends where the next starts), each compared after
    moving the simulated window's first point onto the real one's. A window's error is the mean
    distance between the two displacements from its first sample, over its other samples; the
    run's error is the median of its windows' errors (``robust=False``: their mean).

    The displacement keeps its direction in the run's start frame (a heading the simulated
    robot got wrong still counts), but a position error made in one window is not carried into
    the next, and the median ignores the few windows where something happened in one run and
    not in the other: a slip, or a foot catching, that moves one run a few centimetres off costs
    one window, not the rest of the run. On a legged robot, whose path diverges from any model's
    after such an event, this is what makes the error a smooth function of the physics
    (docs/physics.md, "Fitting it").
    """
    sim = np.asarray(simulated, dtype=np.float64)
    ref = np.asarray(real, dtype=np.float64)
    if sim.ndim != 2 or ref.ndim != 2 or len(sim) == 0 or len(ref) == 0:
        raise ValueError("trajectory: expected a non-empty sequence of (t, x, y) samples")
    if not window_s > 0:
        raise ValueError(f"window_s: expected a positive number of seconds, got {window_s!r}")
    if len(ref) < 2:
        return aligned_position_error(simulated, real, shifts_s)
    times = ref[:, 0][None, :] + np.asarray(shifts_s, dtype=np.float64)[:, None]
    x = np.interp(times, sim[:, 0], sim[:, 1]) - ref[None, :, 1]
    y = np.interp(times, sim[:, 0], sim[:, 2]) - ref[None, :, 2]
    # each sample after the first belongs to the window (start, start + window_s] it ends in and
    # is compared from the window's first sample (a window's end is the next one's start)
    elapsed = ref[:, 0] - ref[0, 0]
    window = np.maximum(np.ceil(elapsed / window_s - 1e-9) - 1, 0).astype(int)
    first = np.minimum(np.searchsorted(elapsed, window * window_s - 1e-9), np.arange(len(ref)))
    distance = np.hypot(x - x[:, first], y - y[:, first])[:, 1:]
    starts = np.flatnonzero(np.diff(window[1:], prepend=-1))
    counts = np.diff(np.append(starts, len(window) - 1))
    per_window = np.add.reduceat(distance, starts, axis=1) / counts
    errors = np.median(per_window, axis=1) if robust else per_window.mean(axis=1)
    k = int(np.argmin(errors))
    return float(errors[k]), float(shifts_s[k])


def final_position_error(simulated: Sequence[Sequence[float]], real: Sequence[Sequence[float]]) -> float:
    """Distance between the last samples."""
    a, b = _xy(simulated), _xy(real)
    return float(np.hypot(*(a[-1] - b[-1])))


def dtw_distance(simulated: Sequence[Sequence[float]], real: Sequence[Sequence[float]]) -> float:
    """Dynamic-time-warping distance (Euclidean point cost), per step of the warping path."""
    a, b = _xy(simulated), _xy(real)
    cost = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])
    n, m = cost.shape
    total = np.full((n + 1, m + 1), np.inf)
    steps = np.zeros((n + 1, m + 1))
    total[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            options = (total[i - 1, j - 1], total[i - 1, j], total[i, j - 1])
            k = int(np.argmin(options))
            prev = ((i - 1, j - 1), (i - 1, j), (i, j - 1))[k]
            total[i, j] = cost[i - 1, j - 1] + options[k]
            steps[i, j] = steps[prev] + 1
    return float(total[n, m] / steps[n, m])


def trajectory_errors(simulated: Sequence[Sequence[float]], real: Sequence[Sequence[float]]) -> dict[str, float]:
    """All three, keyed ``mean_m``, ``final_m``, ``dtw_m``."""
    return {
        "mean_m": mean_position_error(simulated, real),
        "final_m": final_position_error(simulated, real),
        "dtw_m": dtw_distance(simulated, real),
    }

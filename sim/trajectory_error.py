"""How far a simulated trajectory is from a tracked one (both (t_s, x_m, y_m) at 5 Hz, in the
robot's start frame, as ``sim.evaluator`` and ``tracking.track`` write them).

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

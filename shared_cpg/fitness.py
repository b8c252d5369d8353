"""The point-navigation fitness of SPEC 5, a pure function of a sampled trajectory.

    F = sum_{i=1..k} d(P_{i-1}, P_i) + [k < N] (d(P_k, P_{k+1}) - d(P_T, P_{k+1})) - omega L

k is the number of targets reached (in order; a target counts when a sample lies within r of
it), P_0 the start, P_T the last sample, L the length of the sampled path. The same function
scores simulated runs and tracked runs on the floor. Standard library only.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

#: Simulation targets P1, P2 (SPEC 5) and the physical protocol's scaled targets (SPEC 9).
SIM_TARGETS: tuple[tuple[float, float], ...] = ((1.0, -1.0), (0.0, -2.0))
PHYSICAL_TARGETS: tuple[tuple[float, float], ...] = ((0.4, 0.0), (0.0, -0.4))
REACH_RADIUS_M = 0.1
PATH_PENALTY = 0.1


@dataclass(frozen=True)
class NavigationScore:
    fitness: float
    targets_reached: int
    path_length: float


def _distance(p: Sequence[float], q: Sequence[float]) -> float:
    return math.hypot(p[0] - q[0], p[1] - q[1])


def path_length(points: Sequence[Sequence[float]]) -> float:
    return math.fsum(_distance(p, q) for p, q in zip(points, points[1:], strict=False))


def point_navigation_fitness(
    trajectory: Iterable[Sequence[float]],
    targets: Sequence[Sequence[float]] = SIM_TARGETS,
    *,
    start: Sequence[float] = (0.0, 0.0),
    r: float = REACH_RADIUS_M,
    omega: float = PATH_PENALTY,
) -> NavigationScore:
    """Score a trajectory of (x, y) samples (extra leading/trailing fields are ignored if each
    sample is ``(t, x, y)``: pass ``[(x, y) ...]`` or ``[(t, x, y) ...]`` consistently).

    Args:
        trajectory: samples in time order; each is (x, y) or (t, x, y).
        targets: P_1..P_N in the order they must be reached.
        start: P_0.
        r: reach radius in metres.
        omega: weight of the path-length penalty.
    """
    points = [(float(s[-2]), float(s[-1])) for s in trajectory]
    if not points:
        raise ValueError("trajectory: expected at least one sample")
    waypoints = [(float(start[0]), float(start[1]))] + [(float(t[0]), float(t[1])) for t in targets]
    k = 0
    for p in points:
        if k < len(targets) and _distance(p, waypoints[k + 1]) <= r:
            k += 1
    progress = math.fsum(_distance(waypoints[i - 1], waypoints[i]) for i in range(1, k + 1))
    if k < len(targets):
        progress += _distance(waypoints[k], waypoints[k + 1]) - _distance(points[-1], waypoints[k + 1])
    length = path_length(points)
    return NavigationScore(progress - omega * length, k, length)

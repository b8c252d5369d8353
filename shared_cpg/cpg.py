"""The CPG network of SPEC 3: one oscillator per active hinge, coupled to its tree neighbours.

For hinge i with neurons x_i, y_i (paper eq. 1-3)::

    x_i' = w_i y_i + sum_{j in N_i} w_ji x_j,    y_i' = -w_i x_i,    w_ij = -w_ji,
    out_i = tanh(x_i)

N_i holds the hinges at tree distance <= 2 from hinge i. In this toolkit a connection
``(a, b, w)`` with ``a`` before ``b`` in the hinge order adds ``w x_b`` to x_a' and ``-w x_a`` to
x_b'. The state X = [x_1..x_n, y_1..y_n] therefore follows X' = W X with W skew-symmetric, so it
is integrated exactly: X(t + dt) = Phi X(t), Phi = expm(W dt), computed once per robot. The
norm of X is conserved; the outputs stay bounded by tanh.

Standard library only: this is the code that runs on the Pi and in the simulator alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .body import Body
from .linalg import Matrix, expm, matvec

#: Joint range of the servo (SPEC 1): a signal of +-1 maps to +-1.047 rad.
JOINT_RANGE_RAD = 1.047
#: Initial x_i = y_i (SPEC 3; the published code used pi/4, the paper's text sqrt(2)/2).
INITIAL_STATE = math.sqrt(2.0) / 2.0
NEIGHBOUR_DISTANCE = 2


@dataclass(frozen=True)
class Connection:
    """Coupling between hinges ``a`` and ``b`` (indices in the hinge order, a < b)."""

    a: int
    b: int
    weight: float


@dataclass(frozen=True)
class BrainParameters:
    """Resolved CPG weights of one robot: one per hinge, one per neighbouring pair."""

    hinge_weights: tuple[float, ...]
    connections: tuple[Connection, ...]


def neighbour_pairs(body: Body) -> tuple[tuple[int, int], ...]:
    """Pairs (a, b), a < b in the hinge order, of hinges at tree distance <= 2."""
    hinges = body.hinges
    return tuple(
        (a, b)
        for a in range(len(hinges))
        for b in range(a + 1, len(hinges))
        if body.tree_distance(hinges[a].id, hinges[b].id) <= NEIGHBOUR_DISTANCE
    )


def cpg_matrix(params: BrainParameters) -> Matrix:
    """The skew-symmetric W over the state [x_1..x_n, y_1..y_n]."""
    n = len(params.hinge_weights)
    w = [[0.0] * (2 * n) for _ in range(2 * n)]
    for i, weight in enumerate(params.hinge_weights):
        w[i][n + i] = weight
        w[n + i][i] = -weight
    for c in params.connections:
        w[c.a][c.b] += c.weight
        w[c.b][c.a] -= c.weight
    return w


class CpgNetwork:
    """A running CPG network: ``step()`` advances one control period exactly.

    Args:
        params: the robot's brain parameters.
        dt_s: the control period (1 / control_hz).
    """

    def __init__(self, params: BrainParameters, *, dt_s: float):
        self.params = params
        self.dt_s = dt_s
        self.n = len(params.hinge_weights)
        w = cpg_matrix(params)
        self.phi: Matrix = expm([[x * dt_s for x in row] for row in w])
        self.state: list[float] = [INITIAL_STATE] * (2 * self.n)

    def reset(self) -> None:
        self.state = [INITIAL_STATE] * (2 * self.n)

    def step(self) -> None:
        self.state = matvec(self.phi, self.state)

    def outputs(self) -> list[float]:
        """out_i = tanh(x_i), in the hinge order."""
        return [math.tanh(x) for x in self.state[: self.n]]


def joint_targets(signals: list[float]) -> list[float]:
    """Joint target angles (rad) from steered signals in [-1, 1]."""
    return [s * JOINT_RANGE_RAD for s in signals]

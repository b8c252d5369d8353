"""The CPG network of SPEC 3: pure-Python expm against SciPy, skew-symmetry, exact propagation
(norm conserved), neighbourhoods by brute force, the initial state, and closed-form oscillators."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings

from shared_cpg import (
    JOINT_RANGE_RAD,
    Body,
    BrainParameters,
    Connection,
    Controller,
    CpgNetwork,
    ModuleSpec,
    Robot,
    build_body,
    cpg_matrix,
    neighbour_pairs,
)
from shared_cpg.linalg import expm, identity, matmul, matvec, norm_1
from tests.strategies import bodies, robots


def _relative_error(got, expected) -> float:
    got, expected = np.asarray(got, dtype=float), np.asarray(expected, dtype=float)
    return float(np.linalg.norm(got - expected) / np.linalg.norm(expected))


@pytest.mark.parametrize("n", [1, 2, 3, 6, 12, 18])
@pytest.mark.parametrize("norm", [1e-3, 0.3, 1.0, 4.0, 25.0, 60.0])
@pytest.mark.parametrize("kind", ["general", "skew"])
def test_expm_matches_scipy(n, norm, kind):
    rng = np.random.default_rng([n, int(norm * 1000), kind == "skew"])
    for _ in range(3):
        a = rng.normal(size=(n, n))
        if kind == "skew":
            a = a - a.T
        if not a.any():
            continue
        a *= norm / np.linalg.norm(a, 1)
        # exp's condition number grows with ||A||; scipy and we both round, so allow eps * ||A||.
        tolerance = 1e-13 * max(1.0, norm)
        assert _relative_error(expm(a.tolist()), scipy.linalg.expm(a)) <= tolerance


def test_expm_of_special_matrices():
    assert expm([]) == []
    assert expm([[0.0, 0.0], [0.0, 0.0]]) == identity(2)
    assert expm([[1.0]])[0][0] == pytest.approx(math.e, rel=1e-15)
    # A rotation generator: exp([[0, t], [-t, 0]]) = [[cos t, sin t], [-sin t, cos t]]
    t = 7.3
    rotation = expm([[0.0, t], [-t, 0.0]])
    assert rotation[0][0] == pytest.approx(math.cos(t), abs=1e-14)
    assert rotation[0][1] == pytest.approx(math.sin(t), abs=1e-14)
    # Nilpotent: exp(N) = I + N
    assert expm([[0.0, 5.0], [0.0, 0.0]]) == [[1.0, 5.0], [0.0, 1.0]]


@pytest.mark.parametrize("x", [-1.5, -1.0, 0.2, 0.9, 1.5, 3.0])
def test_expm_is_accurate_to_a_few_ulp_at_every_norm(x):
    # The Taylor series runs on the matrix scaled to norm <= 1/2 (module docstring): without the
    # scaling a norm of 1.5 loses about 2e-14 to truncation, a hundred times the rounding.
    eps = 2.0**-52
    assert abs(expm([[x]])[0][0] - math.exp(x)) <= 4 * eps * math.exp(x)
    rotation = expm([[0.0, x], [-x, 0.0]])
    assert abs(rotation[0][0] - math.cos(x)) <= 4 * eps and abs(rotation[0][1] - math.sin(x)) <= 4 * eps


def test_linalg_helpers():
    a = [[1.0, 2.0], [3.0, 4.0]]
    assert matmul(a, identity(2)) == a
    assert matmul(a, a) == [[7.0, 10.0], [15.0, 22.0]]
    assert matvec(a, [1.0, -1.0]) == [-1.0, -1.0]
    assert norm_1(a) == 6.0 and norm_1([[-1.0, 0.5], [-2.5, 0.0]]) == 3.5 and norm_1([]) == 0.0
    # A state of the wrong length is an error, not a silently shortened product.
    with pytest.raises(ValueError):
        matvec(a, [1.0])
    with pytest.raises(ValueError):
        matmul(a, [[1.0], [2.0], [3.0]])
    with pytest.raises(ValueError):
        matmul(a, [[1.0, 2.0], [3.0]])  # a ragged matrix


@settings(max_examples=60, deadline=None)
@given(robots())
def test_cpg_matrix_is_skew_symmetric_and_follows_the_equations(robot: Robot):
    params = robot.brain
    n = len(params.hinge_weights)
    w = cpg_matrix(params)
    assert len(w) == 2 * n
    for i in range(2 * n):
        for j in range(2 * n):
            assert w[i][j] == -w[j][i]
    # Paper eq. 1-2: x_i' = w_i y_i + sum_j w_ji x_j; y_i' = -w_i x_i; here Connection(a, b, w)
    # adds w x_b to x_a' (so x_b' gets -w x_a).
    expected = np.zeros((2 * n, 2 * n))
    for i, weight in enumerate(params.hinge_weights):
        expected[i, n + i] = weight
        expected[n + i, i] = -weight
    for c in params.connections:
        expected[c.a, c.b] = c.weight
        expected[c.b, c.a] = -c.weight
    assert np.array_equal(np.array(w).reshape(expected.shape), expected)
    # y_i couples only with its own x_i.
    for i in range(n):
        assert [j for j in range(2 * n) if w[n + i][j] != 0.0] == ([i] if params.hinge_weights[i] != 0.0 else [])


@settings(max_examples=25, deadline=None)
@given(robots(min_hinges=1, scale=4.0))
def test_exact_propagation_conserves_the_state_norm(robot: Robot):
    network = CpgNetwork(robot.brain, dt_s=1.0 / robot.control_hz)
    start = math.sqrt(math.fsum(x * x for x in network.state))
    assert start == pytest.approx(math.sqrt(len(robot.body.hinges)), rel=1e-15)
    for _ in range(10_000):
        network.step()
    end = math.sqrt(math.fsum(x * x for x in network.state))
    assert abs(end - start) <= 1e-9 * start


@settings(max_examples=25, deadline=None)
@given(robots(min_hinges=1))
def test_propagator_is_the_exponential_of_w_dt(robot: Robot):
    dt_s = 1.0 / robot.control_hz
    network = CpgNetwork(robot.brain, dt_s=dt_s)
    expected = scipy.linalg.expm(np.array(cpg_matrix(robot.brain)) * dt_s)
    assert np.max(np.abs(np.array(network.phi) - expected)) <= 1e-13
    # Phi of a skew-symmetric W is orthogonal.
    phi = np.array(network.phi)
    assert np.max(np.abs(phi.T @ phi - np.eye(len(phi)))) <= 1e-13


def _tree_distances(body: Body) -> dict[tuple[int, int], int]:
    adjacent = {m.id: [] for m in body.modules}
    for m in body.modules:
        if m.parent is not None:
            adjacent[m.id].append(m.parent)
            adjacent[m.parent].append(m.id)
    result = {}
    for start in adjacent:
        seen = {start: 0}
        queue = deque([start])
        while queue:
            here = queue.popleft()
            for there in adjacent[here]:
                if there not in seen:
                    seen[there] = seen[here] + 1
                    queue.append(there)
        result.update({(start, end): d for end, d in seen.items()})
    return result


@settings(max_examples=80, deadline=None)
@given(bodies())
def test_neighbours_are_the_hinge_pairs_within_tree_distance_two(body: Body):
    distance = _tree_distances(body)
    hinges = body.hinges
    expected = [
        (a, b)
        for a in range(len(hinges))
        for b in range(len(hinges))
        if a < b and distance[(hinges[a].id, hinges[b].id)] <= 2
    ]
    assert list(neighbour_pairs(body)) == expected


def test_neighbours_of_a_spider():
    # Hips (order 0-3) touch the core: all pairwise at distance 2. Each knee (4-7) neighbours
    # only its own hip (distance 1); other hips are 3 edges away, other knees 4.
    specs = [ModuleSpec(0, "core")]
    specs += [ModuleSpec(1 + k, "hinge", 0, face) for k, face in enumerate(("front", "back", "left", "right"))]
    specs += [ModuleSpec(5 + k, "hinge", 1 + k, "front") for k in range(4)]
    pairs = neighbour_pairs(build_body(specs))
    assert pairs == ((0, 1), (0, 2), (0, 3), (0, 4), (1, 2), (1, 3), (1, 5), (2, 3), (2, 6), (3, 7))


def test_a_brick_between_hinges_still_counts_towards_the_distance():
    specs = [
        ModuleSpec(0, "core"),
        ModuleSpec(1, "hinge", 0, "front"),
        ModuleSpec(2, "brick", 1, "front"),
        ModuleSpec(3, "hinge", 2, "front"),  # distance 2 from hinge 1
        ModuleSpec(4, "brick", 3, "front"),
        ModuleSpec(5, "brick", 4, "front"),
        ModuleSpec(6, "hinge", 5, "front"),  # distance 3 from hinge 3
    ]
    assert neighbour_pairs(build_body(specs)) == ((0, 1),)


def test_initial_state_is_sqrt2_over_2_and_reset_restores_it():
    params = BrainParameters((1.0, -2.0), (Connection(0, 1, 0.5),))
    network = CpgNetwork(params, dt_s=0.05)
    assert network.state == [math.sqrt(2) / 2] * 4
    assert network.outputs() == [math.tanh(math.sqrt(2) / 2)] * 2
    network.step()
    assert network.state != [math.sqrt(2) / 2] * 4
    network.reset()
    assert network.state == [math.sqrt(2) / 2] * 4


@pytest.mark.parametrize("w", [2.5, -1.3, 0.0])
def test_a_lone_oscillator_has_the_closed_form_solution(w):
    # x' = w y, y' = -w x, x(0) = y(0) = s: x(t) = s (cos wt + sin wt), y(t) = s (cos wt - sin wt)
    body = build_body([ModuleSpec(0, "core"), ModuleSpec(1, "hinge", 0, "front")])
    robot = Robot("one", body, BrainParameters((w,), ()), control_hz=20.0)
    controller = Controller(robot)
    s = math.sqrt(2) / 2
    for k in range(400):
        t = k / 20.0
        x = s * (math.cos(w * t) + math.sin(w * t))
        assert controller.tick(None) == [pytest.approx(math.tanh(x) * JOINT_RANGE_RAD, abs=1e-12)]
    y = s * (math.cos(w * 20.0) - math.sin(w * 20.0))
    assert controller.cpg.state[1] == pytest.approx(y, abs=1e-12)


def test_two_coupled_oscillators_follow_the_differential_equations():
    # Integrate the paper's equations with a fine RK4 independently and compare at t = 2 s.
    w1, w2, c = 1.7, -0.6, 0.9  # Connection(0, 1, c): x_0' += c x_1, x_1' -= c x_0
    body = build_body([ModuleSpec(0, "core"), ModuleSpec(1, "hinge", 0, "front"), ModuleSpec(2, "hinge", 0, "back")])
    robot = Robot("two", body, BrainParameters((w1, w2), (Connection(0, 1, c),)), control_hz=10.0)
    network = CpgNetwork(robot.brain, dt_s=0.1)
    for _ in range(20):
        network.step()

    def derivative(s):
        x0, x1, y0, y1 = s
        return np.array([w1 * y0 + c * x1, w2 * y1 - c * x0, -w1 * x0, -w2 * x1])

    state = np.full(4, math.sqrt(2) / 2)
    h = 1e-3
    for _ in range(2000):
        k1 = derivative(state)
        k2 = derivative(state + h / 2 * k1)
        k3 = derivative(state + h / 2 * k2)
        k4 = derivative(state + h * k3)
        state = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert np.max(np.abs(np.array(network.state) - state)) < 1e-10


def test_joint_targets_are_tanh_scaled_to_the_joint_range():
    # A lone oscillator's x swings between -1 and 1 (|X| = 1), so its targets reach
    # +-tanh(1) * 1.047 rad; out = tanh(x) keeps any state inside the joint range.
    body = build_body([ModuleSpec(0, "core"), ModuleSpec(1, "hinge", 0, "front")])
    controller = Controller(Robot("fast", body, BrainParameters((40.0,), ()), control_hz=7.0))
    targets = [controller.tick(None)[0] for _ in range(200)]
    peak = math.tanh(1.0) * JOINT_RANGE_RAD
    assert max(abs(t) for t in targets) <= peak + 1e-15
    assert max(targets) > 0.99 * peak and min(targets) < -0.99 * peak


def test_a_network_keeps_its_parameters_and_control_period():
    params = BrainParameters((1.0, -0.5), (Connection(0, 1, 0.25),))
    network = CpgNetwork(params, dt_s=0.05)
    assert network.params is params and network.dt_s == 0.05 and network.n == 2

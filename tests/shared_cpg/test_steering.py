"""Steering of SPEC 4: sign of theta, g(theta), and which joints it slows."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared_cpg import (
    BrainParameters,
    Controller,
    ModuleSpec,
    Robot,
    build_body,
    heading_error,
    slowdown,
    steer,
    wrap_angle,
)
from shared_cpg.steering import joint_sides


@pytest.mark.parametrize(
    "target, theta",
    [
        ((1.0, -1.0), math.pi / 4),  # P1 of the simulation protocol: ahead and to the right
        ((1.0, 1.0), -math.pi / 4),
        ((0.0, -2.0), math.pi / 2),  # straight to the right
        ((0.0, 0.4), -math.pi / 2),
        ((3.0, 0.0), 0.0),
        ((-1.0, 0.0), math.pi),  # straight behind: +pi, never -pi
    ],
)
def test_target_on_the_right_gives_positive_theta(target, theta):
    assert heading_error(0.0, 0.0, 0.0, target) == pytest.approx(theta, abs=1e-15)


def test_theta_follows_the_robot_pose():
    # Robot at (1, -1) facing -y (heading -pi/2): P2 = (0, -2), bearing -3pi/4, is ahead-right.
    assert heading_error(1.0, -1.0, -math.pi / 2, (0.0, -2.0)) == pytest.approx(math.pi / 4)
    # Facing +y from the origin, a target at +x is on the right.
    assert heading_error(0.0, 0.0, math.pi / 2, (1.0, 0.0)) == pytest.approx(math.pi / 2)
    # Headings wrap: 2 pi + heading is the same heading.
    assert heading_error(0.0, 0.0, 2 * math.pi, (1.0, -1.0)) == pytest.approx(math.pi / 4)


@settings(max_examples=200, deadline=None)
@given(st.floats(-1e3, 1e3, allow_nan=False))
def test_wrap_angle_lands_in_minus_pi_to_pi(angle):
    wrapped = wrap_angle(angle)
    assert -math.pi < wrapped <= math.pi
    assert math.cos(wrapped) == pytest.approx(math.cos(angle), abs=1e-9)
    assert math.sin(wrapped) == pytest.approx(math.sin(angle), abs=1e-9)


def test_wrap_angle_edges():
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(0.0) == 0.0


@pytest.mark.parametrize(
    "theta, g",
    [
        (0.0, 1.0),
        (math.pi, 0.0),
        (-math.pi / 2, 0.5**7),
        (math.pi / 2, 0.5**7),
        (math.pi / 4, 0.75**7),
        (-3 * math.pi / 4, 0.25**7),
    ],
)
def test_g_values(theta, g):
    assert slowdown(theta) == pytest.approx(g, rel=1e-14, abs=1e-300)


def test_g_exponent_is_seven_by_default_and_adjustable():
    assert slowdown(math.pi / 2, exponent=1) == 0.5
    assert slowdown(math.pi / 2) == slowdown(math.pi / 2, exponent=7)


def test_joint_sides():
    assert joint_sides([2, -1, 0, 1, -3]) == (1, -1, 0, 1, -1)


OUTPUTS = [0.8, -0.6, 0.4]  # left (y > 0), right (y < 0), centre (y = 0)
SIDES = (1, -1, 0)


def test_target_on_the_left_slows_the_left_joints():
    g = slowdown(-math.pi / 3)
    assert steer(OUTPUTS, SIDES, -math.pi / 3) == [g * 0.8, -0.6, 0.4]


def test_target_on_the_right_slows_the_right_joints():
    g = slowdown(math.pi / 3)
    assert steer(OUTPUTS, SIDES, math.pi / 3) == [0.8, g * -0.6, 0.4]


def test_target_straight_ahead_or_unseen_leaves_the_outputs():
    assert steer(OUTPUTS, SIDES, 0.0) == OUTPUTS  # g(0) = 1 (the theta >= 0 branch)
    assert steer(OUTPUTS, SIDES, None) == OUTPUTS
    assert steer(OUTPUTS, SIDES, math.pi) == [0.8, 0.0, 0.4]  # behind: the right side stops


def test_controller_steers_by_the_hinges_body_y():
    # Hinges on the left (0,1,0), on the right (0,-1,0) and on the centre line (1,0,0).
    body = build_body(
        [
            ModuleSpec(0, "core"),
            ModuleSpec(1, "hinge", 0, "front"),
            ModuleSpec(2, "hinge", 0, "left"),
            ModuleSpec(3, "hinge", 0, "right"),
        ]
    )
    robot = Robot("tri", body, BrainParameters((1.0, 1.0, 1.0), ()), control_hz=20.0)
    assert [h.id for h in body.hinges] == [1, 2, 3]
    free = Controller(robot).tick(None)
    theta = -math.pi / 2  # target on the left: slow hinge 2
    left_turn = Controller(robot).tick(theta)
    assert left_turn == [free[0], slowdown(theta) * free[1], free[2]]
    right_turn = Controller(robot).tick(-theta)
    assert right_turn == [free[0], free[1], slowdown(theta) * free[2]]


def test_steer_passes_the_exponent_on_and_needs_one_side_per_output():
    assert steer(OUTPUTS, SIDES, math.pi / 2, exponent=1) == [0.8, 0.5 * -0.6, 0.4]
    assert steer(OUTPUTS, SIDES, -math.pi / 2, exponent=2) == [0.25 * 0.8, -0.6, 0.4]
    with pytest.raises(ValueError):
        steer(OUTPUTS, SIDES[:2], 0.5)
    with pytest.raises(ValueError):
        steer(OUTPUTS[:2], SIDES, 0.5)

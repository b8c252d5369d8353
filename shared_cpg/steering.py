"""Steering of SPEC 4: slow the joints on the side the robot should turn towards.

theta is the signed error angle between the robot's heading and the direction to the current
target, in (-pi, pi]; theta > 0 means the target is on the right. With g(theta) =
((pi - |theta|) / pi) ** n, joints on the left (body y > 0) are scaled by g when theta < 0 and
joints on the right (y < 0) when theta >= 0; joints on the centre line are never scaled.

Standard library only.
"""

from __future__ import annotations

import math

STEERING_EXPONENT = 7


def wrap_angle(angle: float) -> float:
    """The same angle in (-pi, pi]."""
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def heading_error(x: float, y: float, heading: float, target: tuple[float, float]) -> float:
    """theta for a robot at (x, y) whose forward axis points at ``heading`` (rad, from world +x).

    Positive when the target lies to the right of the heading.
    """
    bearing = math.atan2(target[1] - y, target[0] - x)
    return wrap_angle(heading - bearing)


def slowdown(theta: float, *, exponent: int = STEERING_EXPONENT) -> float:
    """g(theta) = ((pi - |theta|) / pi) ** n: 1 straight ahead, 0 straight behind."""
    return ((math.pi - abs(theta)) / math.pi) ** exponent


def joint_sides(hinge_y: list[int] | tuple[int, ...]) -> tuple[int, ...]:
    """+1 for a left joint (y > 0), -1 for a right joint (y < 0), 0 on the centre line."""
    return tuple((y > 0) - (y < 0) for y in hinge_y)


def steer(
    outputs: list[float], sides: tuple[int, ...], theta: float | None, *, exponent: int = STEERING_EXPONENT
) -> list[float]:
    """Apply steering to CPG outputs. ``theta=None`` (no target seen) leaves them unchanged."""
    if theta is None:
        return list(outputs)
    g = slowdown(theta, exponent=exponent)
    slowed_side = 1 if theta < 0 else -1
    return [g * out if side == slowed_side else out for out, side in zip(outputs, sides, strict=True)]

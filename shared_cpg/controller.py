"""The closed-loop brain of one robot: CPG outputs, then steering, then joint targets.

One :class:`Controller` is what both the MuJoCo evaluator and the Pi firmware call at every
control tick, so a robot behaves the same in both worlds. Standard library only.
"""

from __future__ import annotations

from .cpg import CpgNetwork, joint_targets
from .robot import Robot
from .steering import joint_sides, steer


class Controller:
    """``tick(theta)`` returns the joint targets (rad, hinge order) for this tick, then advances
    the CPG by one control period. ``theta=None`` means no steering (no target seen)."""

    def __init__(self, robot: Robot):
        self.robot = robot
        self.cpg = CpgNetwork(robot.brain, dt_s=1.0 / robot.control_hz)
        self.sides = joint_sides([h.position[1] for h in robot.body.hinges])

    def reset(self) -> None:
        self.cpg.reset()

    def tick(self, theta: float | None) -> list[float]:
        signals = steer(self.cpg.outputs(), self.sides, theta)
        self.cpg.step()
        return joint_targets(signals)

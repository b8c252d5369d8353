"""How the twin's robot moves: scripted paths, or the robot simulated in MuJoCo (the only part that needs sim)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from shared_cpg import Robot
    from sim.physics.terrain import Terrain

from shared_cpg.tracked_run import SAMPLE_HZ  # the scorer samples here: targets count at these instants

from .scene import PRINTED_GREY, SERVO_GREY, Pose

_BOX_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)


def place_on_floor(poses: Iterable[Pose], *, start: Pose) -> list[Pose]:
    """Poses given in the robot's start frame (origin, facing +x) moved to start at ``start``."""
    c, s = math.cos(start.heading_rad), math.sin(start.heading_rad)

    def move(x: float, y: float) -> tuple[float, float]:
        return start.x_m + c * x - s * y, start.y_m + s * x + c * y

    return [
        Pose(
            p.t_s,
            *move(p.x_m, p.y_m),
            start.heading_rad + p.heading_rad,
            tuple((grey, tuple((*move(x, y), z) for x, y, z in corners)) for grey, corners in p.modules),
        )
        for p in poses
    ]


def _module_boxes(model, data) -> tuple[tuple[float, tuple[tuple[float, float, float], ...]], ...]:
    """Corners of every box of the robot but the core (drawn as its label), lowest first."""
    boxes = []
    for g in range(model.ngeom):
        name = model.geom(g).name
        if model.geom_bodyid[g] == 0 or model.geom_type[g] != 6 or name.endswith("_core"):
            continue
        corners = data.geom_xpos[g] + (_BOX_SIGNS * model.geom_size[g]) @ data.geom_xmat[g].reshape(3, 3).T
        grey = SERVO_GREY if name.endswith("_servo") else PRINTED_GREY
        boxes.append((float(corners[:, 2].max()), grey, tuple(tuple(float(v) for v in c) for c in corners)))
    return tuple((grey, corners) for _, grey, corners in sorted(boxes))


def scripted_poses(duration_s: float, fps: float, *, speed_mps: float = 0.05, turn_rad_s: float = 0.35) -> list[Pose]:
    """A robot driving a smooth curve in its start frame (a test path independent of physics)."""
    poses = []
    x = y = heading = 0.0
    dt = 1.0 / fps
    for k in range(round(duration_s * fps)):
        t = k * dt
        poses.append(Pose(t, x, y, heading))
        omega = turn_rad_s * math.sin(0.6 * t) - 0.1
        heading += omega * dt
        x += speed_mps * math.cos(heading) * dt
        y += speed_mps * math.sin(heading) * dt
    return poses


def simulated_poses(
    robot: Robot,
    *,
    duration_s: float,
    fps: float,
    terrain: Terrain | None = None,
    targets: Sequence[Sequence[float]] | None = None,
    physics=None,
) -> list[Pose]:
    """Core poses of ``robot`` simulated in MuJoCo, in its start frame, one per video frame.

    The brain runs closed loop as on the real robot: at every control tick theta is the heading
    error to the current target (SPEC 4), targets are taken in order once reached (SPEC 5) and
    after the last one the robot keeps steering to it, as in ``sim.physics.evaluator``. ``physics`` (a
    :class:`sim.physics.model.PhysicsSettings`; None = defaults) is the world simulated, including its
    control latency (the servos get each tick's targets ``latency_ticks`` ticks later).
    """
    from shared_cpg import PHYSICAL_TARGETS, Controller, heading_error
    from shared_cpg.fitness import REACH_RADIUS_M
    from sim.physics.evaluator import Simulation
    from sim.physics.terrain import Terrain

    targets = list(PHYSICAL_TARGETS if targets is None else targets)
    sim = Simulation(robot, terrain=terrain or Terrain("flat"), physics=physics)
    sim.reset()
    controller = Controller(robot)
    delay = [[0.0] * sim.n_joints for _ in range(sim.physics.latency_ticks)]
    control_dt = 1.0 / robot.control_hz
    frame_dt = 1.0 / fps
    next_control = 0.0
    current = 0
    poses = []
    for k in range(round(duration_s * fps)):
        t_frame = k * frame_dt
        while next_control <= t_frame + 1e-9:
            if sim.time_s < next_control:
                sim.advance(next_control - sim.time_s)
            x, y, heading = sim.core_pose()
            on_sample = abs(next_control * SAMPLE_HZ - round(next_control * SAMPLE_HZ)) < 1e-6
            if (
                on_sample
                and current < len(targets)
                and math.hypot(x - targets[current][0], y - targets[current][1]) <= REACH_RADIUS_M
            ):
                current += 1  # like the evaluator and the scorer: reached at a 5 Hz sample
            theta = heading_error(x, y, heading, tuple(targets[min(current, len(targets) - 1)])) if targets else None
            delay.append(controller.tick(theta))
            sim.set_joint_targets(delay.pop(0))
            next_control += control_dt
        if sim.time_s < t_frame:
            sim.advance(t_frame - sim.time_s)
        x, y, heading = sim.core_pose()
        poses.append(Pose(t_frame, x, y, heading, _module_boxes(sim.model, sim.data)))
    return poses

"""Revolve2's side of ``python -m sim.studies.bench_revolve2``: run by Revolve2's own interpreter.

Reads one job as JSON on stdin (body, terrain, brain seeds, duration; for rugged ground the
height samples, size and maximum height of this toolkit's field) and prints one JSON line per
brain: CPU seconds (the process and its children), wall seconds. It imports nothing of this
toolkit: only Revolve2 1.2.4, NumPy and pyrr, as a user of Revolve2 writes them.
"""

from __future__ import annotations

import json
import resource
import sys
import time

import numpy as np
from pyrr import Vector3
from revolve2.modular_robot import ModularRobot
from revolve2.modular_robot.body import RightAngles
from revolve2.modular_robot.body.v2 import ActiveHingeV2, BodyV2, BrickV2
from revolve2.modular_robot.brain.cpg import BrainCpgNetworkNeighborRandom
from revolve2.modular_robot_simulation import ModularRobotScene, Terrain, simulate_scenes
from revolve2.simulation.scene import Pose
from revolve2.simulation.scene.geometry import GeometryHeightmap, GeometryPlane
from revolve2.simulation.scene.vector2 import Vector2
from revolve2.simulators.mujoco_simulator import LocalSimulator
from revolve2.standards.simulation_parameters import make_standard_batch_parameters


def plus() -> BodyV2:
    body = BodyV2()
    for face in (body.core_v2.front_face, body.core_v2.back_face, body.core_v2.left_face, body.core_v2.right_face):
        face.bottom = ActiveHingeV2(RightAngles.DEG_0)
        face.bottom.attachment = BrickV2(RightAngles.DEG_0)
    return body


def snake() -> BodyV2:
    body = BodyV2()
    parent, slot = body.core_v2.front_face, "bottom"
    for i in range(9):
        angle = RightAngles.DEG_90 if i in (2, 6) else RightAngles.DEG_0
        module = ActiveHingeV2(angle) if i % 2 == 0 else BrickV2(angle)
        setattr(parent, slot, module)
        parent, slot = module, ("attachment" if i % 2 == 0 else "front")
    return body


def terrain(job: dict) -> Terrain:
    ground = GeometryPlane(pose=Pose(), mass=0.0, size=Vector2([20.0, 20.0]))
    if job["terrain"] == "flat":
        return Terrain(static_geometry=[ground])
    # Revolve2 writes heights[x][y] to MuJoCo's sample (row y, column x), and passes size on as
    # MuJoCo's hfield size (half extents): our rows are y, so transpose, and halve the size.
    samples = np.asarray(job["heights"], dtype=float).T / job["max_height_m"]
    half = job["size_m"] / 2.0
    field = GeometryHeightmap(
        pose=Pose(),
        mass=0.0,
        size=Vector3([half, half, job["max_height_m"]]),
        base_thickness=0.1,
        heights=samples,
    )
    # The field alone: Revolve2 1.2.4 names a plane's material like the first heightmap's
    # (``heightmap_0_material``), so a plane beside a heightmap fails to compile. The robots stay
    # well inside the field's 8 x 8 m in 60 s.
    return Terrain(static_geometry=[field])


def cpu_s() -> float:
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def main() -> None:
    job = json.load(sys.stdin)
    simulator = LocalSimulator(headless=True, num_simulators=1)
    parameters = make_standard_batch_parameters()
    parameters.simulation_time = job["duration_s"]
    for seed in job["seeds"]:
        cpu, wall = cpu_s(), time.perf_counter()
        body = plus() if job["body"] == "plus" else snake()
        brain = BrainCpgNetworkNeighborRandom(body=body, rng=np.random.default_rng(seed))
        scene = ModularRobotScene(terrain=terrain(job))
        scene.add_robot(ModularRobot(body, brain))
        simulate_scenes(simulator=simulator, batch_parameters=parameters, scenes=scene)
        print(json.dumps({"seed": seed, "cpu_s": cpu_s() - cpu, "wall_s": time.perf_counter() - wall}), flush=True)


if __name__ == "__main__":
    main()

"""Closed-loop evaluation: joint targets, sampling, scoring, determinism, instability."""

from __future__ import annotations

import dataclasses
import json
import math
import pickle
from pathlib import Path

import mujoco
import numpy as np
import pytest

from shared_cpg import (
    PHYSICAL_TARGETS,
    SIM_TARGETS,
    Controller,
    ModuleSpec,
    Robot,
    build_body,
    heading_error,
    load_robot,
    point_navigation_fitness,
)
from sim.physics.evaluator import (
    FAILED_FITNESS,
    PHYSICAL_PROTOCOL,
    SIM_PROTOCOL,
    BodyEvaluator,
    EvaluationResult,
    Protocol,
    Simulation,
    evaluate,
    protocol_by_name,
)
from sim.physics.model import PhysicsSettings
from sim.physics.terrain import Terrain

VECTORS = Path(__file__).resolve().parents[1] / "vectors"
NAMES = ("snake", "plus", "spider", "stacked")
FLAT, RUGGED = Terrain("flat"), Terrain("rugged")


def vector(name: str) -> tuple[Robot, dict]:
    return load_robot(VECTORS / f"{name}.robot.json"), json.loads((VECTORS / f"{name}.targets.json").read_text())


def recorded_run(robot: Robot, protocol: Protocol, terrain: Terrain = FLAT):
    ticks: list[tuple[float | None, list[float]]] = []
    result = BodyEvaluator(robot.body, terrain=terrain, protocol=protocol).evaluate(
        robot.brain, control_hz=robot.control_hz, on_tick=lambda k, theta, ctrl: ticks.append((theta, ctrl.tolist()))
    )
    return result, ticks


@pytest.mark.parametrize("name", NAMES)
def test_unsteered_joint_targets_equal_the_test_vectors(name):
    robot, expected = vector(name)
    duration_s = expected["ticks"] / expected["control_hz"]
    _, ticks = recorded_run(robot, Protocol(duration_s, targets=()))
    assert [h.id for h in robot.body.hinges] == expected["hinge_ids"]
    assert len(ticks) == expected["ticks"] == 200
    assert all(theta is None for theta, _ in ticks)
    np.testing.assert_allclose([ctrl for _, ctrl in ticks], expected["unsteered"], rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["spider", "plus"])
def test_steered_joint_targets_are_the_shared_controllers_for_the_sims_theta(name):
    """In closed loop theta comes from the simulated pose; for that theta the joint targets are
    exactly what shared_cpg.Controller (the Pi's brain) returns."""
    robot, _ = vector(name)
    _, ticks = recorded_run(robot, Protocol(10.0, SIM_TARGETS))
    controller = Controller(robot)
    thetas = [theta for theta, _ in ticks]
    assert all(theta is not None and -math.pi < theta <= math.pi for theta in thetas)
    assert np.ptp(thetas) > 0.01  # the robot moves, theta changes
    for theta, ctrl in ticks:
        np.testing.assert_allclose(ctrl, controller.tick(theta), rtol=0, atol=1e-12)


def test_theta_follows_the_core_pose_from_mujocos_frame():
    """theta at every tick equals heading_error from the core's world frame (data.xmat)."""
    robot, _ = vector("spider")
    evaluator = BodyEvaluator(robot.body, terrain=FLAT, protocol=Protocol(4.0, SIM_TARGETS))
    core = evaluator.model.body("core").id
    checked = []

    def check(k, theta, ctrl):
        mujoco.mj_kinematics(evaluator.model, evaluator.data)
        xmat = evaluator.data.xmat[core].reshape(3, 3)
        x, y = evaluator.data.xpos[core][:2]
        heading = math.atan2(xmat[1, 0], xmat[0, 0])  # world yaw of the core's x axis
        checked.append(abs(theta - heading_error(x, y, heading, SIM_TARGETS[0])))

    evaluator.evaluate(robot.brain, on_tick=check)
    assert len(checked) == 80 and max(checked) < 1e-9


def test_robot_without_hinges_stays_put_and_scores_as_a_still_robot():
    core_only = Robot("still", build_body([ModuleSpec(0, "core")]), brain=_empty_brain())
    result = evaluate(core_only, terrain=FLAT, protocol=SIM_PROTOCOL)
    assert len(result.trajectory) == 301
    assert [s[0] for s in result.trajectory] == pytest.approx([k * 0.2 for k in range(301)], abs=1e-12)
    assert max(math.hypot(x, y) for _, x, y in result.trajectory) < 1e-6
    still = point_navigation_fitness([(0.0, 0.0)] * 301, SIM_TARGETS)
    assert result.fitness == pytest.approx(still.fitness, abs=1e-6)
    assert result.fitness == pytest.approx(0.0, abs=1e-6)
    assert (result.targets_reached, result.unstable) == (0, False)


def _empty_brain():
    from shared_cpg import BrainParameters

    return BrainParameters((), ())


def test_result_is_the_shared_scorer_of_its_trajectory():
    robot, _ = vector("spider")
    result = evaluate(robot, terrain=FLAT, protocol=Protocol(12.0, PHYSICAL_TARGETS))
    score = point_navigation_fitness(result.trajectory, PHYSICAL_TARGETS)
    assert (result.fitness, result.targets_reached, result.path_length) == (
        score.fitness,
        score.targets_reached,
        score.path_length,
    )
    assert len(result.trajectory) == 61 and result.trajectory[0][1:] == (0.0, 0.0)
    assert result.path_length > 0.05  # the spider walks


def test_same_robot_same_terrain_same_result_bit_for_bit():
    robot, _ = vector("plus")
    protocol = Protocol(6.0, SIM_TARGETS)
    a = evaluate(robot, terrain=Terrain("rugged", 2), protocol=protocol)
    evaluator = BodyEvaluator(robot.body, terrain=Terrain("rugged", 2), protocol=protocol)
    b = evaluator.evaluate(robot.brain)
    c = evaluator.evaluate(robot.brain)  # reusing the compiled model changes nothing
    assert a == b == c
    other = evaluate(robot, terrain=Terrain("rugged", 3), protocol=protocol)
    assert other.trajectory != a.trajectory


def test_batched_evaluation_equals_one_by_one_bit_for_bit():
    robot, _ = vector("spider")
    evaluator = BodyEvaluator(robot.body, terrain=RUGGED, protocol=Protocol(3.0, SIM_TARGETS))
    rng = np.random.default_rng(0)
    from shared_cpg import BrainParameters, Connection

    brains = [
        BrainParameters(
            tuple(w + rng.normal(0, 0.5) for w in robot.brain.hinge_weights),
            tuple(Connection(c.a, c.b, c.weight + rng.normal(0, 0.5)) for c in robot.brain.connections),
        )
        for _ in range(4)
    ]
    one_by_one = [evaluator.evaluate(b) for b in brains]
    assert evaluator.evaluate_many(brains, nthread=2) == one_by_one
    assert len({r.fitness for r in one_by_one}) == 4


def test_an_exploding_simulation_is_flagged_failed_and_the_next_evaluation_is_unaffected():
    robot, _ = vector("snake")
    protocol = Protocol(4.0, SIM_TARGETS)
    evaluator = BodyEvaluator(robot.body, terrain=FLAT, protocol=protocol)
    core = evaluator.model.body("core").id

    def kick(k, theta, ctrl):  # a blow that throws the robot metres high
        if k == 10:
            evaluator.data.xfrc_applied[core, 2] = 150.0
        if k == 11:
            evaluator.data.xfrc_applied[core, 2] = 0.0

    flown = evaluator.evaluate(robot.brain, on_tick=kick)
    assert flown.unstable and flown.reason == "core flew off"
    assert flown.fitness == FAILED_FITNESS

    def poison(k, theta, ctrl):  # NaN velocities: MuJoCo warns and resets the state
        if k == 10:
            evaluator.data.qvel[0] = np.nan

    poisoned = evaluator.evaluate(robot.brain, on_tick=poison)
    assert poisoned.unstable and "MuJoCo" in poisoned.reason
    assert poisoned.fitness == FAILED_FITNESS
    assert len(poisoned.trajectory) < 21  # samples up to the failure only

    fine = evaluator.evaluate(robot.brain)
    assert not fine.unstable
    assert fine == BodyEvaluator(robot.body, terrain=FLAT, protocol=protocol).evaluate(robot.brain)
    assert FAILED_FITNESS < -12  # below any stable run in the 10 x 10 m arena


def test_walking_off_the_arena_is_scored_but_a_runaway_state_fails():
    robot, _ = vector("snake")
    evaluator = BodyEvaluator(robot.body, terrain=FLAT, protocol=Protocol(2.0, SIM_TARGETS))

    def move_to(x_m):
        def hook(k, theta, ctrl):
            if k == 5:  # put the robot down past the arena's edge (or absurdly far away)
                evaluator.data.qpos[0] = x_m

        return hook

    off_arena = evaluator.evaluate(robot.brain, on_tick=move_to(6.0))
    assert not off_arena.unstable
    assert off_arena.trajectory[-1][1] > 5.0
    assert off_arena.fitness == pytest.approx(
        point_navigation_fitness(off_arena.trajectory, SIM_TARGETS).fitness, abs=1e-12
    )
    runaway = evaluator.evaluate(robot.brain, on_tick=move_to(60.0))
    assert runaway.unstable and "ran away" in runaway.reason
    assert runaway.fitness == FAILED_FITNESS


def test_results_are_plain_picklable_data():
    robot, _ = vector("stacked")
    result = evaluate(robot, protocol=Protocol(2.0, SIM_TARGETS))
    assert isinstance(result, EvaluationResult)
    assert pickle.loads(pickle.dumps(result)) == result
    document = result.to_dict()
    assert json.loads(json.dumps(document))["trajectory"][0] == [0.0, 0.0, 0.0]


def test_protocols():
    assert SIM_PROTOCOL == Protocol(60.0, ((1.0, -1.0), (0.0, -2.0)), 5.0)
    assert PHYSICAL_PROTOCOL == Protocol(24.0, ((0.4, 0.0), (0.0, -0.4)), 5.0)
    assert protocol_by_name("sim") is SIM_PROTOCOL and protocol_by_name("physical") is PHYSICAL_PROTOCOL
    assert Protocol(24, [[0.4, 0], [0, -0.4]]) == PHYSICAL_PROTOCOL  # lists become tuples
    with pytest.raises(ValueError, match="protocol"):
        protocol_by_name("lab")
    with pytest.raises(ValueError, match="duration_s"):
        Protocol(0.0)


def test_physical_protocol_runs_24_seconds():
    robot, _ = vector("snake")
    result = evaluate(robot, protocol=PHYSICAL_PROTOCOL)
    assert len(result.trajectory) == 121 and result.trajectory[-1][0] == pytest.approx(24.0)


def test_schedules_that_do_not_divide_are_refused():
    robot, _ = vector("snake")
    with pytest.raises(ValueError, match="physics steps per tick"):
        evaluate(robot, protocol=Protocol(1.0), physics=PhysicsSettings(timestep_s=0.003, flat_timestep_s=None))
    with pytest.raises(ValueError, match="control ticks"):
        evaluate(robot, protocol=Protocol(1.01))


def test_simulation_driven_by_the_shared_controller_reproduces_the_evaluation():
    """The firmware's simulated plant (Simulation + shared_cpg.Controller) and the evaluator
    are the same physics: the same robot goes the same way."""
    robot, _ = vector("spider")
    target = (3.0, -1.0)  # out of reach in 5 s: one target all along
    result = evaluate(robot, protocol=Protocol(5.0, (target,)))
    sim = Simulation(robot, terrain=FLAT, targets=(target,))
    controller = Controller(robot)
    samples = []
    for k in range(100):
        x, y, heading = sim.core_pose()
        if k % 4 == 0:
            samples.append((sim.time_s, x, y))
        sim.set_joint_targets(controller.tick(heading_error(x, y, heading, target)))
        sim.advance(0.05)
    x, y, _ = sim.core_pose()
    samples.append((sim.time_s, x, y))
    np.testing.assert_allclose(samples, result.trajectory, atol=1e-7)
    sim.reset()
    assert sim.time_s == 0.0 and sim.core_pose() == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_simulation_spec_hook_clipping_and_failure_report():
    robot, _ = vector("snake")
    sim = Simulation(
        robot, terrain=RUGGED, spec_hook=lambda spec: spec.body("core").add_camera(name="eye", pos=[0.05, 0, 0.03])
    )
    assert sim.model.camera("eye").id == 0
    sim.set_joint_targets([5.0, -5.0, 0.0, 0.0, 0.0])
    assert sim.data.ctrl[:2].tolist() == [1.047, -1.047]
    with pytest.raises(ValueError, match="expected 5 angles"):
        sim.set_joint_targets([0.0])
    sim.advance(0.2)
    assert sim.time_s == pytest.approx(0.2) and sim.unstable() == ""


@pytest.mark.parametrize("name", NAMES)
def test_numpy_cpg_transition_equals_shared_cpgs(name):
    from shared_cpg import CpgNetwork
    from sim.physics.evaluator import cpg_transition

    robot, _ = vector(name)
    network = CpgNetwork(robot.brain, dt_s=0.05)
    np.testing.assert_allclose(cpg_transition(robot.brain, dt_s=0.05), network.phi, rtol=0, atol=1e-15)


def test_the_evaluator_steps_with_the_timestep_of_its_terrain():
    robot = load_robot(VECTORS / "snake.robot.json")
    physics = PhysicsSettings(timestep_s=0.001, flat_timestep_s=0.0025)
    protocol = Protocol(1.0, ())
    flat = BodyEvaluator(robot.body, terrain=Terrain("flat"), protocol=protocol, physics=physics)
    rugged = BodyEvaluator(robot.body, terrain=Terrain("rugged"), protocol=protocol, physics=physics)
    assert (flat.physics.timestep_s, rugged.physics.timestep_s) == (0.0025, 0.001)
    fine = dataclasses.replace(physics, flat_timestep_s=None)
    assert flat.evaluate(robot.brain) == BodyEvaluator(
        robot.body, terrain=Terrain("flat"), protocol=protocol, physics=dataclasses.replace(fine, timestep_s=0.0025)
    ).evaluate(robot.brain)
    sim = Simulation(robot, terrain=Terrain("flat"), physics=physics)
    assert sim.model.opt.timestep == 0.0025

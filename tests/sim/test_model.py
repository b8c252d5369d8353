"""The compiled MuJoCo model: masses, servo limits, friction, spawn pose (SPEC 1)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from shared_cpg import ModuleSpec, build_body, load_robot
from sim.physics.evaluator import Simulation
from sim.physics.model import (
    LEGACY_PHYSICS,
    SERVO_EFFORT_NM,
    SERVO_SPEED_RAD_S,
    PhysicsSettings,
    body_mass_kg,
    build_model,
    build_spec,
)
from sim.physics.terrain import Terrain
from tests.strategies import bodies

VECTORS = Path(__file__).resolve().parents[1] / "vectors"
NAMES = ("snake", "plus", "spider", "stacked")
FLAT, RUGGED = Terrain("flat"), Terrain("rugged")


def vector_robot(name: str):
    return load_robot(VECTORS / f"{name}.robot.json")


def robot_geoms(model: mujoco.MjModel) -> list[int]:
    return [g for g in range(model.ngeom) if model.geom_bodyid[g] != 0]


def lowest_point(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """Lowest z of the robot's boxes, from MuJoCo's own geom poses."""
    lowest = np.inf
    for g in robot_geoms(model):
        half = model.geom_size[g]
        rotation = data.geom_xmat[g].reshape(3, 3)
        lowest = min(lowest, data.geom_xpos[g][2] - np.abs(rotation[2]) @ half)
    return float(lowest)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(bodies())
def test_total_mass_is_the_sum_of_module_masses(body):
    model = build_model(body, terrain=FLAT)
    core = model.body("core").id
    expected = 0.250 + 0.030 * sum(m.type == "brick" for m in body.modules) + 0.089 * len(body.hinges)
    assert model.body_subtreemass[core] == pytest.approx(expected, abs=1e-6)
    assert body_mass_kg(body) == pytest.approx(expected, abs=1e-12)
    assert model.body_mass[0] == 0.0  # the target cubes and the ground weigh nothing
    assert np.all(model.body_inertia[1:] > 0)


@pytest.mark.parametrize("name", NAMES)
def test_servo_parameters_in_the_compiled_model(name):
    robot = vector_robot(name)
    model = build_model(robot.body, terrain=FLAT)
    n = len(robot.body.hinges)
    assert model.nu == n
    for k, hinge in enumerate(robot.body.hinges):
        joint = model.joint(f"hinge_{hinge.id}")
        assert model.actuator_trnid[k][0] == joint.id  # actuator k drives hinge k
        assert model.jnt_limited[joint.id]
        np.testing.assert_allclose(model.jnt_range[joint.id], [-1.047, 1.047])
        assert model.dof_armature[model.jnt_dofadr[joint.id]] == pytest.approx(0.002)
        np.testing.assert_allclose(model.actuator_forcerange[k], [-0.948, 0.948])
        np.testing.assert_allclose(model.actuator_ctrlrange[k], [-1.047, 1.047])
        assert model.actuator_forcelimited[k] and model.actuator_ctrllimited[k]
        resistance, motor_constant, _, _, kp, ki, kd, voltage = model.actuator_gainprm[k][:8]
        assert (kp, ki, kd) == pytest.approx((5.0, 0.0, 0.05))
        assert voltage / motor_constant == pytest.approx(6.34)  # no-load speed, rad/s
        assert motor_constant * voltage / resistance == pytest.approx(0.948)  # stall torque, N m


def _held_core(spec: mujoco.MjSpec) -> None:
    """Weld the core to the world 0.5 m above the floor and switch gravity off: only the motors act."""
    spec.delete(spec.joint("root"))
    spec.body("core").pos = [0.0, 0.0, 0.5]
    spec.option.gravity = [0.0, 0.0, 0.0]


def _step_response(sim: Simulation, *, duration_s: float = 0.8) -> tuple[float, float]:
    """Hold every joint at -60 degrees, command +60, return the peak |torque| and |speed|."""
    n = sim.n_joints
    sim.set_joint_targets([-1.047] * n)
    sim.advance(1.0)
    np.testing.assert_allclose(sim.data.qpos[sim.model.jnt_qposadr], -1.047, atol=0.02)
    sim.set_joint_targets([1.047] * n)
    peak_force = peak_speed = 0.0
    for _ in range(round(duration_s / sim.model.opt.timestep)):
        mujoco.mj_step(sim.model, sim.data)
        peak_force = max(peak_force, np.abs(sim.data.actuator_force).max())
        peak_speed = max(peak_speed, np.abs(sim.data.actuator_velocity).max())
    np.testing.assert_allclose(sim.data.qpos[sim.model.jnt_qposadr], 1.047, atol=0.02)
    return peak_force, peak_speed


@pytest.mark.parametrize("rotation", [0, 90])
@pytest.mark.parametrize("load", ["none", "brick", "hinge"])
def test_one_servo_step_from_minus_to_plus_60_degrees_saturates_at_its_limits(rotation, load):
    """A 120 degree step drives the servo to both limits, and neither is exceeded."""
    specs = [ModuleSpec(0, "core"), ModuleSpec(1, "hinge", 0, "front", rotation)]
    if load != "none":
        specs.append(ModuleSpec(2, load, 1, "front", 0))
    sim = Simulation(build_body(specs), terrain=FLAT, spec_hook=_held_core)
    if load == "hinge":  # hold the second joint straight, step the first
        sim.set_joint_targets([-1.047, 0.0])
        sim.advance(1.0)
        sim.set_joint_targets([1.047, 0.0])
        peak_force = peak_speed = 0.0
        for _ in range(round(0.8 / sim.model.opt.timestep)):
            mujoco.mj_step(sim.model, sim.data)
            peak_force = max(peak_force, abs(sim.data.actuator_force[0]))
            peak_speed = max(peak_speed, abs(sim.data.actuator_velocity[0]))
    else:
        peak_force, peak_speed = _step_response(sim)
    assert 0.99 * SERVO_EFFORT_NM <= peak_force <= SERVO_EFFORT_NM + 1e-9
    assert 0.97 * SERVO_SPEED_RAD_S <= peak_speed <= SERVO_SPEED_RAD_S * (1 + 1e-3)


@pytest.mark.parametrize("name", ["snake", "spider"])
def test_all_servos_stepping_together_keep_their_torque_limit(name):
    """Many joints at once: the torque limit holds; joints push each other (reaction torques),
    so a joint can be carried a little past the no-load speed while its motor brakes."""
    sim = Simulation(vector_robot(name), terrain=FLAT, spec_hook=_held_core)
    peak_force, peak_speed = _step_response(sim)
    assert 0.99 * SERVO_EFFORT_NM <= peak_force <= SERVO_EFFORT_NM + 1e-9
    assert peak_speed <= 1.2 * SERVO_SPEED_RAD_S  # measured: 7.2 rad/s for the snake


def test_servo_force_limit_holds_on_the_floor_with_gravity():
    sim = Simulation(vector_robot("spider"), terrain=FLAT)
    sim.set_joint_targets([-1.047] * sim.n_joints)
    sim.advance(0.5)
    sim.set_joint_targets([1.047] * sim.n_joints)
    peak_force = 0.0
    for _ in range(round(0.5 / sim.model.opt.timestep)):
        mujoco.mj_step(sim.model, sim.data)
        peak_force = max(peak_force, np.abs(sim.data.actuator_force).max())
    assert peak_force <= SERVO_EFFORT_NM + 1e-9


def test_friction_is_set_on_every_geom():
    physics = PhysicsSettings(friction=(0.8, 0.01, 0.0002))
    for terrain in (FLAT, RUGGED):
        model = build_model(vector_robot("plus").body, terrain=terrain, physics=physics, targets=[(1.0, -1.0)])
        for g in range(model.ngeom):
            if model.geom_contype[g] or model.geom_conaffinity[g]:
                np.testing.assert_allclose(model.geom_friction[g], physics.friction)


def test_physics_settings_reach_the_model():
    physics = PhysicsSettings(timestep_s=0.001, integrator="rk4", flat_timestep_s=None)
    model = build_model(vector_robot("snake").body, terrain=FLAT, physics=physics)
    assert model.opt.timestep == 0.001
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    with pytest.raises(ValueError, match="integrator"):
        PhysicsSettings(integrator="leapfrog")


@pytest.mark.parametrize("name", NAMES)
def test_spawn_on_flat_ground_is_upright_facing_plus_x_and_touching_without_penetration(name):
    robot = vector_robot(name)
    model = build_model(robot.body, terrain=FLAT)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    core = model.body("core").id
    np.testing.assert_allclose(data.xquat[core], [1.0, 0.0, 0.0, 0.0])
    assert data.xpos[core][:2].tolist() == [0.0, 0.0]
    assert lowest_point(model, data) == pytest.approx(0.0, abs=1e-12)
    assert all(c.dist >= -1e-12 for c in data.contact[: data.ncon])
    # The module on the core's front face lies at +x: the robot faces world +x.
    for module in robot.body.modules[1:]:
        if module.parent == robot.body.core.id:
            child = model.body(f"m{module.id}" if module.type != "hinge" else f"m{module.id}_frame").id
            direction = {"front": (1, 0), "back": (-1, 0), "left": (0, 1), "right": (0, -1)}[module.face]
            np.testing.assert_allclose(data.xpos[child][:2], 0.0445 * np.asarray(direction), atol=1e-12)


@pytest.mark.parametrize("name", ["snake", "stacked"])
def test_spawn_on_rugged_ground_rests_on_the_bumps(name):
    spec = build_spec(vector_robot(name).body, terrain=RUGGED)
    probe = spec.copy()
    probe.geom("terrain").margin = 0.1  # report distances to the height field, not just contacts
    model = probe.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    terrain_id = model.geom("terrain").id
    gaps = [c.dist for c in data.contact[: data.ncon] if terrain_id in (c.geom1, c.geom2)]
    assert gaps and min(gaps) >= -1e-9  # no penetration
    assert min(gaps) <= 1e-5  # and no drop: it touches


def test_spawn_does_not_drop():
    """Joints held straight for 0.3 s: the core settles into the soft contact, it does not fall."""
    for terrain in (FLAT, RUGGED):
        sim = Simulation(vector_robot("plus"), terrain=terrain)
        z0 = sim.data.qpos[2]
        sim.set_joint_targets([0.0] * sim.n_joints)
        sim.advance(0.3)
        assert abs(sim.data.qpos[2] - z0) < 2e-3


def test_target_cubes_are_visual_only():
    model = build_model(vector_robot("snake").body, terrain=FLAT, targets=[(1.0, -1.0), (0.0, -2.0)])
    for i, target in enumerate([(1.0, -1.0), (0.0, -2.0)], start=1):
        g = model.geom(f"target_{i}")
        assert model.geom_contype[g.id] == 0 and model.geom_conaffinity[g.id] == 0
        np.testing.assert_allclose(model.geom_pos[g.id][:2], target)
        assert model.geom_rgba[g.id][0] > 0.8 and model.geom_rgba[g.id][1] < 0.2  # red


def test_core_only_body_compiles():
    model = build_model(build_body([ModuleSpec(0, "core")]), terrain=RUGGED)
    assert model.nu == 0 and model.body_subtreemass[model.body("core").id] == pytest.approx(0.25)


EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.mark.parametrize("name", ["gecko", "gecko3d", "stilts", "snake"])
def test_actuator_k_drives_hinge_k_while_joints_follow_the_body_tree(name):
    robot = load_robot(EXAMPLES / f"{name}.robot.json")
    model = build_model(robot.body, terrain=FLAT)
    joints = [model.joint(f"hinge_{h.id}").id for h in robot.body.hinges]
    assert [int(model.actuator_trnid[k][0]) for k in range(model.nu)] == joints
    tree_order = joints == sorted(joints)
    assert tree_order == (name == "snake")  # gecko, gecko3d and stilts: joint index != hinge index


def test_physics_settings_reach_the_compiled_model():
    body = vector_robot("spider").body
    default = build_model(body, terrain=FLAT)
    assert default.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON and default.opt.tolerance == 1e-8
    assert default.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_ISLAND  # off by default since the fidelity study
    legacy = build_model(body, terrain=FLAT, physics=LEGACY_PHYSICS)
    assert not legacy.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_ISLAND
    settings = PhysicsSettings(solver="cg", tolerance=1e-6, cone="elliptic", condim=6, islands=False)
    model = build_model(body, terrain=FLAT, physics=settings)
    assert model.opt.solver == mujoco.mjtSolver.mjSOL_CG and model.opt.tolerance == 1e-6
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_ISLAND
    assert set(model.geom_condim[model.geom_contype + model.geom_conaffinity > 0]) == {6}
    assert set(default.geom_condim) == {3}
    with pytest.raises(ValueError, match="solver"):
        PhysicsSettings(solver="gauss")
    with pytest.raises(ValueError, match="condim"):
        PhysicsSettings(condim=2)


def test_convex_collision_settings_reach_the_compiled_model():
    """The height field's narrow phase is MuJoCo's convex collision: its tolerance, iteration
    limit and pipeline are PhysicsSettings fields, MuJoCo's defaults unless set."""
    body = vector_robot("snake").body
    default = build_model(body, terrain=RUGGED)
    assert (default.opt.ccd_tolerance, default.opt.ccd_iterations) == (1e-6, 35)
    assert not default.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_NATIVECCD
    physics = PhysicsSettings(ccd_tolerance=1e-4, ccd_iterations=10, nativeccd=False)
    model = build_model(body, terrain=RUGGED, physics=physics)
    assert (model.opt.ccd_tolerance, model.opt.ccd_iterations) == (1e-4, 10)
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_NATIVECCD
    for bad in ({"ccd_tolerance": 0.0}, {"ccd_iterations": 0}, {"ccd_iterations": True}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            PhysicsSettings(**bad)


def _collides(model: mujoco.MjModel, a: int, b: int) -> bool:
    return bool(model.geom_contype[a] & model.geom_conaffinity[b] or model.geom_contype[b] & model.geom_conaffinity[a])


def test_contact_switches_keep_ground_contacts():
    body = vector_robot("spider").body
    floor = 0
    for physics, frames, others in [
        (LEGACY_PHYSICS, True, True),
        (PhysicsSettings(), False, True),  # the default since issue 13: hinge frames are mass only
        (dataclasses.replace(LEGACY_PHYSICS, self_contacts=False), True, False),
    ]:
        model = build_model(body, terrain=FLAT, physics=physics)
        assert model.geom(floor).name == "floor"
        parts = robot_geoms(model)
        frame_ids = [g for g in parts if model.geom(g).name.endswith("_frame")]
        rest = [g for g in parts if g not in frame_ids]
        assert frame_ids and all(_collides(model, floor, g) == frames for g in frame_ids)
        assert all(_collides(model, floor, g) for g in rest)  # the ground always holds the robot
        assert _collides(model, rest[0], rest[-1]) == others
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "m0_core") >= 0


def test_a_coarser_height_field_keeps_every_other_sample():
    body = vector_robot("snake").body
    fine = build_model(body, terrain=RUGGED)
    coarse = build_model(body, terrain=RUGGED, physics=PhysicsSettings(terrain_stride=2))
    assert (fine.hfield_nrow[0], coarse.hfield_nrow[0]) == (80, 40)
    kept = fine.hfield_data.reshape(80, 80)[::2, ::2]
    # MuJoCo scales a height field's data to a maximum of 1 (the field's top, 0.06 m).
    np.testing.assert_allclose(coarse.hfield_data.reshape(40, 40), kept / kept.max(), rtol=1e-6)


def test_torsional_and_rolling_friction_act_only_with_condim_4_or_6():
    """With condim 3 (the default) MuJoCo's contacts have sliding friction only: the torsional
    and rolling coefficients change nothing, bit for bit; with condim 6 they do."""
    from sim.physics.evaluator import Protocol, evaluate

    robot = vector_robot("spider")
    protocol = Protocol(3.0, ())

    def trajectory(condim: int, friction: tuple[float, float, float]):
        physics = PhysicsSettings(condim=condim, friction=friction)
        return evaluate(robot, terrain=FLAT, protocol=protocol, physics=physics).trajectory

    documented, tenfold = (1.0, 0.005, 0.0001), (1.0, 0.05, 0.001)
    assert trajectory(3, documented) == trajectory(3, tenfold)
    assert trajectory(6, documented) != trajectory(6, tenfold)


def test_a_flat_timestep_applies_on_flat_ground_only():
    physics = PhysicsSettings(timestep_s=0.001, flat_timestep_s=0.0025)
    body = vector_robot("snake").body
    assert build_model(body, terrain=FLAT, physics=physics).opt.timestep == 0.0025
    assert build_model(body, terrain=RUGGED, physics=physics).opt.timestep == 0.001
    assert physics.for_terrain("flat") == PhysicsSettings(timestep_s=0.0025, flat_timestep_s=None)
    assert physics.for_terrain("rugged") == PhysicsSettings(timestep_s=0.001, flat_timestep_s=None)
    with pytest.raises(ValueError, match="flat_timestep_s"):
        PhysicsSettings(flat_timestep_s=0.0)

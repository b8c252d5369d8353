"""The MuJoCo model of a robot on a terrain, built directly with :class:`mujoco.MjSpec`.

No XML text and no URDF: each module of a :class:`shared_cpg.Body` becomes MuJoCo bodies and
box geoms with the sizes and masses of SPEC 1, placed along the body tree (docs/physics.md has
the metric layout). What the compiled model guarantees, and the tests check:

* total mass = 0.250 kg (core) + 0.030 kg per brick + 0.089 kg per hinge (frame 0.011 on the
  parent side; servo 0.058 and plate 0.020 on the moving side), inertias from the boxes;
* every hinge is a joint limited to +-1.047 rad with armature 0.002, driven by a position
  servo modelled as MuJoCo's ``dcmotor`` actuator: PD gains kp = 5.0 N m/rad, kd = 0.05 N m s/rad,
  a stall torque of 0.948 N m (the force range) and a no-load speed of 6.34 rad/s (the
  torque-speed line of a DC motor: the motor cannot drive its joint faster than that);
* every geom carries the friction of :class:`PhysicsSettings`;
* the core, body ``"core"``, has a free joint; the robot spawns upright, facing world +x, with
  its lowest point exactly on the ground (no penetration, no drop).

The joint targets go into ``data.ctrl`` in the hinge order of :attr:`shared_cpg.Body.hinges`:
actuator ``k`` drives hinge ``k``. Joints are numbered in MuJoCo's body-tree order (depth
first), which is not always the hinge order (it differs for ``examples/gecko``, ``gecko3d`` and
``stilts``): read a hinge's joint by its name, ``model.joint("hinge_<module id>")``, or through
its actuator (``data.actuator_length[k]``, ``data.actuator_velocity[k]``), never by index.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np

from shared_cpg import BRICK, CORE, HINGE, JOINT_RANGE_RAD, Body, PlacedModule
from sim.physics.collision import merge_collision_boxes, self_contact_pairs
from sim.physics.settings import (  # noqa: F401  (re-exported: the model's users find them here)
    _CONDIMS,
    _CONES,
    _INTEGRATORS,
    _SOLVERS,
    LEGACY_PHYSICS,
    SERVO_ARMATURE,
    SERVO_EFFORT_NM,
    SERVO_KP,
    SERVO_KV,
    SERVO_SPEED_RAD_S,
    SERVO_VOLTAGE_V,
    STAGE1_PHYSICS,
    PhysicsSettings,
    ServoModel,
)
from sim.physics.terrain import FIELD_SIZE_M, MAX_HEIGHT_M, Terrain, heights, max_height_under

# --- SPEC 1 module geometry (m) and masses (kg) ---
CORE_SIZE_M = (0.089, 0.089, 0.0603)
CORE_MASS_KG = 0.250
BRICK_SIZE_M = (0.0629, 0.0629, 0.0603)
BRICK_MASS_KG = 0.030
HINGE_FRAME_SIZE_M = (0.018, 0.053, 0.0166)
HINGE_FRAME_MASS_KG = 0.011
HINGE_SERVO_SIZE_M = (0.0583, 0.0512, 0.020)
HINGE_SERVO_MASS_KG = 0.058
HINGE_PLATE_SIZE_M = (0.002, 0.053, 0.053)
HINGE_PLATE_MASS_KG = 0.020
MODULE_MASS_KG = {
    CORE: CORE_MASS_KG,
    BRICK: BRICK_MASS_KG,
    HINGE: HINGE_FRAME_MASS_KG + HINGE_SERVO_MASS_KG + HINGE_PLATE_MASS_KG,
}

#: The default settings (frozen: one instance serves every call).
_DEFAULT_PHYSICS = PhysicsSettings()

#: Visual-only target cubes (SPEC 9: a red cube the robot's camera looks for).
TARGET_SIZE_M = 0.1
TARGET_RGBA = (0.9, 0.05, 0.05, 1.0)
ARENA_SIZE_M = 10.0
#: Depth of the plane below a height field's zero level (rugged terrain).
PLANE_BELOW_FIELD_M = 0.005


@dataclass(frozen=True)
class _Box:
    name: str
    centre: tuple[float, float, float]  # in the MuJoCo body's frame
    size: tuple[float, float, float]  # full edge lengths
    mass_kg: float
    rgba: tuple[float, float, float, float]


@dataclass(frozen=True)
class ModuleLayout:
    """Where a module's parts sit, in the module's own frame (x away from the parent, origin
    at the attachment point on the parent's face; for the core, its centre).

    Attributes:
        fixed: boxes rigidly attached on the parent side.
        moving: boxes behind the hinge joint (hinges only), in the frame of the moving body,
            whose origin is ``joint_at`` in the module frame.
        faces: attachment point of each child face, in the frame of the body that carries it
            (the moving body for a hinge).
    """

    fixed: tuple[_Box, ...]
    moving: tuple[_Box, ...] = ()
    joint_at: tuple[float, float, float] | None = None
    faces: dict[str, tuple[float, float, float]] = field(default_factory=dict)


_CORE_RGBA = (0.95, 0.85, 0.2, 1.0)
_BRICK_RGBA = (0.2, 0.45, 0.9, 1.0)
_FRAME_RGBA = (0.6, 0.6, 0.6, 1.0)
_SERVO_RGBA = (0.15, 0.15, 0.15, 1.0)
_PLATE_RGBA = (0.9, 0.5, 0.1, 1.0)


def module_layout(module_type: str) -> ModuleLayout:
    """The metric layout of one module type (docs/physics.md draws it)."""
    if module_type == CORE:
        hx, hy, _ = (s / 2 for s in CORE_SIZE_M)
        return ModuleLayout(
            fixed=(_Box("core", (0.0, 0.0, 0.0), CORE_SIZE_M, CORE_MASS_KG, _CORE_RGBA),),
            faces={"front": (hx, 0.0, 0.0), "back": (-hx, 0.0, 0.0), "left": (0.0, hy, 0.0), "right": (0.0, -hy, 0.0)},
        )
    if module_type == BRICK:
        lx, ly, _ = BRICK_SIZE_M
        return ModuleLayout(
            fixed=(_Box("brick", (lx / 2, 0.0, 0.0), BRICK_SIZE_M, BRICK_MASS_KG, _BRICK_RGBA),),
            faces={"front": (lx, 0.0, 0.0), "left": (lx / 2, ly / 2, 0.0), "right": (lx / 2, -ly / 2, 0.0)},
        )
    if module_type == HINGE:
        frame_x = HINGE_FRAME_SIZE_M[0]
        servo_x = HINGE_SERVO_SIZE_M[0]
        plate_x = HINGE_PLATE_SIZE_M[0]
        return ModuleLayout(
            fixed=(_Box("frame", (frame_x / 2, 0.0, 0.0), HINGE_FRAME_SIZE_M, HINGE_FRAME_MASS_KG, _FRAME_RGBA),),
            moving=(
                _Box("servo", (servo_x / 2, 0.0, 0.0), HINGE_SERVO_SIZE_M, HINGE_SERVO_MASS_KG, _SERVO_RGBA),
                _Box("plate", (servo_x + plate_x / 2, 0.0, 0.0), HINGE_PLATE_SIZE_M, HINGE_PLATE_MASS_KG, _PLATE_RGBA),
            ),
            joint_at=(frame_x, 0.0, 0.0),
            faces={"front": (servo_x + plate_x, 0.0, 0.0)},
        )
    raise ValueError(f"module type: expected core, brick or hinge, got {module_type!r}")


def body_mass_kg(body: Body) -> float:
    """Sum of the SPEC 1 module masses of a body."""
    return float(sum(MODULE_MASS_KG[m.type] for m in body.modules))


def _quat(rotation: np.ndarray) -> list[float]:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rotation, dtype=np.float64).ravel())
    return quat.tolist()


def _relative_rotation(parent: PlacedModule, child: PlacedModule) -> np.ndarray:
    return np.asarray(parent.orientation, dtype=np.float64).T @ np.asarray(child.orientation, dtype=np.float64)


@dataclass
class _Placed:
    """A MuJoCo body being built, with its world pose in the spawn configuration."""

    spec_body: mujoco.MjsBody
    rotation: np.ndarray
    position: np.ndarray


def build_spec(
    body: Body,
    *,
    terrain: Terrain,
    physics: PhysicsSettings = _DEFAULT_PHYSICS,
    targets: tuple[tuple[float, float], ...] | list[tuple[float, float]] = (),
) -> mujoco.MjSpec:
    """The robot on its terrain, as an editable spec (add cameras or textures, then compile).

    Args:
        body: the placed body tree.
        terrain: flat or rugged ground.
        physics: timestep, integrator, friction.
        targets: (x, y) of red visual-only cubes (no collisions, no mass).

    Returns:
        A spec whose core body is named ``"core"``; hinge ``k`` (hinge order) has joint and
        actuator ``"hinge_<module id>"``, the actuator at index ``k`` (the joint's index follows
        the body tree, not the hinge order).
    """
    physics = physics.for_terrain(terrain.kind)
    spec = _empty_spec(physics)
    friction = list(physics.friction)
    _add_ground(spec, terrain, friction, physics.terrain_stride)
    _add_targets(spec, terrain, targets)
    spec.worldbody.add_light(
        name="sun", pos=[0.0, 0.0, 4.0], dir=[0.0, 0.0, -1.0], diffuse=[0.7, 0.7, 0.7], castshadow=False
    )  # software GL renders shadows ~5x slower

    boxes: list[tuple[np.ndarray, np.ndarray]] = []  # world centre and world half-extents at spawn
    core = body.core
    core_body = spec.worldbody.add_body(name="core")
    core_body.add_freejoint(name="root")
    placed: dict[int, _Placed] = {core.id: _Placed(core_body, np.eye(3), np.zeros(3))}
    _add_boxes(core_body, module_layout(CORE).fixed, f"m{core.id}", friction, placed[core.id], boxes)
    for module in body.modules[1:]:
        placed[module.id] = _add_module(spec, body, module, placed, friction, boxes)

    strength = physics.servo_strength
    for k, module in enumerate(body.hinges):
        servo = physics.servo
        if strength:
            servo = dataclasses.replace(servo, effort_nm=servo.effort_nm * strength[k % len(strength)])
        _add_servo(spec, f"hinge_{module.id}", servo)
    if physics.mass_scale != 1.0:
        for geom in spec.geoms:
            geom.mass = geom.mass * physics.mass_scale
    _set_contacts(spec, physics)
    if physics.merged_collision_boxes:
        merge_collision_boxes(spec)
    if physics.exclude_unreachable_pairs:
        for body1, body2 in _unreachable_pairs(
            body, physics.hinge_frame_contacts, physics.self_contacts, physics.merged_collision_boxes
        ):
            spec.add_exclude(bodyname1=body1, bodyname2=body2)

    core_body.pos = [0.0, 0.0, _spawn_lift(boxes, terrain)]
    if terrain.kind != "flat":
        core_body.pos = [0.0, 0.0, core_body.pos[2] - _terrain_clearance(spec)]
    return spec


def _empty_spec(physics: PhysicsSettings) -> mujoco.MjSpec:
    """A spec with nothing in it yet, with the compiler and solver options of ``physics``."""
    spec = mujoco.MjSpec()
    spec.modelname = "robot"
    spec.compiler.degree = False
    spec.compiler.autolimits = True
    spec.option.timestep = physics.timestep_s
    spec.option.integrator = _INTEGRATORS[physics.integrator]
    spec.option.iterations = physics.iterations
    spec.option.ls_iterations = physics.ls_iterations
    spec.option.solver = _SOLVERS[physics.solver]
    spec.option.tolerance = physics.tolerance
    spec.option.cone = _CONES[physics.cone]
    spec.option.ccd_tolerance = physics.ccd_tolerance
    spec.option.ccd_iterations = physics.ccd_iterations
    if not physics.nativeccd:
        spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_NATIVECCD)
    if not physics.islands:
        spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_ISLAND)
    # The midphase (bounding-volume tree) only prunes collision pairs; for a 10-module robot it
    # costs more than it saves (3-8 % of an evaluation) and results are identical without it.
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)
    return spec


def _add_targets(spec: mujoco.MjSpec, terrain: Terrain, targets: Sequence[tuple[float, float]]) -> None:
    """The red target cubes, resting on the terrain: visual only (no collisions, no mass)."""
    for i, target in enumerate(targets):
        spec.worldbody.add_geom(
            name=f"target_{i + 1}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[TARGET_SIZE_M / 2] * 3,
            pos=[float(target[0]), float(target[1]), max_height_under_point(terrain, target) + TARGET_SIZE_M / 2],
            rgba=list(TARGET_RGBA),
            contype=0,
            conaffinity=0,
            mass=0.0,
            group=1,
        )


def _add_module(
    spec: mujoco.MjSpec,
    body: Body,
    module: PlacedModule,
    placed: dict[int, _Placed],
    friction: list[float],
    boxes: list[tuple[np.ndarray, np.ndarray]],
) -> _Placed:
    """One non-core module as bodies and boxes on its parent's body in ``placed``; returns the body
    its children attach to (for a hinge, the moving one behind the joint)."""
    parent = body.module(module.parent)
    carrier = placed[parent.id]
    layout = module_layout(module.type)
    face_at = np.asarray(module_layout(parent.type).faces[module.face])
    relative = _relative_rotation(parent, module)
    name = f"m{module.id}"
    frame = _Placed(
        carrier.spec_body.add_body(
            name=name if module.type != HINGE else f"{name}_frame", pos=face_at.tolist(), quat=_quat(relative)
        ),
        carrier.rotation @ relative,
        carrier.position + carrier.rotation @ face_at,
    )
    _add_boxes(frame.spec_body, layout.fixed, name, friction, frame, boxes)
    if module.type != HINGE:
        return frame
    joint_at = np.asarray(layout.joint_at)
    moving = _Placed(
        frame.spec_body.add_body(name=f"hinge_{module.id}", pos=joint_at.tolist()),
        frame.rotation,
        frame.position + frame.rotation @ joint_at,
    )
    moving.spec_body.add_joint(
        name=f"hinge_{module.id}",
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=[0.0, 1.0, 0.0],
        range=[-JOINT_RANGE_RAD, JOINT_RANGE_RAD],
        limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        armature=SERVO_ARMATURE,
    )
    _add_boxes(moving.spec_body, layout.moving, name, friction, moving, boxes)
    # Frame and servo touch at the joint. MuJoCo filters parent-child contacts anyway, except
    # under a body welded to the world (a caller may weld the core), so exclude them outright.
    spec.add_exclude(bodyname1=f"{name}_frame", bodyname2=f"hinge_{module.id}")
    return moving


@functools.lru_cache(maxsize=256)
def _unreachable_pairs(
    body: Body, hinge_frame_contacts: bool, self_contacts: bool, merged_collision_boxes: bool
) -> tuple[tuple[str, str], ...]:
    """The body pairs :func:`sim.physics.collision.self_contact_pairs` proves never touch (the robot's
    geometry alone decides it, so it is computed once per body on flat ground)."""
    robot_only = dataclasses.replace(
        PhysicsSettings(),
        hinge_frame_contacts=hinge_frame_contacts,
        self_contacts=self_contacts,
        merged_collision_boxes=merged_collision_boxes,
    )
    model = build_spec(body, terrain=Terrain("flat"), physics=robot_only).compile()
    return tuple((v.body1, v.body2) for v in self_contact_pairs(model) if v.verdict == "unreachable")


def max_height_under_point(terrain: Terrain, point: tuple[float, float]) -> float:
    half = TARGET_SIZE_M / 2
    x, y = float(point[0]), float(point[1])
    return max_height_under(terrain, (x - half, x + half), (y - half, y + half))


def _set_contacts(spec: mujoco.MjSpec, physics: PhysicsSettings) -> None:
    """Contact dimensionality and which robot parts collide (:class:`PhysicsSettings`)."""
    for geom in spec.geoms:
        if geom.contype == 0 and geom.conaffinity == 0:
            continue  # visual only (target cubes)
        geom.condim = physics.condim
        if not geom.name.startswith("m"):
            continue  # the ground
        if not physics.hinge_frame_contacts and geom.name.endswith("_frame"):
            geom.contype, geom.conaffinity = 0, 0
        elif not physics.self_contacts:
            geom.contype = 0  # still collides with the ground (contype 1, conaffinity 1)


def _add_ground(spec: mujoco.MjSpec, terrain: Terrain, friction: list[float], stride: int = 1) -> None:
    texture = spec.add_texture(
        name="floor",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.82, 0.82, 0.8],
        rgb2=[0.62, 0.64, 0.66],
        width=64,
        height=64,
    )
    material = spec.add_material(name="floor", texrepeat=[ARENA_SIZE_M * 2, ARENA_SIZE_M * 2], texuniform=False)
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = texture.name
    field = heights(terrain)
    if field is not None and stride > 1:
        field = field[::stride, ::stride]
    # Under a height field the plane sits a little lower, so the two never touch the robot at
    # once in the grooves (height 0) and do not z-fight in pictures.
    spec.worldbody.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[ARENA_SIZE_M / 2, ARENA_SIZE_M / 2, 0.05],
        pos=[0.0, 0.0, 0.0 if field is None else -PLANE_BELOW_FIELD_M],
        friction=friction,
        material="floor",
    )
    if field is None:
        return
    half = FIELD_SIZE_M / 2
    spec.add_hfield(
        name="terrain",
        size=[half, half, MAX_HEIGHT_M, 0.05],
        nrow=field.shape[0],
        ncol=field.shape[1],
        userdata=(field / MAX_HEIGHT_M).ravel().tolist(),
    )
    spec.add_material(name="terrain", rgba=[0.55, 0.5, 0.42, 1.0], specular=0.0, shininess=0.0, reflectance=0.0)
    spec.worldbody.add_geom(
        name="terrain",
        type=mujoco.mjtGeom.mjGEOM_HFIELD,
        hfieldname="terrain",
        friction=friction,
        material="terrain",
    )


def _add_boxes(
    spec_body: mujoco.MjsBody,
    parts: tuple[_Box, ...],
    prefix: str,
    friction: list[float],
    placed: _Placed,
    boxes: list[tuple[np.ndarray, np.ndarray]],
) -> None:
    for part in parts:
        spec_body.add_geom(
            name=f"{prefix}_{part.name}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[s / 2 for s in part.size],
            pos=list(part.centre),
            mass=part.mass_kg,
            friction=friction,
            rgba=list(part.rgba),
        )
        centre = placed.position + placed.rotation @ np.asarray(part.centre)
        half = np.abs(placed.rotation) @ (np.asarray(part.size) / 2)
        boxes.append((centre, half))


def _add_servo(spec: mujoco.MjSpec, joint: str, servo: ServoModel) -> None:
    actuator = spec.add_actuator(name=joint, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    # A position-commanded DC motor: tau = kp (target - q) - kd qdot, delivered until the drive
    # voltage saturates, which bounds the torque by stall * (1 - qdot / no_load_speed).
    actuator.set_to_dcmotor(
        motorconst=[0.0, 0.0],
        resistance=0.0,
        nominal=[SERVO_VOLTAGE_V, servo.effort_nm, servo.speed_rad_s],
        saturation=[servo.effort_nm, 0.0, 0.0],
        controller=[servo.kp, 0.0, servo.kd, 0.0, 0.0, SERVO_VOLTAGE_V],
        ctrlspec=int(mujoco.mjtCtrlInput.mjINPUT_POS),
    )
    actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    actuator.ctrlrange = [-JOINT_RANGE_RAD, JOINT_RANGE_RAD]


def _spawn_lift(boxes: list[tuple[np.ndarray, np.ndarray]], terrain: Terrain) -> float:
    """Height of the core centre that puts the robot's lowest point on the ground.

    On the rugged terrain each box is held above the highest ground under its footprint, so
    the robot rests on the tallest bumps beneath it without penetrating any.
    """
    lift = -np.inf
    for centre, half in boxes:
        lo, hi = centre - half, centre + half
        ground = max_height_under(terrain, (lo[0], hi[0]), (lo[1], hi[1]))
        lift = max(lift, ground - lo[2])
    return float(lift)


def _terrain_clearance(spec: mujoco.MjSpec) -> float:
    """Smallest gap (m) between the robot and the height field, measured by MuJoCo itself.

    :func:`_spawn_lift` bounds the height field by its samples, which can leave the robot a few
    millimetres above the triangulated surface; a probe compile with a wide contact margin on the
    terrain reports the true distances, and lowering the robot by the smallest one makes it rest
    on the surface.
    """
    probe = spec.copy()
    probe.geom("terrain").margin = 2 * MAX_HEIGHT_M
    model = probe.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    terrain_id = model.geom("terrain").id
    gaps = [c.dist for c in data.contact[: data.ncon] if terrain_id in (c.geom1, c.geom2)]
    return min(gaps) if gaps else 0.0


def build_model(
    body: Body,
    *,
    terrain: Terrain,
    physics: PhysicsSettings = _DEFAULT_PHYSICS,
    targets: tuple[tuple[float, float], ...] | list[tuple[float, float]] = (),
) -> mujoco.MjModel:
    """Compile :func:`build_spec`."""
    return build_spec(body, terrain=terrain, physics=physics, targets=targets).compile()

"""The simulator's settings: the servo model and the physics options of every evaluation.

:class:`PhysicsSettings` is what a database records and a resumed run reuses; its defaults are
today's (docs/physics.md, "Physics settings"), :data:`LEGACY_PHYSICS` and :data:`STAGE1_PHYSICS`
the settings of older results. :class:`ServoModel` holds the servo's SPEC 1 numbers. The model
itself is built by :mod:`sim.physics.model`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import mujoco

# --- SPEC 1 servo ---
SERVO_KP = 5.0
SERVO_KV = 0.05
SERVO_ARMATURE = 0.002
SERVO_EFFORT_NM = 0.948
SERVO_SPEED_RAD_S = 6.34
#: Nominal supply voltage of the servo's motor model. Only the ratios matter: with the stall
#: torque and no-load speed fixed, any voltage gives the same torque-speed line.
SERVO_VOLTAGE_V = 6.0

_INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}


_SOLVERS = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG, "pgs": mujoco.mjtSolver.mjSOL_PGS}
_CONES = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}
_CONDIMS = (1, 3, 4, 6)


@dataclass(frozen=True)
class ServoModel:
    """The position servo's numbers (SPEC 1 by default; ``sim.calibrate`` fits them to a robot).

    Attributes:
        kp, kd: PD gains of the on-board controller (N m / rad, N m s / rad).
        effort_nm: stall torque (the force range).
        speed_rad_s: no-load speed (the end of the DC motor's torque-speed line).
    """

    kp: float = SERVO_KP
    kd: float = SERVO_KV
    effort_nm: float = SERVO_EFFORT_NM
    speed_rad_s: float = SERVO_SPEED_RAD_S


@dataclass(frozen=True)
class PhysicsSettings:
    """How MuJoCo integrates the world. The defaults come from the fidelity study
    (``python -m sim.studies.bench --fidelity``, docs/physics.md): the fastest settings that rank robots,
    and the candidates of a RevDE iteration, as the legacy default (:data:`LEGACY_PHYSICS`,
    implicitfast 1 ms, itself chosen by ``--convergence``) does: 2 ms on rugged ground, 2.5 ms on
    flat ground, constraint islands off, hinge frames without contacts. (Stage 1 of the study chose
    1 ms on rugged ground, :data:`STAGE1_PHYSICS`; its stage 5, every row rerun on an idle machine
    under the pinned MuJoCo 4.1.0, found 2 ms passing there.)

    Attributes:
        timestep_s: physics step.
        integrator: one of ``euler``, ``rk4``, ``implicit``, ``implicitfast``.
        friction: (sliding, torsional, rolling) coefficients on every geom.
        iterations: constraint solver iterations.
        ls_iterations: line-search iterations of the solver.
        solver: ``newton``, ``cg`` or ``pgs``.
        tolerance: the solver's convergence tolerance.
        cone: friction cones, ``pyramidal`` or ``elliptic``.
        condim: contact dimensionality: 3 (sliding friction), 4 (+ torsional), 6 (+ rolling);
            1 is frictionless.
        islands: MuJoCo's constraint island discovery (off: one island per step).
        hinge_frame_contacts: the hinge frames (the small boxes on the parent side of each
            hinge) collide; off, they are only mass.
        self_contacts: robot parts collide with each other; off, they collide with the ground only.
        terrain_stride: the rugged height field keeps every ``terrain_stride``-th sample (1 =
            SPEC 6's 80 x 80; 2 = 40 x 40, a coarser terrain, not SPEC 6's).
        ccd_tolerance: the convex-collision solver's tolerance (m; MuJoCo's ``ccd_tolerance``,
            default 1e-6). It is what the height field's narrow phase runs: each box against
            the terrain's triangular prisms.
        ccd_iterations: the convex-collision solver's iteration limit (MuJoCo's
            ``ccd_iterations``, default 35).
        nativeccd: MuJoCo's native GJK/EPA convex collision (its default); off, the legacy
            libccd (MPR) pipeline.
        flat_timestep_s: the physics step on flat ground, where the fidelity study found a
            longer step ranks robots as the short one does; None = ``timestep_s``. Every
            consumer resolves it through :meth:`for_terrain`.
        servo: the servo model of every hinge.
        latency_ticks: control ticks between reading the pose and the servos receiving the
            targets computed from it (``sim.physics.evaluator``; 0 = the same tick).
        merged_collision_boxes: the colliding boxes of one rigid group collide as fewer boxes
            where their union is a box (bricks welded side by side); masses, inertias and the
            collision shape are unchanged (:mod:`sim.physics.collision`).
        exclude_unreachable_pairs: robot body pairs proven never to touch (for every joint
            angle in range) are excluded from collision detection (:mod:`sim.physics.collision`).
        mass_scale: every module's mass (and so its inertia) times this: real printed modules,
            screws, horns and cables weigh more than SPEC 1's parts (``physics.json``'s
            ``module_mass_scale``; 1 = SPEC 1).
        servo_strength: per hinge (in hinge order, repeating), its stall torque times this: the
            servo-to-servo spread of a real build, which no fit sees one servo at a time; empty =
            every servo as ``servo`` says. Realities of the calibration benchmark use it.
    """

    timestep_s: float = 0.002
    integrator: str = "implicitfast"
    friction: tuple[float, float, float] = (1.0, 0.005, 0.0001)
    iterations: int = 50
    ls_iterations: int = 20
    solver: str = "newton"
    tolerance: float = 1e-8
    cone: str = "pyramidal"
    condim: int = 3
    islands: bool = False
    hinge_frame_contacts: bool = False
    self_contacts: bool = True
    terrain_stride: int = 1
    ccd_tolerance: float = 1e-6
    ccd_iterations: int = 35
    nativeccd: bool = True
    flat_timestep_s: float | None = 0.0025
    servo: ServoModel = ServoModel()
    latency_ticks: int = 0
    merged_collision_boxes: bool = False
    exclude_unreachable_pairs: bool = False
    mass_scale: float = 1.0
    servo_strength: tuple[float, ...] = ()

    def for_terrain(self, kind: str) -> PhysicsSettings:
        """The settings one evaluation on terrain ``kind`` runs with (``flat_timestep_s``
        resolved: the result's ``timestep_s`` is the step used, its ``flat_timestep_s`` None)."""
        if self.flat_timestep_s is None:
            return self
        if kind == "flat":
            return dataclasses.replace(self, timestep_s=self.flat_timestep_s, flat_timestep_s=None)
        return dataclasses.replace(self, flat_timestep_s=None)

    def __post_init__(self) -> None:
        if self.integrator not in _INTEGRATORS:
            raise ValueError(f"integrator: expected one of {', '.join(_INTEGRATORS)}, got {self.integrator!r}")
        if not self.timestep_s > 0:
            raise ValueError(f"timestep_s: expected a positive number, got {self.timestep_s!r}")
        if self.solver not in _SOLVERS:
            raise ValueError(f"solver: expected one of {', '.join(_SOLVERS)}, got {self.solver!r}")
        if self.cone not in _CONES:
            raise ValueError(f"cone: expected one of {', '.join(_CONES)}, got {self.cone!r}")
        if self.condim not in _CONDIMS:
            raise ValueError(f"condim: expected one of {', '.join(map(str, _CONDIMS))}, got {self.condim!r}")
        if not self.tolerance >= 0:
            raise ValueError(f"tolerance: expected a number >= 0, got {self.tolerance!r}")
        if self.flat_timestep_s is not None and not self.flat_timestep_s > 0:
            raise ValueError(f"flat_timestep_s: expected a positive number or None, got {self.flat_timestep_s!r}")
        if not self.ccd_tolerance > 0:
            raise ValueError(f"ccd_tolerance: expected a positive number, got {self.ccd_tolerance!r}")
        if isinstance(self.ccd_iterations, bool) or not isinstance(self.ccd_iterations, int) or self.ccd_iterations < 1:
            raise ValueError(f"ccd_iterations: expected a whole number >= 1, got {self.ccd_iterations!r}")
        if not (isinstance(self.terrain_stride, int) and 1 <= self.terrain_stride <= 8):
            raise ValueError(f"terrain_stride: expected a whole number 1..8, got {self.terrain_stride!r}")
        for name in ("merged_collision_boxes", "exclude_unreachable_pairs"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: expected true or false, got {getattr(self, name)!r}")
        if isinstance(self.latency_ticks, bool) or not isinstance(self.latency_ticks, int) or self.latency_ticks < 0:
            raise ValueError(f"latency_ticks: expected a whole number of ticks >= 0, got {self.latency_ticks!r}")
        if not 0.25 <= self.mass_scale <= 4.0:
            raise ValueError(f"mass_scale: expected a number in [0.25, 4], got {self.mass_scale!r}")
        if not isinstance(self.servo_strength, tuple) or not all(0.1 <= v <= 10.0 for v in self.servo_strength):
            raise ValueError(f"servo_strength: expected a tuple of factors in [0.1, 10], got {self.servo_strength!r}")


#: The settings of every evaluation before 2026-12-15 (commit 69cbe65; and of every database that does not record
#: its physics): implicitfast 1 ms, Newton 50 / 20, pyramidal cones, condim 3, all parts collide.
LEGACY_PHYSICS = PhysicsSettings(
    timestep_s=0.001,
    integrator="implicitfast",
    friction=(1.0, 0.005, 0.0001),
    iterations=50,
    ls_iterations=20,
    solver="newton",
    tolerance=1e-8,
    cone="pyramidal",
    condim=3,
    islands=True,
    hinge_frame_contacts=True,
    self_contacts=True,
    terrain_stride=1,
    ccd_tolerance=1e-6,
    ccd_iterations=35,
    nativeccd=True,
    flat_timestep_s=None,
    merged_collision_boxes=False,
    exclude_unreachable_pairs=False,
)

#: The default of the fidelity study's stage-1 decision (14-23 December 2026), with which the
#: reproduction study (docs/reproduction) and the figures before stage 5 were made: rugged 1 ms,
#: flat 2.5 ms, islands off, hinge frames without contacts.
STAGE1_PHYSICS = dataclasses.replace(LEGACY_PHYSICS, islands=False, hinge_frame_contacts=False, flat_timestep_s=0.0025)

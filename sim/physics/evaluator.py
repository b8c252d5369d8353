"""Closed-loop evaluation of a robot in MuJoCo: the point-navigation task of SPEC 5.

One evaluation runs ``protocol.duration_s`` of simulated time. At every control tick (1 /
control_hz) the core's pose gives theta to the current target (``shared_cpg.heading_error``),
the CPG outputs are steered (``shared_cpg`` steering, SPEC 4) and become the servos' position targets;
then MuJoCo advances one control period in a single ``mj_step(model, data, nstep)`` call, so
the Python work per tick is a few microseconds. The core's (x, y) is sampled at
``protocol.sample_hz`` including t = 0 (301 samples for 60 s at 5 Hz); a target counts as
reached, and the controller turns to the next one, at the first sample within 0.1 m of it, the
same rule the scorer applies. After the last target the robot keeps steering to it. The
trajectory is scored by ``shared_cpg.point_navigation_fitness``, the scorer of tracked runs.

The CPG is linear and does not feel the physics, so its outputs for the whole run are computed
up front: Phi = expm(W dt) of ``shared_cpg``'s W by ``shared_cpg``'s algorithm, in NumPy, and
X_k = Phi^k X_0; steering is applied per tick with the shared steering functions. The joint
targets equal ``shared_cpg.Controller``'s to rounding (tests compare them with tests/vectors).

An evaluation is *unstable* when MuJoCo produces NaN/inf or warns of a bad acceleration (it
then resets the state), when a constraint buffer overflows, or when the core runs away (more
than 50 m from the start: no servo-driven robot of this size walks that far in a run, so the
state has exploded) or flies (z above 1 m or below -1 m). Walking off the 10 x 10 m arena is not
a failure: the ground plane extends beyond it, and the scorer already penalises a robot that
heads away from its targets. It scores :data:`FAILED_FITNESS`,
ranks below every stable robot, and the caller carries on. Same robot, terrain, physics and
protocol: same result, bit for bit (MuJoCo is deterministic on one thread).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from shared_cpg import (
    JOINT_RANGE_RAD,
    Body,
    BrainParameters,
    Robot,
    cpg_matrix,
    heading_error,
    path_length,
    point_navigation_fitness,
    slowdown,
)
from shared_cpg.cpg import INITIAL_STATE
from shared_cpg.fitness import REACH_RADIUS_M
from shared_cpg.protocol import DEFAULT_CONTROL_HZ, PROTOCOLS, SIM_PROTOCOL, Protocol, _targets_tuple
from shared_cpg.protocol import (
    PHYSICAL_PROTOCOL as PHYSICAL_PROTOCOL,  # re-exported: sim.physics.evaluator is where the simulator's users find it
)
from shared_cpg.steering import joint_sides
from sim.physics import exact
from sim.physics.model import PhysicsSettings, build_model, build_spec
from sim.physics.terrain import FLAT, Terrain

#: Fitness of an unstable evaluation: far below anything a stable robot can score in the arena
#: (whose worst is about -12: 6 m from the target plus a 60 m path), finite so means stay finite.
FAILED_FITNESS = -100.0
FLY_HEIGHT_M = 1.0
#: Distance from the start beyond which the state is taken to have exploded (not walked).
RUNAWAY_DISTANCE_M = 50.0
TAYLOR_DEGREE = 18  # as shared_cpg.linalg.expm
_BLOCK = 40
_BAD_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_CONTACTFULL,
    mujoco.mjtWarning.mjWARN_CNSTRFULL,
)


def protocol_by_name(name: str) -> Protocol:
    """``"sim"`` (SPEC 5: 60 s, targets (1, -1), (0, -2)) or ``"physical"`` (SPEC 9: 24 s,
    targets (0.4, 0), (0, -0.4))."""
    try:
        return PROTOCOLS[name]
    except KeyError:
        raise ValueError(f"protocol: expected one of {', '.join(PROTOCOLS)}, got {name!r}") from None


@dataclass(frozen=True)
class EvaluationResult:
    """The outcome of one evaluation (plain data, picklable).

    Attributes:
        fitness: SPEC 5 fitness, or :data:`FAILED_FITNESS` when unstable.
        targets_reached: targets reached in order.
        path_length: length (m) of the sampled path.
        trajectory: samples (t_s, x_m, y_m) of the core; for an unstable run, those before it
            failed.
        unstable: the simulation failed (see the module docstring); ``reason`` says how.
    """

    fitness: float
    targets_reached: int
    path_length: float
    trajectory: tuple[tuple[float, float, float], ...]
    unstable: bool = False
    reason: str = ""

    def to_dict(self) -> dict:
        """JSON-ready form (trajectory as [[t, x, y], ...])."""
        return {
            "fitness": self.fitness,
            "targets_reached": self.targets_reached,
            "path_length": self.path_length,
            "unstable": self.unstable,
            "reason": self.reason,
            "trajectory": [list(s) for s in self.trajectory],
        }


@dataclass(frozen=True)
class _Schedule:
    ticks: int
    steps_per_tick: int
    ticks_per_sample: int
    control_period_s: float


def _whole(ratio: float, what: str) -> int:
    n = round(ratio)
    if n < 1 or abs(n - ratio) > 1e-6 * max(1.0, ratio):
        raise ValueError(f"{what}: expected a whole number, got {ratio:.6g}")
    return n


def schedule(protocol: Protocol, *, control_hz: float, timestep_s: float) -> _Schedule:
    """Ticks, physics steps per tick and ticks per sample; all must divide evenly."""
    period = 1.0 / control_hz
    return _Schedule(
        ticks=_whole(protocol.duration_s * control_hz, "duration_s x control_hz (control ticks)"),
        steps_per_tick=_whole(period / timestep_s, "control period / timestep_s (physics steps per tick)"),
        ticks_per_sample=_whole(control_hz / protocol.sample_hz, "control_hz / sample_hz (ticks per sample)"),
        control_period_s=period,
    )


def cpg_transition(brain: BrainParameters, *, dt_s: float) -> np.ndarray:
    """Phi = expm(W dt) in NumPy, by the algorithm of ``shared_cpg.linalg.expm`` (scaling and
    squaring, degree-18 Taylor series in Horner form) on ``shared_cpg.cpg_matrix``'s W.

    The pure-Python original (``shared_cpg.CpgNetwork``, which the Pi runs) takes milliseconds
    per robot, a few percent of an evaluation; this agrees with it to ~1e-16 (tested through
    the joint-target vectors, to 1e-12).
    """
    n = 2 * len(brain.hinge_weights)
    if n == 0:
        return np.zeros((0, 0))
    w = np.asarray(cpg_matrix(brain), dtype=np.float64).reshape(n, n) * dt_s
    norm = float(np.abs(w).sum(axis=0).max())
    squarings = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    scaled = w * 2.0**-squarings
    result = np.eye(n)
    for k in range(TAYLOR_DEGREE, 0, -1):
        result = exact.matmul(scaled, result) / k
        result[np.diag_indices(n)] += 1.0
    for _ in range(squarings):
        result = exact.matmul(result, result)
    return result


def cpg_outputs(brain: BrainParameters, *, control_hz: float, ticks: int) -> np.ndarray:
    """out_i = tanh(x_i) for ticks 0..ticks-1, shape (ticks, n_hinges): X_k = Phi^k X_0.

    Propagated in blocks of :data:`_BLOCK` ticks (X_{b+j} = Phi^j X_b) to keep Python out of
    the per-tick loop; the same products as stepping one tick at a time, to rounding.
    """
    n = len(brain.hinge_weights)
    phi = cpg_transition(brain, dt_s=1.0 / control_hz)
    powers = np.empty((_BLOCK, 2 * n, 2 * n))
    powers[0] = np.eye(2 * n)
    done, step = 1, phi  # Phi^j for j < _BLOCK by doubling: powers[k:2k] = powers[0:k] Phi^k
    while done < _BLOCK:
        more = min(done, _BLOCK - done)
        powers[done : done + more] = exact.matmul(powers[:more], step)
        done += more
        step = exact.matmul(step, step)
    jump = exact.matmul(powers[-1], phi)
    state = np.full(2 * n, INITIAL_STATE)
    states = np.empty((ticks + _BLOCK, 2 * n))
    for start in range(0, ticks, _BLOCK):
        states[start : start + _BLOCK] = exact.matmul(powers, state)
        state = exact.matmul(jump, state)
    return exact.tanh(states[:ticks, :n])


def core_pose(qpos: np.ndarray) -> tuple[float, float, float]:
    """(x, y, heading) of the core from its free joint's qpos (heading = yaw of the core's x axis)."""
    x, y, _, w, qx, qy, qz = qpos[:7].tolist()
    return x, y, math.atan2(2.0 * (qx * qy + w * qz), 1.0 - 2.0 * (qy * qy + qz * qz))


TickHook = Callable[[int, "float | None", np.ndarray], None]


def _position_failure(x: float, y: float, z: float) -> str:
    if abs(x) > RUNAWAY_DISTANCE_M or abs(y) > RUNAWAY_DISTANCE_M:
        return "core ran away (exploded state)"
    if abs(z) > FLY_HEIGHT_M:
        return "core flew off"
    return ""


def _warning_failure(data: mujoco.MjData) -> str:
    for warning in _BAD_WARNINGS:
        if data.warning[warning].number:
            return f"MuJoCo warning {mujoco.mjtWarning(warning).name}"
    return ""


def _state_failure(qpos: np.ndarray, time_s: float, expected_time_s: float) -> str:
    if not np.isfinite(qpos).all():
        return "non-finite state"
    if abs(time_s - expected_time_s) > 1e-6:  # MuJoCo resets the data after a bad acceleration
        return "MuJoCo reset the simulation (bad acceleration)"
    return _position_failure(float(qpos[0]), float(qpos[1]), float(qpos[2]))


def _failure(data: mujoco.MjData, qpos: np.ndarray, expected_time_s: float) -> str:
    return _warning_failure(data) or _state_failure(qpos, float(data.time), expected_time_s)


class _Navigation:
    """The task side of one run: samples, target order, theta, steering, the score."""

    def __init__(
        self, outputs: np.ndarray, sides: np.ndarray, protocol: Protocol, plan: _Schedule, start: tuple[float, float]
    ):
        self.outputs = outputs.tolist()  # plain floats: cheaper than NumPy for a handful of joints
        self.sides = [int(side) for side in sides]
        self.targets = protocol.targets
        self.plan = plan
        self.start = start
        self.reached = 0
        self.samples: list[tuple[float, float, float]] = []
        self.reason = ""

    def sample(self, t_s: float, x: float, y: float) -> None:
        self.samples.append((t_s, x, y))
        targets, reached = self.targets, self.reached
        if reached < len(targets) and math.hypot(x - targets[reached][0], y - targets[reached][1]) <= REACH_RADIUS_M:
            self.reached += 1

    def joint_targets(self, k: int, x: float, y: float, heading: float) -> tuple[list[float], float | None]:
        """Joint targets (rad) of tick k as shared_cpg.Controller computes them: (g out) 1.047."""
        outputs = self.outputs[k]
        if not self.targets:
            return [out * JOINT_RANGE_RAD for out in outputs], None
        theta = heading_error(x, y, heading, self.targets[min(self.reached, len(self.targets) - 1)])
        g = slowdown(theta)
        slowed = 1 if theta < 0 else -1
        return [
            g * out * JOINT_RANGE_RAD if side == slowed else out * JOINT_RANGE_RAD
            for out, side in zip(outputs, self.sides, strict=True)
        ], theta

    def result(self) -> EvaluationResult:
        trajectory = tuple(self.samples)
        if self.reason:
            length = path_length([(s[1], s[2]) for s in trajectory])
            return EvaluationResult(FAILED_FITNESS, 0, length, trajectory, True, self.reason)
        score = point_navigation_fitness(trajectory, self.targets, start=self.start)
        return EvaluationResult(score.fitness, score.targets_reached, score.path_length, trajectory, False, "")


class _Latency:
    """A delay line of joint targets: what goes in at tick k comes out at tick k + ticks."""

    def __init__(self, ticks: int, n_joints: int):
        self.line: deque[list[float]] = deque([[0.0] * n_joints for _ in range(ticks)])

    def push(self, targets: list[float]) -> list[float]:
        self.line.append(targets)
        return self.line.popleft()


def run_closed_loop(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    *,
    outputs: np.ndarray,
    sides: np.ndarray,
    protocol: Protocol,
    plan: _Schedule,
    on_tick: TickHook | None = None,
    latency_ticks: int = 0,
) -> EvaluationResult:
    """Run one evaluation from the spawn state of ``data`` (just reset, t = 0).

    Args:
        model, data: the compiled robot; actuator k drives hinge k.
        outputs: CPG outputs per tick, shape (plan.ticks, n_hinges).
        sides: +1 / -1 / 0 per hinge (left, right, centre line).
        protocol: duration, targets, sampling.
        plan: from :func:`schedule`.
        on_tick: called after the joint targets of tick k are set, before stepping, with
            (k, theta, ctrl); for recording and rendering.
        latency_ticks: the targets computed at tick k reach the servos at tick k + latency
            (before that the servos hold 0, the spawn pose).
    """
    qpos = data.qpos[:7]
    ctrl = data.ctrl
    run = _Navigation(outputs, sides, protocol, plan, (float(qpos[0]), float(qpos[1])))
    nstep = plan.steps_per_tick
    period = plan.control_period_s
    delay = _Latency(latency_ticks, len(sides)) if latency_ticks else None
    for k in range(plan.ticks):
        x, y, heading = core_pose(qpos)
        if k % plan.ticks_per_sample == 0:
            run.reason = _failure(data, qpos, k * period)
            if run.reason:
                break
            run.sample(k * period, x, y)
        if delay is None:
            ctrl[:], theta = run.joint_targets(k, x, y, heading)
        else:
            targets, theta = run.joint_targets(k, x, y, heading)
            ctrl[:] = delay.push(targets)
        if on_tick is not None:
            on_tick(k, theta, ctrl)
        mujoco.mj_step(model, data, nstep)
    else:
        run.reason = _failure(data, qpos, plan.ticks * period)
        if not run.reason:
            x, y, _ = core_pose(qpos)
            run.sample(plan.ticks * period, x, y)
    return run.result()


def run_closed_loop_batch(
    model: mujoco.MjModel,
    *,
    outputs: Sequence[np.ndarray],
    sides: np.ndarray,
    protocol: Protocol,
    plan: _Schedule,
    nthread: int = 0,
    latency_ticks: int = 0,
) -> list[EvaluationResult]:
    """Many runs of one model at once with ``mujoco.batch`` (threads inside MuJoCo).

    Bit for bit the same results as :func:`run_closed_loop` per run: the batch steps one
    MjData per simulation exactly as ``mj_step`` does, and the task logic is the same code.
    """
    from mujoco import batch as mjbatch

    n = len(outputs)
    sims = mjbatch.Batch(model, nsim=n, nthread=nthread)
    sims.reset()
    qpos = sims.bind("qpos")
    ctrl = sims.bind("ctrl")
    time_s = sims.bind("time")
    runs = [
        _Navigation(o, sides, protocol, plan, (float(qpos[i, 0]), float(qpos[i, 1]))) for i, o in enumerate(outputs)
    ]
    active = list(range(n))
    period = plan.control_period_s
    delays = [_Latency(latency_ticks, len(sides)) for _ in range(n)] if latency_ticks else None

    def check(i: int, expected_s: float) -> bool:
        runs[i].reason = _state_failure(qpos[i, :7], float(time_s[i]), expected_s)
        return not runs[i].reason

    for k in range(plan.ticks):
        sample = k % plan.ticks_per_sample == 0
        still = []
        for i in active:
            x, y, heading = core_pose(qpos[i])
            if sample:
                if not check(i, k * period):
                    continue
                runs[i].sample(k * period, x, y)
            targets, _ = runs[i].joint_targets(k, x, y, heading)
            ctrl[i] = targets if delays is None else delays[i].push(targets)
            still.append(i)
        active = still
        if not active:
            break
        ids = np.asarray(active, dtype=np.int32) if len(active) < n else None
        try:
            sims.step(ids, nstep=plan.steps_per_tick)
        except mjbatch.SimulationError:
            for i in active:
                if sims.status[i] != 0:
                    runs[i].reason = f"MuJoCo error: {sims.error(i)}"
            active = [i for i in active if not runs[i].reason]
    for i in active:
        if check(i, plan.ticks * period):
            x, y, _ = core_pose(qpos[i])
            runs[i].sample(plan.ticks * period, x, y)
    return [run.result() for run in runs]


def _hinge_sides(body: Body) -> np.ndarray:
    return np.asarray(joint_sides([h.position[1] for h in body.hinges]), dtype=np.int64)


class BodyEvaluator:
    """Evaluates many brains on one body: the model is compiled once, the data reused.

    This is what one RevDE run needs (280 brains on one body). Not thread-safe: one instance
    per thread or process.

    Args:
        body: the placed body.
        terrain: the ground.
        protocol: duration and targets.
        physics: settings; None = :class:`PhysicsSettings` defaults.
    """

    def __init__(
        self,
        body: Body,
        *,
        terrain: Terrain = FLAT,
        protocol: Protocol = SIM_PROTOCOL,
        physics: PhysicsSettings | None = None,
    ):
        self.body = body
        self.terrain = terrain
        self.protocol = protocol
        self.physics = (physics or PhysicsSettings()).for_terrain(terrain.kind)
        self.model = build_model(body, terrain=terrain, physics=self.physics)
        self.data = mujoco.MjData(self.model)
        self.sides = _hinge_sides(body)

    def evaluate(
        self, brain: BrainParameters, *, control_hz: float = DEFAULT_CONTROL_HZ, on_tick: TickHook | None = None
    ) -> EvaluationResult:
        """Evaluate one brain from the spawn pose.

        Raises:
            ValueError: when the brain does not fit the body, or the protocol's duration,
                control period and sampling do not divide into whole ticks and steps.
        """
        plan, (outputs,) = self._plan_and_outputs([brain], control_hz)
        mujoco.mj_resetData(self.model, self.data)
        return run_closed_loop(
            self.model,
            self.data,
            outputs=outputs,
            sides=self.sides,
            protocol=self.protocol,
            plan=plan,
            on_tick=on_tick,
            latency_ticks=self.physics.latency_ticks,
        )

    def _plan_and_outputs(self, brains: Sequence[BrainParameters], control_hz: float):
        """The tick schedule and each brain's CPG outputs; a brain with the wrong number of hinge
        weights for this body is refused before any work."""
        for brain in brains:
            if len(brain.hinge_weights) != len(self.sides):
                raise ValueError(
                    f"brain: expected {len(self.sides)} hinge weights for this body, got {len(brain.hinge_weights)}"
                )
        plan = schedule(self.protocol, control_hz=control_hz, timestep_s=self.physics.timestep_s)
        return plan, [cpg_outputs(brain, control_hz=control_hz, ticks=plan.ticks) for brain in brains]

    def evaluate_many(
        self, brains: Sequence[BrainParameters], *, control_hz: float = DEFAULT_CONTROL_HZ, nthread: int = 0
    ) -> list[EvaluationResult]:
        """Evaluate many brains at once on ``nthread`` threads (0: all cores) with
        ``mujoco.batch``; the same results as :meth:`evaluate` one by one, bit for bit."""
        plan, outputs = self._plan_and_outputs(brains, control_hz)
        if not outputs:
            return []
        return run_closed_loop_batch(
            self.model,
            outputs=outputs,
            sides=self.sides,
            protocol=self.protocol,
            plan=plan,
            nthread=nthread,
            latency_ticks=self.physics.latency_ticks,
        )


def evaluate(
    robot: Robot,
    *,
    terrain: Terrain = FLAT,
    protocol: Protocol = SIM_PROTOCOL,
    physics: PhysicsSettings | None = None,
) -> EvaluationResult:
    """Evaluate one robot (body, brain, control rate) on a terrain under a protocol."""
    evaluator = BodyEvaluator(robot.body, terrain=terrain, protocol=protocol, physics=physics)
    return evaluator.evaluate(robot.brain, control_hz=robot.control_hz)


class Simulation:
    """Low-level stepping of one robot, for the firmware's simulated plant and the tracking twin.

    The caller decides the joint targets (``set_joint_targets``) and advances time
    (``advance``); nothing here runs a controller. ``spec_hook(spec)`` may add cameras, lights
    or textures before the model is compiled. After :meth:`reset` and each :meth:`advance`,
    ``data`` is fully computed (``mj_forward``), ready to render or read.

    Args:
        robot_or_body: a :class:`shared_cpg.Robot` or a :class:`shared_cpg.Body`.
        terrain: the ground.
        physics: settings; None = defaults.
        targets: (x, y) of red visual-only target cubes.
        spec_hook: edits the :class:`mujoco.MjSpec` before compiling.
    """

    def __init__(
        self,
        robot_or_body: Robot | Body,
        *,
        terrain: Terrain = FLAT,
        physics: PhysicsSettings | None = None,
        targets: Sequence[Sequence[float]] = (),
        spec_hook: Callable[[mujoco.MjSpec], None] | None = None,
    ):
        self.robot = robot_or_body if isinstance(robot_or_body, Robot) else None
        self.body = robot_or_body.body if isinstance(robot_or_body, Robot) else robot_or_body
        self.terrain = terrain
        self.physics = (physics or PhysicsSettings()).for_terrain(terrain.kind)
        self.targets = _targets_tuple(targets)
        self.spec = build_spec(self.body, terrain=terrain, physics=self.physics, targets=self.targets)
        if spec_hook is not None:
            spec_hook(self.spec)
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        self.n_joints = len(self.body.hinges)
        self._core_id = self.model.body("core").id
        has_root = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, "root") >= 0
        self._root_qpos = int(self.model.jnt_qposadr[self.model.joint("root").id]) if has_root else None
        mujoco.mj_forward(self.model, self.data)

    def reset(self) -> None:
        """Back to the spawn pose at t = 0, joints straight, targets zero."""
        mujoco.mj_resetData(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)

    @property
    def time_s(self) -> float:
        return float(self.data.time)

    def core_pose(self) -> tuple[float, float, float]:
        """(x, y, heading_rad) of the core; heading is the yaw of its x axis from world +x."""
        if self._root_qpos is not None:
            return core_pose(self.data.qpos[self._root_qpos : self._root_qpos + 7])
        xmat = self.data.xmat[self._core_id]  # a spec_hook removed the free joint: read the frame
        xpos = self.data.xpos[self._core_id]
        return float(xpos[0]), float(xpos[1]), math.atan2(float(xmat[3]), float(xmat[0]))

    def set_joint_targets(self, targets_rad: Sequence[float]) -> None:
        """Servo position targets (rad, hinge order), clipped to the servo range +-1.047."""
        if len(targets_rad) != self.n_joints:
            raise ValueError(f"joint targets: expected {self.n_joints} angles, got {len(targets_rad)}")
        self.data.ctrl[:] = np.clip(np.asarray(targets_rad, dtype=np.float64), -JOINT_RANGE_RAD, JOINT_RANGE_RAD)

    def advance(self, duration_s: float) -> None:
        """Step the physics by ``duration_s`` (rounded to whole timesteps)."""
        nstep = round(duration_s / self.model.opt.timestep)
        if nstep > 0:
            mujoco.mj_step(self.model, self.data, nstep)
        mujoco.mj_forward(self.model, self.data)

    def unstable(self) -> str:
        """Why the simulation has failed (see the module docstring), or ``""``."""
        if reason := _warning_failure(self.data):
            return reason
        if not np.isfinite(self.data.qpos).all():
            return "non-finite state"
        return _position_failure(*(float(v) for v in self.data.xpos[self._core_id]))

"""Software in the loop: the firmware's unchanged control loop against the MuJoCo simulation.

``python -m firmware_pi.run robot.json --plant sim`` runs exactly the code the robot runs, with
only the world swapped at its lowest boundaries:

* **Servos.** The loop writes pulses through the real Adafruit PCA9685 driver into the
  register-level fake chip (:mod:`firmware_pi.fake_bus`). Before every stretch of physics the
  plant decodes each channel's pulse back to a joint target with the inverse of the hardware
  file's calibration (so clamping, slew limiting and the 4.9 us PWM step all act, as on the
  robot) and hands it to the simulated servos (:class:`sim.physics.evaluator.Simulation`). A channel that
  is off keeps its last target.
* **Camera.** A camera is added to the simulated core (front top edge, looking along the body's
  +x, the hardware file's resolution and horizontal field of view) through ``spec_hook``. Frames
  are rendered offscreen at the camera's frame rate *in simulated time* and handed to the
  firmware's own camera thread and red-target detector. The plant waits until the thread has
  processed each frame, so a run is deterministic. As on the floor, only the current target's
  red cube is shown: when a 5 Hz sample comes within r of it, it is removed and the next appears.
  Without a GL backend (``MUJOCO_GL=egl|osmesa``) the run goes on without camera steering, and
  says so.
* **Time.** The loop's clock is the simulation's: sleeping until a deadline steps the physics to
  it, so the loop runs as fast as the machine allows and its timing figures are those of the
  simulated schedule (lateness 0).

The core's trajectory is sampled at the protocol's 5 Hz and scored with
:func:`shared_cpg.point_navigation_fitness` on :data:`shared_cpg.PHYSICAL_TARGETS`, next to
:func:`sim.physics.evaluator.evaluate` of the same robot under ``PHYSICAL_PROTOCOL`` (what
``python -m sim.evaluate --protocol physical`` reports), whose steering uses the true pose
instead of a camera. This is the only module of :mod:`firmware_pi` that imports MuJoCo or
:mod:`sim`, and only ``--plant sim`` imports it.
"""

from __future__ import annotations

import collections
import math
import queue
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mcap_log import NullLog
from shared_cpg import Robot, point_navigation_fitness
from shared_cpg.files import atomic_path
from shared_cpg.fitness import REACH_RADIUS_M
from shared_cpg.protocol import PHYSICAL_PROTOCOL

from .fake_bus import fake_servo_hat
from .hardware import Hardware, check_robot_mapping
from .servos import angle_for_pulse

CAMERA_NAME = "pi_camera"
#: Camera mount on the core, in the core body's frame (m): front top edge, looking forward.
CAMERA_POS_M = (0.040, 0.0, 0.036)


def physics_settings(path: str | Path):
    """The simulator settings of a physics file (``--physics``; ``sim.physics.robot_physics``).

    Raises:
        sim.physics.robot_physics.PhysicsFileError: a file that cannot be used (one line).
    """
    from sim.physics.robot_physics import load_physics, settings_with

    return settings_with(load_physics(path).parameters)


class RenderedFrames:
    """A frame source fed by the plant; :meth:`push` returns once the previous frame is processed.

    The firmware's camera thread calls :meth:`read` when it is ready for the next frame; the
    plant's :meth:`push` hands one over and waits until the thread is back in :meth:`read` (it has
    run the detector and published the detection), which keeps simulated runs deterministic.
    """

    close_unblocks = True  # CameraSteering.stop closes it first to end a waiting read()

    def __init__(self, *, timeout_s: float = 5.0):
        self.timeout_s = timeout_s
        self._frames: queue.Queue = queue.Queue(maxsize=1)
        self._ready = threading.Event()
        self._closed = threading.Event()
        self.pushed = 0

    def read(self) -> np.ndarray | None:
        self._ready.set()
        while not self._closed.is_set():
            try:
                frame = self._frames.get(timeout=0.05)
            except queue.Empty:
                continue
            self._ready.clear()
            return frame
        return None

    def push(self, frame: np.ndarray) -> bool:
        """Hand over a frame; False if no camera thread took it within ``timeout_s``."""
        if not self._ready.wait(self.timeout_s):
            return False
        self._ready.clear()
        self._frames.put(frame)
        self.pushed += 1
        # back in read() = done with this frame
        deadline = self.timeout_s
        while not self._ready.wait(0.05):
            deadline -= 0.05
            if deadline <= 0 or self._closed.is_set():
                return False
        return True

    def close(self) -> None:
        self._closed.set()


class SimClock:
    """The loop's clock in simulated time: sleeping until ``t`` steps the physics to ``t``."""

    def __init__(self, plant: SimPlant, *, epoch0_ns: int):
        self.plant = plant
        self._epoch0_ns = epoch0_ns

    def now(self) -> float:
        return round(self.plant.time_s, 9)  # whole timesteps: no -1e-15 s "lateness"

    def sleep_until(self, t_s: float, stop: threading.Event) -> None:
        if not stop.is_set():
            self.plant.advance_to(t_s)

    def epoch_ns(self, t_s: float) -> int:
        return self._epoch0_ns + round(t_s * 1e9)


class SimPlant:
    """The simulated robot behind the fake servo HAT and the simulated camera.

    Args:
        robot: the robot being run.
        hardware: its hardware file (calibration to decode pulses, camera settings).
        duration_s: the run length (trajectory samples stop there).
        terrain: "flat" or "rugged".
        seed: terrain seed.
        camera: render the on-board camera (False: no steering).
        compare: also evaluate the robot with ``sim.physics.evaluator.evaluate`` (physical protocol).
        targets: the targets in order (default: the physical protocol's, SPEC 9).
        plot_path: write a PNG of both paths here when the run ends.
        progress: receives human-readable notes.
        physics: the simulator's settings (``--physics FILE``: fitted friction, servos and
            latency); None = defaults. Its ``latency_ticks`` delays every decoded joint target by
            that many of the robot's control periods before the simulated servos see it.
    """

    def __init__(
        self,
        robot: Robot,
        hardware: Hardware,
        *,
        duration_s: float = PHYSICAL_PROTOCOL.duration_s,
        terrain: str = "flat",
        seed: int = 0,
        camera: bool = True,
        compare: bool = True,
        targets: Sequence[Sequence[float]] | None = None,
        plot_path: str | Path | None = None,
        progress: Callable[[str], None] | None = None,
        physics: Any = None,
    ):
        import dataclasses

        from sim.physics.render import NoGLBackend, choose_gl_backend

        choose_gl_backend()  # before mujoco is imported for the first time (sim.physics.evaluator does)
        from sim.physics.evaluator import PHYSICAL_PROTOCOL, Simulation
        from sim.physics.render import open_renderer
        from sim.physics.terrain import Terrain

        self.robot = robot
        self.hardware = hardware
        self.duration_s = duration_s
        self.compare = compare
        self.plot_path = plot_path
        self.reference_trajectory: list[tuple[float, ...]] = []
        self.say = progress or (lambda line: None)
        self.protocol = dataclasses.replace(
            PHYSICAL_PROTOCOL,
            duration_s=duration_s,
            targets=PHYSICAL_PROTOCOL.targets if targets is None else tuple(tuple(t) for t in targets),
        )
        self.is_physical_protocol = self.protocol == PHYSICAL_PROTOCOL
        self.targets = tuple(tuple(t) for t in self.protocol.targets)
        self.terrain = Terrain(terrain, seed)
        self.servos = check_robot_mapping(hardware, [h.id for h in robot.body.hinges])
        cam = hardware.camera
        self.physics = physics
        self.sim = Simulation(
            robot,
            terrain=self.terrain,
            physics=physics,
            targets=self.targets,
            spec_hook=self._add_camera if camera else None,
        )
        self.latency_s = (physics.latency_ticks if physics is not None else 0) / robot.control_hz
        self._pending: collections.deque[tuple[float, list[float]]] = collections.deque()
        self.timestep_s = float(self.sim.model.opt.timestep)
        self.clock = SimClock(self, epoch0_ns=time.time_ns())
        self.bus, self.chip = fake_servo_hat(address=hardware.i2c.address, clock=self.clock.now)
        self.joint_targets = [0.0] * len(self.servos)
        self.sample_period_s = 1.0 / self.protocol.sample_hz
        self.samples: list[tuple[float, float, float]] = []
        self.reached = 0
        self.unstable = ""
        self.log: Any = NullLog()  # the session's log, once attach_log gives it one
        self._at: Callable[[float], int] = lambda _t_s: 0
        self._next_sample_s = 0.0
        self.frame_period_s = 1.0 / cam.fps
        self._next_frame_s = 0.0
        self.frames_rendered = 0
        self.renderer = None
        self.frame_source: RenderedFrames | None = None
        self.camera_note = "camera off (--camera none)" if not camera else ""
        self._target_geoms = [self.sim.model.geom(f"target_{i + 1}").id for i in range(len(self.targets))]
        self._target_pos = [self.sim.model.geom_pos[g].copy() for g in self._target_geoms]
        if camera:
            try:
                self.renderer = open_renderer(self.sim.model, width=cam.width_px, height=cam.height_px)
                self.frame_source = RenderedFrames()
            except NoGLBackend as error:
                self.camera_note = f"{error}: --plant sim runs without camera steering"
                self.say(self.camera_note)
        self._show_current_target()
        self._sample()

    # -- model ---------------------------------------------------------------------------------
    def _add_camera(self, spec: Any) -> None:
        cam = self.hardware.camera
        hfov = math.radians(cam.hfov_deg)
        fovy_deg = math.degrees(2.0 * math.atan(math.tan(hfov / 2.0) * cam.height_px / cam.width_px))
        # the offscreen buffer must hold a whole frame (MuJoCo's default is 640 x 480)
        spec.visual.global_.offwidth = max(spec.visual.global_.offwidth, cam.width_px)
        spec.visual.global_.offheight = max(spec.visual.global_.offheight, cam.height_px)
        # MuJoCo cameras look along their -z with +y up: x -> body -y (image right), y -> body +z.
        spec.body("core").add_camera(
            name=CAMERA_NAME, pos=list(CAMERA_POS_M), xyaxes=[0, -1, 0, 0, 0, 1], fovy=fovy_deg
        )

    def _show_current_target(self) -> None:
        """Only the target being sought is on the floor (reached ones are taken away)."""
        model = self.sim.model
        for i, geom in enumerate(self._target_geoms):
            model.geom_pos[geom] = self._target_pos[i] if i == self.reached else (0.0, 0.0, -50.0)

    # -- time ----------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return self.sim.time_s

    def _apply_pulses(self) -> None:
        for k, servo in enumerate(self.servos):
            pulse = self.chip.pulse_us(servo.channel)
            if pulse is not None:
                self.joint_targets[k] = angle_for_pulse(servo, pulse)
        if not self.latency_s:
            self.sim.set_joint_targets(self.joint_targets)
            return
        # Latency: the servos act on what was commanded latency_s ago (straight before that).
        now = self.time_s
        self._pending.append((now, list(self.joint_targets)))
        due = now - self.latency_s + self.timestep_s / 2.0
        while len(self._pending) > 1 and self._pending[1][0] <= due:
            self._pending.popleft()
        first_t, first = self._pending[0]
        self.sim.set_joint_targets(first if first_t <= due else [0.0] * len(self.joint_targets))

    def _sample(self) -> None:
        t = self._next_sample_s
        self._next_sample_s += self.sample_period_s
        if t > self.duration_s + 1e-9 or self.unstable:
            return
        self.unstable = self.sim.unstable()
        if self.unstable:
            self.say(f"simulation unstable at t = {t:.1f} s: {self.unstable}")
            return
        x, y, heading = self.sim.core_pose()
        self.samples.append((t, x, y))
        if self.reached < len(self.targets):
            tx, ty = self.targets[self.reached]
            if math.hypot(x - tx, y - ty) <= REACH_RADIUS_M:
                self.reached += 1
                self.say(f"t {t:5.1f} s  target {self.reached} reached")
                self._show_current_target()
        self.log.pose("/sim/core_pose", time_ns=self._at(t), x=x, y=y, yaw_rad=heading)

    def _frame(self) -> None:
        self._next_frame_s += self.frame_period_s
        if self.renderer is None or self.frame_source is None:
            return
        self.renderer.update_scene(self.sim.data, camera=CAMERA_NAME)
        rgb = self.renderer.render()
        self.frames_rendered += 1
        if not self.frame_source.push(np.ascontiguousarray(rgb[:, :, ::-1])):
            self.camera_note = "the camera thread took no frames: camera steering off"
            self.say(self.camera_note)
            self.frame_source = None

    def advance_to(self, t_s: float) -> None:
        """Step the physics to ``t_s``, sampling the trajectory and rendering frames on the way."""
        half = self.timestep_s / 2.0
        while True:
            now = self.time_s
            if now >= self._next_sample_s - half:
                self._sample()
                continue
            if now >= self._next_frame_s - half:
                self._frame()
                continue
            if now >= t_s - half:
                return
            stop_at = min(t_s, self._next_sample_s, self._next_frame_s)
            self._apply_pulses()
            nstep = max(1, round((stop_at - now) / self.timestep_s))
            self.sim.advance(nstep * self.timestep_s)

    # -- run hooks -----------------------------------------------------------------------------
    def attach_log(self, log: Any, at: Callable[[float], int]) -> None:
        self.log, self._at = log, at
        for t, x, y in self.samples:  # the spawn sample was taken before the log existed
            log.pose("/sim/core_pose", time_ns=at(t), x=x, y=y, yaw_rad=self.sim.core_pose()[2])

    def summary(self) -> dict[str, Any]:
        """Score the run (physical protocol) and compare with ``sim.physics.evaluator.evaluate``."""
        score = point_navigation_fitness(self.samples, self.targets) if self.samples else None
        result: dict[str, Any] = {
            "terrain": self.terrain.kind,
            "seed": self.terrain.seed,
            "samples": len(self.samples),
            "frames_rendered": self.frames_rendered,
            "camera": self.camera_note or "rendered",
            "unstable": self.unstable,
            "trajectory": [list(s) for s in self.samples],
        }
        lines = []
        if score is not None:
            result.update(fitness=score.fitness, targets_reached=score.targets_reached, path_length_m=score.path_length)
            lines.append(
                f"software in the loop ({self.terrain.kind}, camera steering): fitness {score.fitness:.3f}, "
                f"{score.targets_reached} targets, path {score.path_length:.2f} m"
            )
        if self.unstable:
            lines.append(f"simulation unstable: {self.unstable}")
        if self.camera_note:
            lines.append(self.camera_note)
        if self.compare:
            from sim.physics.evaluator import evaluate

            label = (
                "sim.evaluate --protocol physical"
                if self.is_physical_protocol
                else f"sim.evaluate (physical protocol, {self.protocol.duration_s:g} s)"
            )
            t0 = time.perf_counter()
            try:
                reference = evaluate(self.robot, terrain=self.terrain, protocol=self.protocol, physics=self.physics)
            except ValueError as error:  # a duration that is not whole ticks and samples
                lines.append(f"{label}: not compared ({error})")
            else:
                self.reference_trajectory = [tuple(s) for s in reference.trajectory]
                result.update(
                    reference_wall_s=time.perf_counter() - t0,
                    reference_fitness=reference.fitness,
                    reference_targets_reached=reference.targets_reached,
                    reference_path_length_m=reference.path_length,
                )
                lines.append(
                    f"{label} (pose steering): fitness {reference.fitness:.3f}, "
                    f"{reference.targets_reached} targets, path {reference.path_length:.2f} m"
                )
        result["lines"] = lines
        if self.plot_path is not None:
            self.plot(self.plot_path, result)
            lines.append(f"plot {self.plot_path}")
        return result

    def plot(self, path: str | Path, summary: dict[str, Any]) -> None:
        """A PNG of the run's path (camera steering) beside the reference evaluation's (pose
        steering), with the start, the targets and their reach circles; written atomically."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5.5, 5.0), dpi=110)
        start = plt.Circle((0.0, 0.0), 0.02, color="0.5")
        ax.add_patch(start)
        for i, (tx, ty) in enumerate(self.targets):
            ax.add_patch(plt.Circle((tx, ty), REACH_RADIUS_M, color="tab:red", alpha=0.25))
            ax.annotate(f"P{i + 1}", (tx, ty), ha="center", va="center", color="tab:red")
        if self.reference_trajectory:
            ref = np.asarray(self.reference_trajectory)
            label = f"sim.evaluate, pose steering ({summary.get('reference_fitness', float('nan')):.3f})"
            ax.plot(ref[:, 1], ref[:, 2], "--", color="tab:blue", label=label)
        if self.samples:
            sil = np.asarray(self.samples)
            label = f"firmware in the loop, camera steering ({summary.get('fitness', float('nan')):.3f})"
            ax.plot(sil[:, 1], sil[:, 2], "-", color="tab:purple", label=label)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.set_xlabel("x (m, start heading)")
        ax.set_ylabel("y (m, to the left)")
        ax.set_title(f"{self.robot.id}: {self.terrain.kind}, {self.protocol.duration_s:g} s, physical targets")
        ax.legend(loc="best", fontsize=7)
        try:
            with atomic_path(path) as tmp:
                fig.savefig(tmp, format="png", bbox_inches="tight")
        finally:
            plt.close(fig)

    def close(self) -> None:
        if self.frame_source is not None:
            self.frame_source.close()
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None

"""Offscreen rendering of an evaluation to an MP4 video.

MuJoCo renders offscreen through EGL or OSMesa, chosen by the ``MUJOCO_GL`` environment
variable *when mujoco is first imported*. :func:`choose_gl_backend` sets it (OSMesa if its
library is present, which works on any machine, else EGL; set ``MUJOCO_GL=egl`` yourself to
render on a GPU) unless the user already did; a command-line tool calls it
before importing anything that imports mujoco. Without a usable backend :func:`open_renderer`
raises :class:`NoGLBackend` with one line saying what to install, and callers carry on without
pictures.

The video is the evaluation itself: :func:`render_evaluation` runs the same closed loop as
:class:`sim.physics.evaluator.BodyEvaluator` (the red target cubes are visual only and change nothing)
and grabs one frame per control tick from a camera that follows the core. Frames go to
``ffmpeg`` (H.264, plays in browsers) when it is installed, else to OpenCV's MPEG-4 writer; the
file is written under a temporary name and renamed when complete.
"""

from __future__ import annotations

import ctypes.util
import os
import shutil
import subprocess
from pathlib import Path

from shared_cpg.files import publish, temporary_sibling

NO_GL_MESSAGE = "no offscreen GL backend (set MUJOCO_GL=egl or install libosmesa6)"


class NoGLBackend(RuntimeError):
    """Offscreen rendering is not possible on this machine."""


def choose_gl_backend() -> str | None:
    """Set ``MUJOCO_GL`` to ``osmesa`` or ``egl`` if unset and a library exists; return it.

    Only effective before mujoco is imported for the first time.
    """
    current = os.environ.get("MUJOCO_GL")
    if current:
        return current
    # OSMesa first: a libEGL without a usable device (common on servers) fails only at render time.
    for backend, library in (("osmesa", "OSMesa"), ("egl", "EGL")):
        if ctypes.util.find_library(library):
            os.environ["MUJOCO_GL"] = backend
            return backend
    return None


def open_renderer(model, *, width: int, height: int):
    """A :class:`mujoco.Renderer`, or :class:`NoGLBackend` with a one-line reason."""
    import mujoco

    if os.environ.get("MUJOCO_GL", "").lower() not in ("egl", "osmesa"):
        raise NoGLBackend(NO_GL_MESSAGE)
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as error:  # the backends raise ImportError, RuntimeError or mujoco.FatalError
        raise NoGLBackend(f"{NO_GL_MESSAGE}: {error.__class__.__name__}: {error}") from None


class VideoWriter:
    """Writes RGB frames to ``path`` atomically (ffmpeg H.264, else OpenCV MPEG-4)."""

    def __init__(self, path: str | Path, *, fps: float, width: int, height: int):
        self.path = Path(path)
        self.tmp = temporary_sibling(self.path.with_suffix(self.path.suffix or ".mp4"))
        self.width, self.height = width, height
        self._ffmpeg = None
        self._cv = None
        ffmpeg = shutil.which("ffmpeg")
        if ffmpeg:
            self._ffmpeg = subprocess.Popen(
                [ffmpeg, "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{width}x{height}",
                 "-r", f"{fps:g}", "-i", "-", "-c:v", "libx264", "-pix_fmt", "yuv420p", "-preset", "veryfast",
                 "-f", "mp4", str(self.tmp)],
                stdin=subprocess.PIPE,
                stderr=subprocess.PIPE,
            )  # fmt: skip
        else:
            import cv2

            self._cv = cv2.VideoWriter(str(self.tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
            if not self._cv.isOpened():
                raise OSError(f"{self.path}: cannot open a video writer (OpenCV mp4v)")

    def write(self, rgb) -> None:
        if self._ffmpeg is not None:
            try:
                self._ffmpeg.stdin.write(rgb.tobytes())
            except BrokenPipeError:
                raise OSError(f"{self.path}: ffmpeg stopped ({self._ffmpeg_error()})") from None
        else:
            self._cv.write(rgb[:, :, ::-1])

    def _ffmpeg_error(self) -> str:
        self._ffmpeg.wait()
        lines = self._ffmpeg.stderr.read().decode(errors="replace").strip().splitlines()
        return lines[-1] if lines else f"exit code {self._ffmpeg.returncode}"

    def close(self, *, keep: bool = True) -> None:
        if self._ffmpeg is not None:
            try:
                self._ffmpeg.stdin.close()
            except BrokenPipeError:
                pass
            ok = self._ffmpeg.wait() == 0
        else:
            self._cv.release()
            ok = True
        if keep and ok:
            publish(self.tmp, self.path)
        else:
            self.tmp.unlink(missing_ok=True)
            if keep:
                raise OSError(f"{self.path}: ffmpeg failed to encode the video ({self._ffmpeg_error()})")


def render_evaluation(
    robot,
    path: str | Path,
    *,
    terrain,
    protocol,
    physics=None,
    width: int = 640,
    height: int = 360,
    overlay: bool = True,
):
    """Evaluate ``robot`` and record the run to ``path``; returns the EvaluationResult.

    Raises:
        NoGLBackend: when offscreen rendering is impossible (nothing is written).
    """
    import cv2
    import mujoco

    from sim.physics.evaluator import _hinge_sides, cpg_outputs, run_closed_loop, schedule
    from sim.physics.model import PhysicsSettings, build_model

    physics = (physics or PhysicsSettings()).for_terrain(terrain.kind)
    model = build_model(robot.body, terrain=terrain, physics=physics, targets=protocol.targets)
    model.vis.global_.offwidth = max(width, model.vis.global_.offwidth)
    model.vis.global_.offheight = max(height, model.vis.global_.offheight)
    data = mujoco.MjData(model)
    renderer = open_renderer(model, width=width, height=height)
    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0  # 5x faster in software GL
    plan = schedule(protocol, control_hz=robot.control_hz, timestep_s=physics.timestep_s)
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    camera.trackbodyid = model.body("core").id
    camera.distance, camera.elevation, camera.azimuth = 1.6, -35.0, 120.0
    writer = VideoWriter(path, fps=robot.control_hz, width=width, height=height)

    def frame(k: int, theta, ctrl) -> None:
        mujoco.mj_forward(model, data)
        renderer.update_scene(data, camera=camera)
        rgb = renderer.render()
        if overlay:
            rgb = rgb.copy()
            text = f"t = {k * plan.control_period_s:5.2f} s" + ("" if theta is None else f"   theta = {theta:+.2f} rad")
            cv2.putText(rgb, text, (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
        writer.write(rgb)

    mujoco.mj_resetData(model, data)
    try:
        outputs = cpg_outputs(robot.brain, control_hz=robot.control_hz, ticks=plan.ticks)
        result = run_closed_loop(
            model,
            data,
            outputs=outputs,
            sides=_hinge_sides(robot.body),
            protocol=protocol,
            plan=plan,
            on_tick=frame,
            latency_ticks=physics.latency_ticks,
        )
    except BaseException:
        writer.close(keep=False)
        renderer.close()
        raise
    writer.close()
    renderer.close()
    return result

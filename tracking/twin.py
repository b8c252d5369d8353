"""A digital twin of the tracking arena: overhead videos with known ground truth.

The twin renders what the overhead camera would see, with its own pinhole + distortion camera
(OpenCV's model) so every pixel's ground truth is exact:

* a 3 x 2 m floor (procedural texture, darker surround) with tag36h11 tags at known places;
* the robot's core seen from above: a white label carrying the robot's tag, flat at a fixed
  height above the floor, following a trajectory of core poses (from the MuJoCo simulation of
  the robot, :func:`simulated_poses`, or any scripted path); a simulated robot's other modules
  are drawn as flat silhouettes of their boxes (servos black, printed parts light);
* lens distortion, uneven light (vignetting and a gradient), optical blur and sensor noise, and
  an optional occluder that hides the robot for chosen frames.

Each output pixel is integrated over its area (supersampled, box-averaged): for every sample the
distorted pixel is undistorted into a ray (OpenCV, iterated to convergence), the ray is cut with
the plane of the floor or of the tag, and the plane's texture is read there. The floor is
rendered once; per frame only the small region around the robot is. Rendering knows nothing of
the tracker: ground truth is the pose that drew the frame.

``python -m tracking.twin --robot robot.json --out DIR`` writes ``video.mp4`` (or ``.avi``),
``ground_truth.csv``, ``camera.json`` (the twin's true intrinsics) and ``floor_layout.json``.
"""

from __future__ import annotations

import csv
import math
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from shared_cpg import Robot
    from sim.terrain import Terrain

from shared_cpg.cli import OneLineParser
from shared_cpg.files import atomic_path, write_bytes_atomic
from shared_cpg.terrains import TERRAIN_KINDS
from shared_cpg.tracked_run import SAMPLE_HZ  # the scorer samples here: targets count at these instants
from tracking.calibration_files import (
    CameraCalibration,
    FloorLayout,
    FloorTag,
    save_camera,
    save_layout,
)

TAG_DICTIONARY = cv2.aruco.DICT_APRILTAG_36h11
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 30, 1e-11)

#: Grey levels of the printed tags and the robot's label.
BLACK = 25.0
WHITE = 230.0
#: Grey level of the room's floor around the mat.
SURROUND = 95.0


@dataclass(frozen=True)
class Pose:
    """The robot core's floor pose at time ``t_s``: centre (m) and heading of its +x (rad).

    ``modules`` optionally carries the robot's other parts to draw: (grey level, 8 box corners
    (x, y, z) in the same frame as the pose) per box.
    """

    t_s: float
    x_m: float
    y_m: float
    heading_rad: float
    modules: tuple[tuple[float, tuple[tuple[float, float, float], ...]], ...] = field(
        default=(), compare=False, repr=False
    )

    def at(self, t_s: float) -> Pose:
        """The same pose at another time."""
        return replace(self, t_s=t_s)


#: Grey levels of the drawn modules: black servos, light printed parts.
SERVO_GREY = 45.0
PRINTED_GREY = 185.0
_BOX_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)


@dataclass(frozen=True)
class Arena:
    """What the overhead camera looks at and how it looks.

    Attributes:
        camera: the camera's true intrinsics and distortion.
        rvec, tvec: the camera's true pose, floor -> camera.
        layout: the floor tags.
        floor_size_m: (x, y) extent of the floor mat, centred on the floor origin.
        robot_tag_id: id of the tag on the robot's core.
        robot_tag_size_m: edge of that tag's black square.
        robot_tag_height_m: height of the tag's face above the floor (core height, label on top).
        label_size_m: edge of the white label (the core's top face) around the tag.
    """

    camera: CameraCalibration
    rvec: tuple[float, float, float]
    tvec: tuple[float, float, float]
    layout: FloorLayout
    floor_size_m: tuple[float, float] = (3.0, 2.0)
    robot_tag_id: int = 0
    robot_tag_size_m: float = 0.072
    robot_tag_height_m: float = 0.0603
    label_size_m: float = 0.089


@dataclass(frozen=True)
class Imaging:
    """The imperfections added to every frame; ``seed`` drives the noise."""

    noise_sigma: float = 2.5
    blur_sigma_px: float = 0.7
    vignetting: float = 0.3
    light_gradient: float = 0.25
    seed: int = 0


def default_layout() -> FloorLayout:
    """Eight 0.12 m tags around the edge of the 3 x 2 m floor (ids 1-8), one turned by 90 deg."""
    places = [
        (-1.35, 0.85),
        (0.0, 0.85),
        (1.35, 0.85),
        (1.35, 0.0),
        (1.35, -0.85),
        (0.0, -0.85),
        (-1.35, -0.85),
        (-1.35, 0.0),
    ]
    tags = tuple(FloorTag(i + 1, x, y, math.pi / 2 if i == 3 else 0.0) for i, (x, y) in enumerate(places))
    return FloorLayout(tags, 0.12)


def default_arena(*, image_size: tuple[int, int] = (1280, 720), layout: FloorLayout | None = None) -> Arena:
    """A camera 2 m over the centre of a 3 x 2 m floor, slightly tilted, with a barrel-distorting lens.

    The focal length scales with the image width so that the whole floor fits at any resolution.
    """
    w, h = image_size
    scale = w / 1280.0
    K = ((680.0 * scale, 0.0, w / 2 + 3.5 * scale), (0.0, 682.0 * scale, h / 2 - 2.8 * scale), (0.0, 0.0, 1.0))
    camera = CameraCalibration(image_size=(w, h), camera_matrix=K, distortion=(-0.12, 0.035, 0.0008, -0.0005, -0.004))
    looking_down = np.diag([1.0, -1.0, -1.0])  # camera x = floor x, camera y = floor -y, optical axis down
    tilt = cv2.Rodrigues(np.array([0.02, -0.015, 0.01]))[0]
    R = tilt @ looking_down
    centre = np.array([0.04, -0.03, 2.0])
    tvec = -R @ centre
    rvec = cv2.Rodrigues(R)[0].ravel()
    return Arena(camera, tuple(rvec), tuple(tvec), layout or default_layout())  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------- rendering


def tag_image(tag_id: int, *, cell_px: int) -> np.ndarray:
    """The tag's black square and data (8 x 8 cells, no white margin) as float grey levels."""
    dictionary = cv2.aruco.getPredefinedDictionary(TAG_DICTIONARY)
    marker = cv2.aruco.generateImageMarker(dictionary, tag_id, 8 * cell_px, borderBits=1)
    return np.where(marker > 127, WHITE, BLACK).astype(np.float32)


def _pixel_rays(camera: CameraCalibration, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Normalised undistorted rays (..., 2) of distorted pixel coordinates."""
    pts = np.stack([u.ravel(), v.ravel()], axis=-1).astype(np.float64).reshape(-1, 1, 2)
    rays = cv2.undistortPoints(pts, camera.K, camera.dist, criteria=_UNDISTORT_CRITERIA)
    return rays.reshape(*u.shape, 2)


def _supersample_grid(x0: int, y0: int, w: int, h: int, ss: int) -> tuple[np.ndarray, np.ndarray]:
    """Sample positions covering pixels [x0, x0 + w) x [y0, y0 + h), ss x ss per pixel."""
    us = x0 - 0.5 + (np.arange(w * ss) + 0.5) / ss
    vs = y0 - 0.5 + (np.arange(h * ss) + 0.5) / ss
    return np.meshgrid(us, vs)


def _cut_plane(rays: np.ndarray, R: np.ndarray, t: np.ndarray, height_m: float) -> np.ndarray:
    """Where the rays (in the camera of pose X_cam = R X + t) meet the plane z = height (..., 2)."""
    centre = -R.T @ t
    d = np.concatenate([rays, np.ones((*rays.shape[:-1], 1))], axis=-1) @ R  # R^T d, row-wise
    s = (height_m - centre[2]) / d[..., 2]
    return centre[:2] + s[..., None] * d[..., :2]


def _sample(texture: np.ndarray, col: np.ndarray, row: np.ndarray, *, border: float = 0.0) -> np.ndarray:
    return cv2.remap(
        texture,
        col.astype(np.float32),
        row.astype(np.float32),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=border,
    )


def _box_down(image: np.ndarray, ss: int) -> np.ndarray:
    if ss == 1:
        return image
    h, w = image.shape[:2]
    return cv2.resize(image, (w // ss, h // ss), interpolation=cv2.INTER_AREA)


@dataclass
class _FloorTexture:
    image: np.ndarray
    x0_m: float
    y1_m: float
    res_m: float

    def lookup(self, xy: np.ndarray) -> np.ndarray:
        col = (xy[..., 0] - self.x0_m) / self.res_m - 0.5
        row = (self.y1_m - xy[..., 1]) / self.res_m - 0.5
        return _sample(self.image, col, row, border=SURROUND)


def floor_texture(arena: Arena, *, res_m: float = 0.001, seed: int = 0) -> _FloorTexture:
    """The floor mat with its tags, 1 mm per texel, tag edges on texel boundaries."""
    rng = np.random.default_rng(seed)
    margin = 0.6
    fx, fy = arena.floor_size_m
    x0, y1 = -fx / 2 - margin, fy / 2 + margin
    w, h = round((fx + 2 * margin) / res_m), round((fy + 2 * margin) / res_m)
    coarse = 10  # the mottle is smooth: compute it every 10 texels and interpolate
    xs = x0 + (np.arange(w // coarse + 1) * coarse + 0.5) * res_m
    ys = y1 - (np.arange(h // coarse + 1) * coarse + 0.5) * res_m
    X, Y = np.meshgrid(xs, ys)
    mottle = np.full(X.shape, 150.0)
    for _ in range(6):  # a low-frequency mottle, like a worn mat
        k = rng.uniform(1.0, 6.0, size=2) * rng.choice([-1, 1], size=2)
        mottle += rng.uniform(2.0, 5.0) * np.sin(k[0] * X + k[1] * Y + rng.uniform(0, 2 * np.pi))
    image = cv2.resize(
        mottle.astype(np.float32), (X.shape[1] * coarse, X.shape[0] * coarse), interpolation=cv2.INTER_LINEAR
    )[:h, :w]
    fx_px, fy_px = round(fx / res_m), round(fy / res_m)
    outside = np.full((h, w), True)
    c0, r0 = round(margin / res_m), round(margin / res_m)
    outside[r0 : r0 + fy_px, c0 : c0 + fx_px] = False
    image = np.where(outside, np.float32(SURROUND), image)
    cells = round(arena.layout.tag_size_m / 8 / res_m)
    if abs(cells * 8 * res_m - arena.layout.tag_size_m) > 1e-9:
        raise ValueError(
            f"floor tag size {arena.layout.tag_size_m} m is not a whole number of {res_m} m texels per cell"
        )
    for tag in arena.layout.tags:
        quarter_turns = round(tag.yaw_rad / (math.pi / 2))
        if abs(quarter_turns * math.pi / 2 - tag.yaw_rad) > 1e-9:
            raise ValueError(
                f"the twin draws floor tags at multiples of 90 degrees, tag {tag.id} has yaw {tag.yaw_rad}"
            )
        patch = np.full((10 * cells, 10 * cells), WHITE, dtype=np.float32)  # one white cell all round
        patch[cells:-cells, cells:-cells] = tag_image(tag.id, cell_px=cells)
        patch = np.rot90(patch, quarter_turns)  # counter-clockwise on screen = counter-clockwise on the floor
        c0 = round((tag.x_m - x0) / res_m) - 5 * cells
        r0 = round((y1 - tag.y_m) / res_m) - 5 * cells
        image[r0 : r0 + 10 * cells, c0 : c0 + 10 * cells] = patch
    return _FloorTexture(image, x0, y1, res_m)


def label_texture(arena: Arena, *, res_m: float = 0.0005) -> np.ndarray:
    """The robot's white label with its tag, centred, as (value, alpha) float texels."""
    n = round(arena.label_size_m / res_m)
    cells = round(arena.robot_tag_size_m / 8 / res_m)
    if abs(cells * 8 * res_m - arena.robot_tag_size_m) > 1e-9:
        raise ValueError(
            f"robot tag size {arena.robot_tag_size_m} m is not a whole number of {res_m} m texels per cell"
        )
    image = np.full((n, n), WHITE, dtype=np.float32)
    off = (n - 8 * cells) // 2
    if (n - 8 * cells) % 2:
        raise ValueError("the label and the robot tag must leave an even number of texels around the tag")
    image[off : off + 8 * cells, off : off + 8 * cells] = tag_image(arena.robot_tag_id, cell_px=cells)
    return np.dstack([image, np.ones_like(image)])


def light_field(w: int, h: int, imaging: Imaging) -> np.ndarray:
    """Gain per pixel: vignetting, a gradient across the room and a soft patch of window light."""
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    r2 = ((u - w / 2) ** 2 + (v - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
    vignette = 1.0 - imaging.vignetting * r2
    gradient = 1.0 + imaging.light_gradient * ((u / w) - 0.5) - 0.5 * imaging.light_gradient * ((v / h) - 0.5)
    window = 1.0 + 0.15 * np.exp(-(((u - 0.3 * w) / (0.15 * w)) ** 2 + ((v - 0.7 * h) / (0.2 * h)) ** 2))
    return (vignette * gradient * window).astype(np.float32)


class TwinRenderer:
    """Renders frames of an :class:`Arena`; the floor is computed once, the robot per frame."""

    def __init__(self, arena: Arena, imaging: Imaging = Imaging(), *, supersample: int = 2, robot_supersample: int = 4):
        self.arena = arena
        self.imaging = imaging
        self.rng = np.random.default_rng(imaging.seed)
        self.R = cv2.Rodrigues(np.array(arena.rvec, dtype=np.float64))[0]
        self.t = np.array(arena.tvec, dtype=np.float64)
        self.robot_ss = robot_supersample
        self.label_res_m = 0.0005
        self.label = label_texture(arena, res_m=self.label_res_m)
        w, h = arena.camera.image_size
        u, v = _supersample_grid(0, 0, w, h, supersample)
        rays = _pixel_rays(arena.camera, u, v)
        floor_xy = _cut_plane(rays, self.R, self.t, 0.0)
        texture = floor_texture(arena, seed=imaging.seed)
        self.background = _box_down(texture.lookup(floor_xy), supersample)
        self.gain = light_field(w, h, imaging)

    def robot_corners_px(self, pose: Pose, size_m: float) -> np.ndarray:
        """Distorted pixels of a square of ``size_m`` centred on the core at tag height: TL, TR, BR, BL."""
        from tracking.calibration_files import tag_corners_m

        pts = tag_corners_m((pose.x_m, pose.y_m), pose.heading_rad, size_m, height_m=self.arena.robot_tag_height_m)
        px, _ = cv2.projectPoints(
            pts.reshape(-1, 1, 3), np.array(self.arena.rvec), self.t, self.arena.camera.K, self.arena.camera.dist
        )
        return px.reshape(-1, 2)

    def _draw_modules(self, frame: np.ndarray, pose: Pose) -> None:
        """The robot's other boxes, drawn as flat silhouettes (lowest first; no shading)."""
        for grey, corners in pose.modules:
            px, _ = cv2.projectPoints(
                np.array(corners).reshape(-1, 1, 3),
                np.array(self.arena.rvec),
                self.t,
                self.arena.camera.K,
                self.arena.camera.dist,
            )
            hull = cv2.convexHull(np.round(px.reshape(-1, 2) * 16).astype(np.int32))
            cv2.fillConvexPoly(frame, hull, grey, lineType=cv2.LINE_8, shift=4)

    def _paste_robot(self, frame: np.ndarray, pose: Pose) -> None:
        self._draw_modules(frame, pose)
        corners = self.robot_corners_px(pose, self.arena.label_size_m * 1.5)
        h, w = frame.shape
        x0, y0 = np.floor(corners.min(axis=0)).astype(int) - 2
        x1, y1 = np.ceil(corners.max(axis=0)).astype(int) + 3
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if x1 <= x0 or y1 <= y0:
            return
        ss = self.robot_ss
        u, v = _supersample_grid(x0, y0, x1 - x0, y1 - y0, ss)
        xy = _cut_plane(_pixel_rays(self.arena.camera, u, v), self.R, self.t, self.arena.robot_tag_height_m)
        dx, dy = xy[..., 0] - pose.x_m, xy[..., 1] - pose.y_m
        c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
        lx, ly = c * dx + s * dy, -s * dx + c * dy  # into the label's frame
        half = self.arena.label_size_m / 2
        col = (lx + half) / self.label_res_m - 0.5
        row = (half - ly) / self.label_res_m - 0.5
        sampled = _box_down(_sample(self.label, col, row), ss)
        value, alpha = sampled[..., 0], sampled[..., 1]
        region = frame[y0:y1, x0:x1]
        frame[y0:y1, x0:x1] = region * (1.0 - alpha) + value

    def render(self, pose: Pose | None, *, occluded: bool = False) -> np.ndarray:
        """One grey uint8 frame with the robot at ``pose`` (None: no robot), optionally hidden."""
        frame = self.background.copy()
        if pose is not None:
            self._paste_robot(frame, pose)
            if occluded:
                centre = self.robot_corners_px(pose, 0.0).mean(axis=0)
                axes = (int(0.16 * self.arena.camera.fx), int(0.09 * self.arena.camera.fx))
                cv2.ellipse(frame, tuple(int(c) for c in centre), axes, 30.0, 0, 360, 60.0, -1)
        frame *= self.gain
        if self.imaging.blur_sigma_px > 0:
            frame = cv2.GaussianBlur(frame, (0, 0), self.imaging.blur_sigma_px)
        if self.imaging.noise_sigma > 0:
            frame += self.imaging.noise_sigma * self.rng.standard_normal(frame.shape, dtype=np.float32)
        return np.clip(frame + 0.5, 0, 255).astype(np.uint8)


# ------------------------------------------------------------------------------------ trajectories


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
) -> list[Pose]:
    """Core poses of ``robot`` simulated in MuJoCo, in its start frame, one per video frame.

    The brain runs closed loop as on the real robot: at every control tick theta is the heading
    error to the current target (SPEC 4), targets are taken in order once reached (SPEC 5) and
    after the last one the robot keeps steering to it, as in ``sim.evaluator``.
    """
    from shared_cpg import PHYSICAL_TARGETS, Controller, heading_error
    from shared_cpg.fitness import REACH_RADIUS_M
    from sim.evaluator import Simulation
    from sim.terrain import Terrain

    targets = list(PHYSICAL_TARGETS if targets is None else targets)
    sim = Simulation(robot, terrain=terrain or Terrain("flat"))
    sim.reset()
    controller = Controller(robot)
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
            sim.set_joint_targets(controller.tick(theta))
            next_control += control_dt
        if sim.time_s < t_frame:
            sim.advance(t_frame - sim.time_s)
        x, y, heading = sim.core_pose()
        poses.append(Pose(t_frame, x, y, heading, _module_boxes(sim.model, sim.data)))
    return poses


# --------------------------------------------------------------------------------------- videos


@dataclass(frozen=True)
class TwinVideo:
    """A rendered video and the truth behind it."""

    path: Path
    poses: tuple[Pose, ...]
    visible: tuple[bool, ...]
    fps: float
    arena: Arena = field(repr=False)


def video_writer(path: Path, fps: float, size: tuple[int, int]) -> cv2.VideoWriter:
    fourcc = "MJPG" if path.suffix.lower() == ".avi" else "mp4v"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, size, isColor=False)
    if not writer.isOpened():
        raise OSError(f"{path}: cannot open a video writer ({fourcc})")
    if fourcc == "MJPG":
        writer.set(cv2.VIDEOWRITER_PROP_QUALITY, 95)
    return writer


def render_video(
    path: str | Path,
    renderer: TwinRenderer,
    poses: Sequence[Pose],
    *,
    fps: float,
    hidden_frames: Iterable[int] = (),
    lead_in_frames: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> TwinVideo:
    """Render ``poses`` (floor frame, one per frame) to a video file, with ``lead_in_frames`` of the
    robot standing at its first pose before it starts (for ``--start motion``). ``progress(k, n)``
    is called after each frame."""
    path = Path(path)
    hidden = set(hidden_frames)
    all_poses = [poses[0].at(k / fps) for k in range(lead_in_frames)]
    all_poses += [p.at(p.t_s + lead_in_frames / fps) for p in poses]
    with atomic_path(path) as tmp:
        writer = video_writer(tmp, fps, renderer.arena.camera.image_size)
        try:
            for k, pose in enumerate(all_poses):
                writer.write(renderer.render(pose, occluded=k in hidden))
                if progress is not None:
                    progress(k + 1, len(all_poses))
        finally:
            writer.release()
    visible = tuple(k not in hidden for k in range(len(all_poses)))
    return TwinVideo(path, tuple(all_poses), visible, fps, renderer.arena)


def write_ground_truth(video: TwinVideo, path: str | Path) -> None:
    """``frame, t_s, x_m, y_m, heading_rad, visible`` per frame, floor frame."""
    lines = ["frame,t_s,x_m,y_m,heading_rad,visible"]
    lines += [
        f"{k},{p.t_s:.6f},{p.x_m:.6f},{p.y_m:.6f},{p.heading_rad:.6f},{int(v)}"
        for k, (p, v) in enumerate(zip(video.poses, video.visible, strict=True))
    ]
    write_bytes_atomic(path, ("\n".join(lines) + "\n").encode())


def read_ground_truth(path: str | Path) -> list[tuple[Pose, bool]]:
    with open(path, newline="") as f:
        return [
            (Pose(float(r["t_s"]), float(r["x_m"]), float(r["y_m"]), float(r["heading_rad"])), r["visible"] == "1")
            for r in csv.DictReader(f)
        ]


# -------------------------------------------------------------------------------- board views


def board_texture(
    board: cv2.aruco.CharucoBoard | tuple[int, int], *, square_m: float, res_m: float
) -> tuple[np.ndarray, float]:
    """A calibration board as float texels with one white square of margin, and the board-frame
    coordinate (m) of the texture's top-left edge.

    ``board`` is a ChArUco board (its frame's origin is the board's top-left outer corner) or
    ``(cols, rows)`` squares of a chessboard (origin at the first inner corner, OpenCV's object
    points).
    """
    px = round(square_m / res_m)
    if isinstance(board, tuple):
        cols, rows = board
        yy, xx = np.mgrid[0 : rows * px, 0 : cols * px]
        image = np.where(((yy // px) + (xx // px)) % 2 == 0, BLACK, WHITE).astype(np.float32)
        origin = -square_m
    else:
        cols, rows = board.getChessboardSize()
        image = np.where(board.generateImage((cols * px, rows * px), marginSize=0) > 127, WHITE, BLACK).astype(
            np.float32
        )
        origin = 0.0
    padded = np.full((image.shape[0] + 2 * px, image.shape[1] + 2 * px), WHITE, dtype=np.float32)
    padded[px:-px, px:-px] = image
    return padded, origin - square_m


def render_board_views(
    camera: CameraCalibration,
    board: cv2.aruco.CharucoBoard | tuple[int, int],
    *,
    square_m: float,
    views: int,
    rng: np.random.Generator,
    imaging: Imaging = Imaging(vignetting=0.15, light_gradient=0.1),
    supersample: int = 2,
) -> list[np.ndarray]:
    """Grey images of a flat board seen from ``views`` random poses, all of it in view."""
    res_m = square_m / 40
    texture, origin = board_texture(board, square_m=square_m, res_m=res_m)
    size_m = np.array(texture.shape[::-1]) * res_m
    w, h = camera.image_size
    u, v = _supersample_grid(0, 0, w, h, supersample)
    rays = _pixel_rays(camera, u, v)
    gain = light_field(w, h, imaging)
    images = []
    fov_half = math.atan(w / 2 / camera.fx)
    while len(images) < views:
        rvec = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-0.5, 0.5)])
        R = cv2.Rodrigues(rvec)[0]
        distance = rng.uniform(1.0, 1.6) * size_m[0] / (2 * math.tan(fov_half))
        centre_cam = np.array([rng.uniform(-0.25, 0.25) * size_m[0], rng.uniform(-0.2, 0.2) * size_m[1], distance])
        board_centre = np.array([origin + size_m[0] / 2, origin + size_m[1] / 2, 0.0])
        t = centre_cam - R @ board_centre
        outline = np.array(
            [
                [origin, origin, 0],
                [origin + size_m[0], origin, 0],
                [origin + size_m[0], origin + size_m[1], 0],
                [origin, origin + size_m[1], 0],
            ]
        )
        px, _ = cv2.projectPoints(outline.reshape(-1, 1, 3), rvec, t, camera.K, camera.dist)
        px = px.reshape(-1, 2)
        if px.min() < 10 or (px[:, 0] > w - 10).any() or (px[:, 1] > h - 10).any():
            continue
        xy = _cut_plane(rays, R, t, 0.0)
        sampled = _sample(
            np.dstack([texture, np.ones_like(texture)]),
            (xy[..., 0] - origin) / res_m - 0.5,
            (xy[..., 1] - origin) / res_m - 0.5,
        )
        image = _box_down(sampled[..., 0] + (1.0 - sampled[..., 1]) * 80.0, supersample) * gain
        image = cv2.GaussianBlur(image, (0, 0), imaging.blur_sigma_px) if imaging.blur_sigma_px > 0 else image
        image = image + imaging.noise_sigma * rng.standard_normal(image.shape).astype(np.float32)
        images.append(np.clip(image + 0.5, 0, 255).astype(np.uint8))
    return images


# ------------------------------------------------------------------------------------------ CLI


def print_progress(k: int, n: int) -> None:
    """A one-line progress counter on stderr, every 30 frames and at the end."""
    if k % 30 == 0 or k == n:
        print(f"\rtracking.twin: frame {k}/{n}", end="\n" if k == n else "", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(
        prog="python -m tracking.twin",
        description="Render an overhead video of a simulated robot in the tracking arena, with ground truth.",
    )
    parser.add_argument("--robot", help="robot.json to simulate (default: a scripted path, no physics)")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--duration", type=float, default=8.0, help="seconds of motion (default 8)")
    parser.add_argument("--fps", type=float, default=30.0, help="frame rate (default 30)")
    parser.add_argument("--size", default="1280x720", help="image size WxH (default 1280x720)")
    parser.add_argument("--terrain", choices=TERRAIN_KINDS, default="flat", help="simulated terrain (default flat)")
    parser.add_argument(
        "--start", default="-0.3,0.2,0.4", help="start pose x,y,heading_rad on the floor (default -0.3,0.2,0.4)"
    )
    parser.add_argument("--lead-in", type=float, default=1.0, help="seconds standing still before moving (default 1)")
    parser.add_argument(
        "--hide", default="", help="frames during which the robot is hidden, first-last inclusive, e.g. 60-69"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the noise and floor texture (default 0)")
    parser.add_argument("--format", choices=("mp4", "avi"), default="mp4", help="video container (default mp4)")
    args = parser.parse_args(argv)
    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
        sx, sy, sh = (float(v) for v in args.start.split(","))
        hidden = range(*(int(v) + i for i, v in enumerate(args.hide.split("-")))) if args.hide else range(0)
    except ValueError:
        print("tracking.twin: --size/--start/--hide: expected WxH, x,y,heading and A-B", file=sys.stderr)
        return 2
    arena = default_arena(image_size=(w, h))
    if args.robot:
        from shared_cpg import RobotFileError, load_robot
        from sim.terrain import Terrain

        try:
            robot = load_robot(args.robot)
        except RobotFileError as error:
            print(error, file=sys.stderr)
            return 2
        local = simulated_poses(robot, duration_s=args.duration, fps=args.fps, terrain=Terrain(args.terrain))
    else:
        local = scripted_poses(args.duration, args.fps)
    poses = place_on_floor(local, start=Pose(0.0, sx, sy, sh))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    renderer = TwinRenderer(arena, Imaging(seed=args.seed))
    video = render_video(
        out / f"video.{args.format}",
        renderer,
        poses,
        fps=args.fps,
        hidden_frames=hidden,
        lead_in_frames=round(args.lead_in * args.fps),
        progress=print_progress,
    )
    write_ground_truth(video, out / "ground_truth.csv")
    save_camera(arena.camera, out / "camera.json")
    save_layout(arena.layout, out / "floor_layout.json")
    print(
        f"tracking.twin: wrote {video.path} ({len(video.poses)} frames), ground_truth.csv, camera.json, floor_layout.json in {out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Rendering the overhead camera's view of the arena, ray by ray through the calibrated camera model."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    pass

from tracking.calibration_files import (
    CameraCalibration,
)

from .scene import BLACK, SURROUND, WHITE, Arena, Imaging, Pose

TAG_DICTIONARY = cv2.aruco.DICT_APRILTAG_36h11
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 30, 1e-11)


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


class _TagPlane:
    """Where the ray of each supersampled pixel meets the plane of the robot's tag (m), in tiles of
    :data:`TILE_PX` pixels computed on first use and kept: the camera does not move, so a frame's
    robot patch reuses what earlier frames computed (undistorting the rays was most of a frame's
    cost). The values are those the patch itself would give (the same sample positions)."""

    TILE_PX = 16

    def __init__(self, camera: CameraCalibration, R: np.ndarray, t: np.ndarray, height_m: float, ss: int):
        self.camera, self.R, self.t, self.height_m, self.ss = camera, R, t, height_m, ss
        self._tiles: dict[tuple[int, int], np.ndarray] = {}

    def _tile(self, tx: int, ty: int) -> np.ndarray:
        tile = self._tiles.get((tx, ty))
        if tile is None:
            n = self.TILE_PX
            u, v = _supersample_grid(tx * n, ty * n, n, n, self.ss)
            tile = _cut_plane(_pixel_rays(self.camera, u, v), self.R, self.t, self.height_m)
            self._tiles[(tx, ty)] = tile
        return tile

    def xy(self, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        """The plane points (..., 2) of pixels [x0, x1) x [y0, y1), ss x ss per pixel."""
        n, ss = self.TILE_PX, self.ss
        tx0, ty0, tx1, ty1 = x0 // n, y0 // n, (x1 - 1) // n, (y1 - 1) // n
        rows = [
            np.concatenate([self._tile(tx, ty) for tx in range(tx0, tx1 + 1)], axis=1) for ty in range(ty0, ty1 + 1)
        ]
        block = np.concatenate(rows, axis=0)
        return block[(y0 - ty0 * n) * ss : (y1 - ty0 * n) * ss, (x0 - tx0 * n) * ss : (x1 - tx0 * n) * ss]


class TwinRenderer:
    """Renders frames of an :class:`Arena`; the floor is computed once, the robot per frame (its
    rays through the lens are kept between frames, :class:`_TagPlane`; ``cache_rays=False``
    computes them per frame, as a reference)."""

    def __init__(
        self,
        arena: Arena,
        imaging: Imaging = Imaging(),
        *,
        supersample: int = 2,
        robot_supersample: int = 4,
        cache_rays: bool = True,
    ):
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
        self._tag_plane = (
            _TagPlane(arena.camera, self.R, self.t, arena.robot_tag_height_m, robot_supersample) if cache_rays else None
        )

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
        if self._tag_plane is not None:
            xy = self._tag_plane.xy(x0, y0, x1, y1)
        else:
            u, v = _supersample_grid(x0, y0, x1 - x0, y1 - y0, ss)
            xy = _cut_plane(_pixel_rays(self.arena.camera, u, v), self.R, self.t, self.arena.robot_tag_height_m)
        dx, dy = xy[..., 0] - pose.x_m, xy[..., 1] - pose.y_m
        label_heading = pose.heading_rad - self.arena.robot_tag_yaw_rad
        c, s = math.cos(label_heading), math.sin(label_heading)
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

"""Pixels to floor metres: undistortion, and rays cut by a horizontal plane.

A pixel is first undistorted into a normalised camera ray (x, y, 1) (OpenCV's model, iterated to
convergence: OpenCV's default of five iterations leaves visible errors in the corners of a wide
lens). The floor calibration gives the camera's pose over the floor (X_cam = R X_floor + t), so
the ray can be cut by any horizontal plane z = h. That is how the robot's tag, mounted h above
the floor, is placed: a homography fitted at floor height would put a tag 8 cm up off by
centimetres away from the image centre (docs/field-notes.md, overhead camera).

Cutting the plane z = h is itself a homography of the normalised ray, H_h = [r1 r2 (t + h r3)]^-1,
so mapping many points costs one 3 x 3 product each.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .calibration_files import CameraCalibration, FloorCalibration

if TYPE_CHECKING:
    from .detect import TagDetection

#: Undistortion iterates until the correction changes by less than this (normalised units).
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 40, 1e-12)


def undistort_normalized(camera: CameraCalibration, pixels: np.ndarray) -> np.ndarray:
    """Normalised ideal coordinates (x, y) of distorted pixels, shape (N, 2)."""
    pts = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
    if len(pts) == 0:
        return np.zeros((0, 2))
    return cv2.undistortPoints(pts, camera.K, camera.dist, criteria=_UNDISTORT_CRITERIA).reshape(-1, 2)


def undistort_pixels(camera: CameraCalibration, pixels: np.ndarray) -> np.ndarray:
    """Undistorted pixel coordinates (camera matrix applied again), shape (N, 2)."""
    xy = undistort_normalized(camera, pixels)
    K = camera.K
    return np.column_stack([xy[:, 0] * K[0, 0] + K[0, 2], xy[:, 1] * K[1, 1] + K[1, 2]])


def plane_homography(rvec: np.ndarray, tvec: np.ndarray, *, height_m: float) -> np.ndarray:
    """The 3 x 3 map from normalised rays to (x, y) on the plane z = ``height_m``."""
    R = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3))[0]
    t = np.asarray(tvec, dtype=np.float64).reshape(3)
    forward = np.column_stack([R[:, 0], R[:, 1], t + height_m * R[:, 2]])
    return np.linalg.inv(forward)


def rays_to_plane(rays_xy: np.ndarray, homography: np.ndarray) -> np.ndarray:
    """Apply a ray -> plane homography to normalised rays (N, 2)."""
    rays = np.asarray(rays_xy, dtype=np.float64).reshape(-1, 2)
    h = np.column_stack([rays, np.ones(len(rays))]) @ homography.T
    return h[:, :2] / h[:, 2:3]


def pixels_to_floor(
    camera: CameraCalibration, floor: FloorCalibration, pixels: np.ndarray, *, height_m: float = 0.0
) -> np.ndarray:
    """Floor (x, y) in metres of the points seen at ``pixels`` lying at ``height_m`` above the floor."""
    H = plane_homography(np.array(floor.rvec), np.array(floor.tvec), height_m=height_m)
    return rays_to_plane(undistort_normalized(camera, pixels), H)


def floor_to_pixels(camera: CameraCalibration, floor: FloorCalibration, points_m: np.ndarray) -> np.ndarray:
    """Distorted pixels of floor-frame 3D points (N, 3), by OpenCV's forward model."""
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 1, 3)
    px, _ = cv2.projectPoints(pts, np.array(floor.rvec), np.array(floor.tvec), camera.K, camera.dist)
    return px.reshape(-1, 2)


class TagLocator:
    """Maps a tag detection to the robot's floor pose at the tag's height."""

    def __init__(self, camera: CameraCalibration, floor: FloorCalibration, *, height_m: float, yaw_rad: float = 0.0):
        self.camera = camera
        self.homography = plane_homography(np.array(floor.rvec), np.array(floor.tvec), height_m=height_m)
        self.yaw_rad = yaw_rad

    def locate(self, detection: TagDetection) -> tuple[float, float, float]:
        corners = rays_to_plane(undistort_normalized(self.camera, detection.corners_px), self.homography)
        centre = corners.mean(axis=0)
        forward = (corners[1] + corners[2] - corners[0] - corners[3]) / 2
        heading = math.atan2(forward[1], forward[0]) + self.yaw_rad
        return float(centre[0]), float(centre[1]), math.remainder(heading, 2 * math.pi)

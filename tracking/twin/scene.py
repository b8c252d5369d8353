"""The twin's scene: the robot's pose, the arena (camera, floor tags, mat) and the imaging model."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    pass

from tracking.calibration_files import (
    CameraCalibration,
    FloorLayout,
    FloorTag,
)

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
        robot_tag_yaw_rad: how the label is turned on the core: robot heading minus tag heading
            (the tracker's mounting yaw; 0: the tag's x along the robot's forward axis).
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
    robot_tag_yaw_rad: float = 0.0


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

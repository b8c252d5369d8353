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
``ground_truth.csv``, ``camera.json`` (the twin's true intrinsics), ``floor_layout.json`` and, for
a simulated robot, ``robot.tag.json`` (its tag's true mounting).

The package: :mod:`~tracking.twin.scene` (poses, arena, imaging), :mod:`~tracking.twin.render`
(the camera's view), :mod:`~tracking.twin.motion` (scripted or simulated paths; with the CLI,
the only modules that import :mod:`sim`, inside the functions that simulate),
:mod:`~tracking.twin.video` (videos and ground truth files) and :mod:`~tracking.twin.cli`
(``python -m tracking.twin``).
"""

from .cli import main, print_progress
from .motion import place_on_floor, scripted_poses, simulated_poses
from .render import (
    TAG_DICTIONARY,
    TwinRenderer,
    board_texture,
    floor_texture,
    label_texture,
    light_field,
    render_board_views,
    tag_image,
)
from .scene import BLACK, PRINTED_GREY, SERVO_GREY, SURROUND, WHITE, Arena, Imaging, Pose, default_arena, default_layout
from .video import TwinVideo, read_ground_truth, render_video, video_writer, write_ground_truth

__all__ = [
    "Arena",
    "BLACK",
    "Imaging",
    "PRINTED_GREY",
    "Pose",
    "SERVO_GREY",
    "SURROUND",
    "TAG_DICTIONARY",
    "TwinRenderer",
    "TwinVideo",
    "WHITE",
    "board_texture",
    "default_arena",
    "default_layout",
    "floor_texture",
    "label_texture",
    "light_field",
    "main",
    "place_on_floor",
    "print_progress",
    "read_ground_truth",
    "render_board_views",
    "render_video",
    "scripted_poses",
    "simulated_poses",
    "tag_image",
    "video_writer",
    "write_ground_truth",
]

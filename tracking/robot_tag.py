"""The robot's tag as mounted: which tag, its yaw on the robot and its height, measured once.

    python -m calibration.robot_tag --robot best.robot.json --source 0 --camera camera.json \\
        --floor floor.json --layout floor_layout.json --facing 3 --tag-size 0.072 --out best.tag.json

The tracker turns the tag's pose into the robot's: the robot's heading is the tag's heading plus
the mounting yaw (robot heading minus tag heading), and the tag's rays are cut with the plane
of its face, its height above the floor. Both belong to how the tag was stuck on this robot, so
they are measured once per robot and kept in its ``robot-tag`` file, which
``python -m tracking.track --robot-tag`` requires; nothing is assumed.

The step: place the robot on the floor, in view, facing one of the layout's floor tags
(``--facing ID``: its forward axis pointing at the tag's centre, half a metre or more away;
a lateral error e at distance d turns the yaw by about e / d), and let the tool read a few
frames. The robot's heading is then the direction from the robot's tag to the floor tag, and
the mounting yaw that heading minus the tag's own heading. The height is either measured with a
ruler (``--tag-height M``, the height of the tag's face above the floor) or from the image
(``--tag-size M``, the edge of the tag's printed black square): the height at which the ray-cut
corners form a square of that size.

The file::

    {"format": "robot-tag", "version": 1, "robot_id": "best", "tag_id": 0,
     "tag_yaw_rad": -1.5708, "tag_height_m": 0.0603,
     "measured": {"facing_tag": 3, "distance_m": 0.71, "frames": 10, "yaw_spread_deg": 0.1,
                  "height_from": "tag size 0.072 m"}}
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from shared_cpg.files import write_json_atomic
from shared_cpg.strict_json import DataFileError, FieldReader, describe, parse

if TYPE_CHECKING:
    import argparse

    from shared_cpg.cli import OneLineParser

FORMAT = "robot-tag"
VERSION = 1
#: A tag is stuck square on the robot's square core, so its mounting yaw is a quarter turn
#: (0, 90, 180 or 270 degrees) up to how straight it was stuck and how well the robot was aimed
#: (a 4 cm aiming error at 0.5 m is 4.6 degrees). A yaw further than this from every quarter turn
#: means the robot did not face the named floor tag: refused (``--skewed-tag`` accepts it, for a
#: tag mounted at an angle on purpose).
QUARTER_TURN_TOLERANCE_DEG = 10.0
#: The robot must stand still in the frames read: its tag's centre may lie at most this far from
#: its median place (tracking noise is well under a millimetre). A run video's first seconds
#: serve when the robot stood there facing a layout tag; frames after it starts moving do not.
STANDING_TOLERANCE_M = 0.005

#: The command that makes a robot-tag file (named by every refusal that needs one).
COMMAND = (
    "python -m calibration.robot_tag --robot ROBOT.json --source 0 --camera camera.json --floor floor.json "
    "--layout floor_layout.json --facing FLOOR_TAG_ID --tag-size M --out ROBOT.tag.json"
)


class RobotTagError(DataFileError):
    """A robot-tag file that cannot be used; one line naming the file and field."""


class RobotTagMeasurementError(ValueError):
    """The mounting could not be measured from these frames; the message is one line."""


@dataclass(frozen=True)
class RobotTag:
    """How a robot's tag is mounted.

    Attributes:
        robot_id: the robot (``robot.json``'s id) the tag is mounted on.
        tag_id: the tag36h11 id.
        yaw_rad: robot heading minus tag heading (the tag's x axis), radians.
        height_m: height of the tag's face above the floor, metres.
        measured: how the figures were measured (for the record).
    """

    robot_id: str
    tag_id: int
    yaw_rad: float
    height_m: float
    measured: dict[str, Any] = field(default_factory=dict, compare=False)


def robot_tag_to_dict(tag: RobotTag) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "version": VERSION,
        "robot_id": tag.robot_id,
        "tag_id": tag.tag_id,
        "tag_yaw_rad": tag.yaw_rad,
        "tag_height_m": tag.height_m,
        "measured": tag.measured,
    }


def save_robot_tag(tag: RobotTag, path: str | Path) -> None:
    write_json_atomic(path, robot_tag_to_dict(tag))


def load_robot_tag(path: str | Path) -> RobotTag:
    """Read a ``robot-tag`` file; a missing or malformed one raises :class:`RobotTagError`."""
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RobotTagError(
            source, "file", "expected the robot's tag mounting (yaw and height)", hint=f"made once with: {COMMAND}"
        ) from None
    except (OSError, UnicodeDecodeError) as error:
        raise RobotTagError(
            source, "file", f"expected a readable UTF-8 JSON file ({error.__class__.__name__})"
        ) from None
    data = parse(text, source=source, error=RobotTagError, what="a robot-tag file")
    r = FieldReader(source, RobotTagError)
    keys = {"format", "version", "robot_id", "tag_id", "tag_yaw_rad", "tag_height_m", "measured"}
    r.obj(data, "", allowed=keys, required=("format",))
    if data["format"] != FORMAT:
        raise r.fail("format", f"expected {FORMAT!r} (python -m calibration.robot_tag), got {describe(data['format'])}")
    r.obj(data, "", required=tuple(sorted(keys - {"measured"})))
    if data["version"] != VERSION:
        raise r.fail("version", f"expected {VERSION}, got {describe(data['version'])}")
    measured = data.get("measured", {})
    r.obj(measured, "measured")
    robot_id = r.string(data["robot_id"], "robot_id")
    if not robot_id:
        raise r.fail("robot_id", "expected the robot's id, got an empty string")
    return RobotTag(
        robot_id=robot_id,
        tag_id=r.integer(data["tag_id"], "tag_id", low=0),
        yaw_rad=r.number(data["tag_yaw_rad"], "tag_yaw_rad", low=-2 * math.pi, high=2 * math.pi),
        height_m=r.number(data["tag_height_m"], "tag_height_m", low=0.0, high=1.0),
        measured=measured,
    )


# ------------------------------------------------------------------------------------ measuring


def height_from_size(camera: Any, floor: Any, corners_px: np.ndarray, size_m: float) -> float:
    """The height above the floor at which the rays of a square tag's corners (4, 2) form a square
    of edge ``size_m`` (the edge shrinks as the plane rises towards the camera)."""
    from .geometry import plane_homography, rays_to_plane, undistort_normalized

    rays = undistort_normalized(camera, corners_px)
    rvec, tvec = np.array(floor.rvec), np.array(floor.tvec)

    def edge(h: float) -> float:
        c = rays_to_plane(rays, plane_homography(rvec, tvec, height_m=h))
        return float(np.mean(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)))

    lo, hi = 0.0, 0.9 * float(floor.camera_position_m[2])
    if not edge(hi) < size_m < edge(lo):
        raise RobotTagMeasurementError(
            f"--tag-size: a {size_m} m tag cannot look this size from this camera "
            f"({1000 * edge(lo):.0f} mm at floor height); check the tag's printed black square"
        )
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if edge(mid) > size_m else (lo, mid)
    return (lo + hi) / 2


def _robot_tag_id(layout: Any, detections: list[list[Any]], tag_id: int | None) -> int:
    """The robot's tag: ``tag_id`` checked against the floor tags, or the one other tag in view."""
    floor_ids = {t.id for t in layout.tags}
    if tag_id is None:
        others = sorted({d.tag_id for frame in detections for d in frame if d.tag_id not in floor_ids})
        if len(others) != 1:
            raise RobotTagMeasurementError(
                "--tag-id: expected exactly one tag in view besides the floor tags (the robot's), found "
                + (", ".join(map(str, others)) if others else "none")
                + ("; name it with --tag-id" if others else "")
            )
        return others[0]
    if tag_id in floor_ids:
        raise RobotTagMeasurementError(f"--tag-id: tag {tag_id} is a floor tag of the layout; expected the robot's")
    return tag_id


class _Standing(NamedTuple):
    """The robot's tag on its plane in the frames read, the robot standing still."""

    headings: list[float]  # the tag's heading per frame, radians
    centre: np.ndarray  # the tag's median centre on the floor, metres
    moved_m: float  # the farthest the tag's centre lay from ``centre``


def _standing(camera: Any, floor: Any, seen: list[Any], height_m: float) -> _Standing:
    """The tag's heading per frame and its median centre, refused where the robot moved."""
    from .geometry import plane_homography, rays_to_plane, undistort_normalized

    homography = plane_homography(np.array(floor.rvec), np.array(floor.tvec), height_m=height_m)
    headings, centres = [], []
    for d in seen:
        c = rays_to_plane(undistort_normalized(camera, d.corners_px), homography)
        forward = (c[1] + c[2] - c[0] - c[3]) / 2
        headings.append(math.atan2(forward[1], forward[0]))
        centres.append(c.mean(axis=0))
    centre = np.median(np.array(centres), axis=0)
    moved = float(np.max(np.linalg.norm(np.array(centres) - centre, axis=1)))
    if moved > STANDING_TOLERANCE_M:
        raise RobotTagMeasurementError(
            f"--frames: the robot moved during the {len(seen)} frames read (its tag up to {1000 * moved:.1f} mm from "
            f"where it stood, at most {1000 * STANDING_TOLERANCE_M:g} allowed); read only frames of it standing still "
            "(fewer --frames: a run video's first frames, before it moves)"
        )
    return _Standing(headings, centre, moved)


def _facing_heading(target: Any, centre: np.ndarray, facing: int) -> tuple[float, float]:
    """The robot's heading towards floor tag ``target`` and its distance, refused when too close."""
    to_target = np.array([target.x_m, target.y_m]) - centre
    distance = float(np.hypot(*to_target))
    if distance < 0.2:
        raise RobotTagMeasurementError(
            f"--facing: the robot's tag is {100 * distance:.0f} cm from floor tag {facing}; place the robot half a "
            "metre or more away, facing it (the yaw error is about the aiming error over the distance)"
        )
    return math.atan2(to_target[1], to_target[0]), distance


def _check_square(yaw: float, facing: int, skewed: bool) -> float:
    """The yaw's degrees off the nearest quarter turn, refused beyond the tolerance unless ``skewed``."""
    quarter = round(math.degrees(yaw) / 90.0) * 90.0
    off_square = math.degrees(yaw) - quarter
    if not skewed and abs(off_square) > QUARTER_TURN_TOLERANCE_DEG:
        raise RobotTagMeasurementError(
            f"--facing: the robot does not face floor tag {facing}: its tag sits at {math.degrees(yaw):+.1f} degrees "
            f"on the robot, {off_square:+.1f} from the nearest quarter turn ({quarter:+.0f}), where a tag stuck square "
            f"on the core is within {QUARTER_TURN_TOLERANCE_DEG:g}; aim the robot's front at the tag's centre and run "
            "this again (--skewed-tag if the tag is mounted at an angle)"
        )
    return off_square


def measure_mounting(
    camera: Any,
    floor: Any,
    layout: Any,
    detections: list[list[Any]],
    *,
    facing: int,
    robot_id: str,
    tag_id: int | None = None,
    tag_height_m: float | None = None,
    tag_size_m: float | None = None,
    skewed: bool = False,
) -> RobotTag:
    """The robot tag's mounting from frames of the robot facing floor tag ``facing``; a yaw
    more than :data:`QUARTER_TURN_TOLERANCE_DEG` from a quarter turn is refused unless
    ``skewed`` (a tag mounted at an angle on purpose).

    Args:
        detections: per frame, the tags found (``tracking.detect.TagDetection``).
        tag_id: the robot's tag; None: the one tag in view that is not a floor tag.
        tag_height_m / tag_size_m: exactly one: the height measured with a ruler, or the tag's
            edge, from which the height is measured in the image.

    Raises:
        RobotTagMeasurementError: one line naming what is missing.
    """
    if (tag_height_m is None) == (tag_size_m is None):
        raise RobotTagMeasurementError(
            "--tag-height / --tag-size: expected exactly one (the height of the tag's face measured with a ruler, "
            "or the edge of its black square to measure the height from the image)"
        )
    by_id = {t.id: t for t in layout.tags}
    if facing not in by_id:
        raise RobotTagMeasurementError(
            f"--facing: expected one of the layout's floor tags ({', '.join(map(str, sorted(by_id)))}), got {facing}"
        )
    tag_id = _robot_tag_id(layout, detections, tag_id)
    seen = [d for frame in detections for d in frame if d.tag_id == tag_id]
    if not seen:
        raise RobotTagMeasurementError(f"tag {tag_id}: expected the robot's tag in view, it was never seen")
    corners = np.median(np.stack([d.corners_px for d in seen]), axis=0)
    if tag_size_m is not None:
        height = height_from_size(camera, floor, corners, tag_size_m)
        height_from = f"tag size {tag_size_m:g} m"
    else:
        height = float(tag_height_m)
        height_from = "given (--tag-height)"
    standing = _standing(camera, floor, seen, height)
    robot_heading, distance = _facing_heading(by_id[facing], standing.centre, facing)
    unit = np.exp(1j * np.array(standing.headings))
    tag_heading = float(np.angle(unit.mean()))
    spread = float(np.degrees(np.sqrt(max(0.0, -2 * math.log(min(1.0, abs(unit.mean())))))))
    yaw = math.remainder(robot_heading - tag_heading, 2 * math.pi)
    off_square = _check_square(yaw, facing, skewed)
    return RobotTag(
        robot_id=robot_id,
        tag_id=int(tag_id),
        yaw_rad=yaw,
        height_m=height,
        measured={
            "facing_tag": facing,
            "distance_m": round(distance, 4),
            "frames": len(seen),
            "yaw_spread_deg": round(spread, 3),
            "robot_heading_rad": round(robot_heading, 6),
            "tag_heading_rad": round(tag_heading, 6),
            "height_from": height_from,
            "off_quarter_turn_deg": round(off_square, 3),
            "standing_spread_mm": round(1000 * standing.moved_m, 2),
        },
    )


def _parser() -> OneLineParser:
    """The command line of ``python -m calibration.robot_tag``."""
    from shared_cpg.cli import OneLineParser, integer, number

    parser = OneLineParser(
        prog="python -m calibration.robot_tag",
        description=(
            "Measure once per robot how its tag is mounted (yaw on the robot, height above the floor): place the "
            "robot in view facing a floor tag, half a metre or more from it."
        ),
    )
    parser.add_argument("--robot", required=True, help="robot.json of the robot carrying the tag")
    parser.add_argument("--source", required=True, help="camera index (0), video file, image file or folder")
    parser.add_argument("--camera", required=True, help="camera calibration (python -m calibration.camera)")
    parser.add_argument("--floor", required=True, help="floor calibration (python -m calibration.floor)")
    parser.add_argument("--layout", required=True, help="the floor-layout file of the floor calibration")
    parser.add_argument("--facing", type=integer(0, 586), required=True, help="id of the floor tag the robot faces")
    parser.add_argument(
        "--tag-height", type=number(0.0, 2.0), help="height of the tag's face above the floor, m (ruler)"
    )
    parser.add_argument(
        "--tag-size",
        type=number(0.0, 1.0, low_open=True),
        help="edge of the tag's black square, m (height from the image)",
    )
    parser.add_argument(
        "--tag-id", type=integer(0, 586), help="the robot's tag id (default: the one non-floor tag in view)"
    )
    parser.add_argument("--frames", type=integer(1, 10_000), default=10, help="frames to read (default 10)")
    parser.add_argument(
        "--skewed-tag",
        action="store_true",
        help=f"accept a mounting yaw more than {QUARTER_TURN_TOLERANCE_DEG:g} degrees from a quarter turn "
        "(a tag mounted at an angle on purpose); without it such a yaw means the robot was not aimed at the tag",
    )
    parser.add_argument("--out", required=True, help="robot-tag file to write, e.g. best.tag.json")
    return parser


def _measure(args: argparse.Namespace) -> RobotTag:
    """Load the robot and the calibration files, read the frames and measure the mounting."""
    from shared_cpg import load_robot

    from .calibration_files import load_camera, load_floor, load_layout
    from .detect import detect_tags, make_detector
    from .source import FrameSource, SourceError

    robot = load_robot(args.robot)
    camera = load_camera(args.camera)
    floor = load_floor(args.floor)
    layout = load_layout(args.layout)
    detector = make_detector(decimate=1.0)
    detections = []
    with FrameSource(args.source) as frames:
        for _, frame in frames:
            detections.append(detect_tags(frame, detector))
            if len(detections) >= max(args.frames, 1):
                break
    if not detections:
        raise SourceError(f"{args.source}: source: expected at least one frame, got none")
    return measure_mounting(
        camera,
        floor,
        layout,
        detections,
        facing=args.facing,
        robot_id=robot.id,
        tag_id=args.tag_id,
        tag_height_m=args.tag_height,
        tag_size_m=args.tag_size,
        skewed=args.skewed_tag,
    )


def main(argv: list[str] | None = None) -> int:
    import sys

    from shared_cpg import RobotFileError

    from .calibration_files import CalibrationFileError
    from .source import SourceError

    args = _parser().parse_args(argv)
    for option, value in (("--tag-height", args.tag_height), ("--tag-size", args.tag_size)):
        if value is not None and not (math.isfinite(value) and 0 < value < 1):
            print(f"{option}: expected metres between 0 and 1, got {value}", file=sys.stderr)
            return 2
    try:
        tag = _measure(args)
    except (RobotFileError, CalibrationFileError, SourceError) as error:
        print(error, file=sys.stderr)
        return 2
    except RobotTagMeasurementError as error:
        print(f"{args.source}: {error}", file=sys.stderr)
        return 2
    save_robot_tag(tag, args.out)
    m = tag.measured
    print(
        f"calibration.robot_tag: robot {tag.robot_id}, tag {tag.tag_id}: mounting yaw {math.degrees(tag.yaw_rad):+.1f} deg "
        f"(robot heading {math.degrees(m['robot_heading_rad']):.1f} deg towards floor tag {m['facing_tag']} "
        f"{m['distance_m']:.2f} m away, tag heading {math.degrees(m['tag_heading_rad']):.1f} deg, spread "
        f"{m['yaw_spread_deg']:.2f} deg over {m['frames']} frames), height {tag.height_m:.4f} m ({m['height_from']}); "
        f"wrote {args.out}"
    )
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())

"""Track a robot's tag with the overhead camera, score the run and write its files: the
command line of :mod:`tracking.tracker` (SPEC 9, physical protocol).

    python -m tracking.track --source video.mp4 --camera camera.json --floor floor.json \
        --robot best.robot.json --robot-tag best.tag.json --terrain flat --out runs/best/flat/run01

The tag's id, height and mounting yaw come from the robot's ``robot-tag`` file (``--robot-tag``,
measured once per robot by ``python -m calibration.robot_tag``); a run without one is refused
with the command that makes it. ``--source`` is a video file, a camera index, a device such as
``/dev/video0`` or any OpenCV capture string. With ``--view`` a page on 127.0.0.1 shows the run
live (:mod:`tracking.live`), and its end: the scored fitness and where the files are.

Written into ``--out`` (all at the end, each atomically, nothing if the run fails):
``trajectory.csv`` (5 Hz scored samples), ``frames.csv`` (every frame's raw and smoothed pose),
``fitness.json`` (with the robot's id, the hash of its robot file and the terrain, which
``sim.gap`` ties runs to robots by), ``track.mcap`` (Foxglove: poses, detections, downscaled
frames, metadata) and ``path.png``. Times in the three text files share one clock: seconds
from the run's start (``source_t_s`` is the source's own). Failures (unreadable video, wrong
calibration file, tag never seen) print one line and exit with code 2.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from shared_cpg import RobotFileError, load_robot, robot_sha256
from shared_cpg.cli import OneLineParser, frame_size, number, output_folder
from shared_cpg.outputs import OutputError, OutputFolder, describe_os_error
from shared_cpg.protocol import PHYSICAL_PROTOCOL
from shared_cpg.terrains import TERRAIN_KINDS
from tracking.calibration_files import (
    CalibrationFileError,
    CameraCalibration,
    FloorCalibration,
    load_camera,
    load_floor,
)

from .geometry import TagLocator  # noqa: F401  (re-exported)
from .live import LiveView, ViewError, add_view_options
from .robot_tag import COMMAND as ROBOT_TAG_COMMAND
from .robot_tag import RobotTagError, load_robot_tag
from .run_files import write_outputs
from .source import FrameSource, SourceError
from .tracker import (  # noqa: F401  (the tracker's names, as imported from here before it was split)
    START_MODES,
    FrameRecord,
    TrackedRun,
    TrackingError,
    TrackSettings,
    score_run,
    track_frames,
    track_source,
)
from .trajectory import (  # noqa: F401  (re-exported)
    Gap,
    HeadingTravel,
    Observation,
    Sample,
    find_gaps,
    heading_travel,
    heading_warnings,
    interpolate_pose,
    motion_start,
    reject_outliers,
    resample,
    smooth,
    to_start_frame,
)

#: Target coordinates on the floor, metres from the start (finite, within a 10 m arena).
_COORDINATE = number(-5.0, 5.0)
#: Files :func:`write_outputs` writes; an --out holding other files with these names is refused.
OUTPUT_FILES = ("trajectory.csv", "frames.csv", "track.mcap", "path.png", "fitness.json")
TOOL = "tracking.track"


def parse_targets(values: Sequence[str]) -> tuple[tuple[float, float], ...]:
    """``X,Y`` strings as finite floor coordinates in metres; ValueError names the bad one."""
    targets = []
    for v in values:
        parts = v.split(",")
        if len(parts) != 2:
            raise ValueError(v)
        try:
            targets.append((_COORDINATE.parse(parts[0]), _COORDINATE.parse(parts[1])))
        except argparse.ArgumentTypeError:
            raise ValueError(v) from None
    return tuple(targets)


def _parser() -> OneLineParser:
    replaced = "replaced by --robot-tag FILE (tag id, mounting yaw and height, measured once with: python -m calibration.robot_tag)"
    parser = OneLineParser(
        prog="python -m tracking.track",
        description="Track the robot's AprilTag from the overhead camera, score the run and write its files.",
        hints={
            "--robot": "the robot.json of the robot on the floor",
            "--terrain": f"the floor the run is on ({' or '.join(TERRAIN_KINDS)})",
            "--robot-tag": "the robot's tag mounting (tag id, yaw on the robot, height above the floor), "
            f"measured once with: {ROBOT_TAG_COMMAND}",
        },
        removed={option: replaced for option in ("--tag-id", "--tag-yaw", "--tag-height", "--robot-id")},
    )
    parser.add_argument(
        "--source",
        required=True,
        help="a camera: its index (0), its device (/dev/video0) or an OpenCV capture string; or a video file",
    )
    parser.add_argument(
        "--camera-size",
        type=frame_size,
        metavar="WxH",
        help="frame size asked of a camera (default: the camera calibration's); must be the calibration's",
    )
    parser.add_argument(
        "--camera-fps", type=number(1.0, 240.0), metavar="FPS", help="frame rate asked of a camera (default: its own)"
    )
    parser.add_argument("--camera", required=True, help="camera calibration JSON (python -m calibration.camera)")
    parser.add_argument("--floor", required=True, help="floor calibration JSON (python -m calibration.floor)")
    parser.add_argument(
        "--out", type=output_folder, required=True, help="folder for trajectory.csv, fitness.json, track.mcap, path.png"
    )
    parser.add_argument(
        "--robot", required=True, help="robot.json of the robot on the floor (its id and hash go into fitness.json)"
    )
    parser.add_argument(
        "--robot-tag",
        required=True,
        help="the robot's robot-tag file: tag id, mounting yaw and height, measured once (python -m calibration.robot_tag)",
    )
    parser.add_argument(
        "--terrain", required=True, choices=TERRAIN_KINDS, help="the floor the run is on (recorded for sim.gap)"
    )
    parser.add_argument(
        "--duration",
        type=number(0.0, 3600.0, low_open=True),
        default=PHYSICAL_PROTOCOL.duration_s,
        help=f"run length in seconds (default {PHYSICAL_PROTOCOL.duration_s:g}, SPEC 9)",
    )
    parser.add_argument(
        "--targets",
        nargs="+",
        default=[f"{x:g},{y:g}" for x, y in PHYSICAL_PROTOCOL.targets],
        metavar="X,Y",
        help="targets in the start frame, m (default "
        + " ".join(f"{x:g},{y:g}" for x, y in PHYSICAL_PROTOCOL.targets)
        + ")",
    )
    parser.add_argument(
        "--start",
        choices=START_MODES,
        default="motion",
        help="when the run starts: first motion (default), Enter key, or now",
    )
    add_view_options(
        parser, "camera image, tags, targets, trajectory, status; a video file then plays at its frame rate"
    )
    return parser


def _load(args: argparse.Namespace, targets) -> tuple[Any, Any, TrackSettings, CameraCalibration, FloorCalibration]:
    """The robot, its tag mounting, the run's settings and both calibrations (raises on bad files)."""
    robot = load_robot(args.robot)
    mounting = load_robot_tag(args.robot_tag)
    if mounting.robot_id != robot.id:
        raise RobotTagError(
            args.robot_tag,
            "robot_id",
            f"expected the mounting of robot {robot.id!r} (--robot {args.robot}), got robot {mounting.robot_id!r}'s",
        )
    settings = TrackSettings(
        tag_id=mounting.tag_id,
        tag_height_m=mounting.height_m,
        tag_yaw_rad=mounting.yaw_rad,
        duration_s=args.duration,
        targets=targets,
        start=args.start,
    )
    camera = load_camera(args.camera)
    floor = load_floor(args.floor)
    if settings.tag_id in floor.tags_used:
        raise TrackingError(
            f"--robot-tag: tag {settings.tag_id} of {args.robot_tag} is one of the floor tags of {args.floor}; "
            "expected the robot's own tag id"
        )
    if args.camera_size is not None and tuple(args.camera_size) != tuple(camera.image_size):
        raise SourceError(
            f"--camera-size: expected the size the camera calibration {args.camera} was made at "
            f"({camera.image_size[0]}x{camera.image_size[1]}), got {args.camera_size[0]}x{args.camera_size[1]}"
        )
    return robot, mounting, settings, camera, floor


def _provenance(args: argparse.Namespace, robot: Any, mounting: Any, warnings: list[str]) -> dict[str, Any]:
    return {
        "robot_id": robot.id,
        "robot_sha256": robot_sha256(robot),
        "robot_file": args.robot,
        "terrain": args.terrain,
        "robot_tag": {
            "file": args.robot_tag,
            "tag_id": mounting.tag_id,
            "tag_yaw_rad": mounting.yaw_rad,
            "tag_height_m": mounting.height_m,
        },
        "source": args.source,
        "camera": args.camera,
        "floor": args.floor,
        "warnings": warnings,
    }


def _track_and_write(args, camera, floor, settings, warn: Callable[[str], None], provenance: dict) -> TrackedRun:
    """Track ``--source`` (with the live view if asked for), write the run's files, and tell
    the page how it ended. Raises the one-line errors; OSError when the files cannot be written."""
    with contextlib.ExitStack() as stack:
        view = None
        if args.view:  # a source that cannot be read is refused before the view is announced
            FrameSource(args.source, size=args.camera_size, fps=args.camera_fps).close()
            view = stack.enter_context(LiveView("tracking.track", port=args.view_port))
            print(f"tracking.track: live view on {view.url} (open it in a browser)", file=sys.stderr, flush=True)
        try:
            run = track_source(args.source, camera, floor, settings, view=view, warn=warn,
                               camera_size=args.camera_size, camera_fps=args.camera_fps)  # fmt: skip
            write_outputs(run, args.out, provenance=provenance)
        except (TrackingError, SourceError, OSError) as error:
            if view is not None:
                what = describe_os_error(error) if isinstance(error, OSError) else str(error)
                view.finish({"phase": "stopped"}, f"stopped: {what}", failed=True)
            raise
        if view is not None:
            reached = f"{run.targets_reached} of {len(settings.targets)}"
            view.finish(
                {"phase": "finished", "fitness": round(run.fitness, 4), "targets_reached": reached,
                 "path_length_m": round(run.path_length_m, 3), "results": str(args.out)},
                f"finished: fitness {run.fitness:.4f}, {reached} targets reached; results in {args.out}",
            )  # fmt: skip
    return run


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        targets = parse_targets(args.targets)
    except ValueError:
        print(
            f"--targets: expected X,Y pairs of finite metres from -5 to 5 such as 0.4,0, got {' '.join(args.targets)}",
            file=sys.stderr,
        )
        return 2
    folder = OutputFolder(args.out, tool=TOOL)
    try:  # before the run: a folder that cannot take the results is refused while nothing is lost
        if (Path(args.out) / "fitness.json").exists():
            raise OutputError(
                f"--out {args.out}: holds a finished tracked run (fitness.json); a real run is never replaced"
            )
        folder.check_writable(OUTPUT_FILES)
    except OutputError as error:
        print(error, file=sys.stderr)
        return 2
    warnings: list[str] = []

    def warn(line: str) -> None:
        warnings.append(line)
        print(f"tracking.track: warning: {line}", file=sys.stderr, flush=True)

    try:
        robot, mounting, settings, camera, floor = _load(args, targets)
        run = _track_and_write(args, camera, floor, settings, warn, _provenance(args, robot, mounting, warnings))
    except (CalibrationFileError, SourceError, ViewError, RobotFileError, RobotTagError) as error:
        print(error, file=sys.stderr)
        return 2
    except TrackingError as error:
        print(f"{args.source}: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"--out {args.out}: cannot write the run's files ({describe_os_error(error)})", file=sys.stderr)
        return 1
    folder.record(OUTPUT_FILES)
    detected = sum(r.observation is not None for r in run.frames)
    warn = "" if run.complete else " (the source ended before the run did: missing samples are marked as gaps)"
    print(
        f"tracking.track: run from {run.t0_s:.3f} s of the source (fitness.json's source_t_s); "
        f"fitness {run.fitness:.4f}, {run.targets_reached} targets reached, path {run.path_length_m:.3f} m; "
        f"{detected}/{len(run.frames)} frames with the tag, {len(run.rejected)} outliers, {len(run.gaps)} gaps; "
        f"tracker {run.tracker_fps:.0f} frames/s; wrote {args.out}{warn}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

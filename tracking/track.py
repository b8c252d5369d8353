"""Track a robot's tag with the overhead camera and score the run (SPEC 9, physical protocol).

    python -m tracking.track --source video.mp4 --camera camera.json --floor floor.json \
        --robot best.robot.json --robot-tag best.tag.json --terrain flat --out runs/best/flat/run01

Per frame, the robot's tag36h11 tag is found with pupil-apriltags in a window around its last
place (the whole frame only when it was lost), its corners are undistorted and their rays cut
with the plane of the tag, its height above the floor, using the camera pose of the floor
calibration. The centre of the four floor corners is the robot's position, the direction from
the tag's left edge to its right edge plus the mounting yaw its heading. The tag's id, height
and mounting yaw come from the robot's ``robot-tag`` file (``--robot-tag``, measured once per
robot by ``python -m calibration.robot_tag``); a run without one is refused with the command
that makes it.

The run starts (``--start``) when the robot first moves (``motion``: 1 cm from where it stood),
when Enter is pressed (``key``, live cameras), or at the first detection (``now``); it lasts
``--duration`` seconds. Outliers are rejected, gaps marked, the track smoothed, resampled to
5 Hz, moved into the robot's start frame (origin at its start point, +x along its start
heading, +y to its left, as the simulation's spawn) and scored with
``shared_cpg.point_navigation_fitness`` on ``--targets``.

Settings that look wrong are warned about as soon as that is known: a video too short for a
complete run (at its first frame, or when the run starts), and after the run a heading that
disagrees with the direction of travel for the whole run (a wrong mounting yaw).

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
import math
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from shared_cpg import PHYSICAL_TARGETS, RobotFileError, load_robot, point_navigation_fitness, robot_sha256
from shared_cpg.cli import OneLineParser, frame_size, number, output_folder
from shared_cpg.outputs import OutputError, OutputFolder, describe_os_error
from shared_cpg.protocol import PHYSICAL_PROTOCOL
from shared_cpg.terrains import TERRAIN_KINDS
from shared_cpg.tracked_run import SAMPLE_HZ
from tracking.calibration_files import (
    CalibrationFileError,
    CameraCalibration,
    FloorCalibration,
    load_camera,
    load_floor,
)

from .detect import RegionTracker, TagDetection
from .geometry import TagLocator  # noqa: F401  (re-exported)
from .live import LiveView, TrackingScenes, TrackMoment, ViewError, add_view_options
from .robot_tag import COMMAND as ROBOT_TAG_COMMAND
from .robot_tag import RobotTagError, load_robot_tag
from .run_files import frame_jpeg, write_outputs
from .source import FrameSource, SourceError, is_camera
from .trajectory import (  # noqa: F401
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

START_MODES = ("motion", "key", "now")


class TrackingError(ValueError):
    """A run that cannot be tracked; the message is one line."""


@dataclass(frozen=True)
class TrackSettings:
    """How a run is tracked and scored (defaults: SPEC 9's physical protocol)."""

    tag_id: int = 0
    tag_height_m: float = 0.0603
    tag_yaw_rad: float = 0.0
    duration_s: float = PHYSICAL_PROTOCOL.duration_s
    targets: tuple[tuple[float, float], ...] = PHYSICAL_TARGETS
    start: str = "motion"
    motion_threshold_m: float = 0.01
    max_interval_s: float = 0.1
    image_every_s: float = 0.5
    max_wait_s: float = 120.0


@dataclass(frozen=True)
class FrameRecord:
    """What the tracker saw in one frame."""

    frame: int
    t_s: float
    detection: TagDetection | None
    observation: Observation | None
    detect_ms: float


@dataclass
class TrackedRun:
    """Everything a tracked run produced (plain data)."""

    settings: TrackSettings
    frames: list[FrameRecord]
    kept: list[Observation]
    rejected: list[Observation]
    smoothed: list[Observation]
    gaps: list[Gap]
    t0_s: float
    start: tuple[float, float, float]
    samples: list[Sample]
    fitness: float
    targets_reached: int
    path_length_m: float
    complete: bool
    heading_travel: HeadingTravel = HeadingTravel(0.0, 0.0, 0)
    images: list[tuple[float, bytes]] = field(default_factory=list)
    tracker_fps: float = 0.0


def _check_sizes(camera: CameraCalibration, floor: FloorCalibration, frame: np.ndarray) -> None:
    h, w = frame.shape[:2]
    for what, size in (("camera calibration", camera.image_size), ("floor calibration", floor.image_size)):
        if (w, h) != tuple(size):
            raise TrackingError(f"frames: expected {size[0]}x{size[1]} frames (the {what}'s size), got {w}x{h}")


def track_frames(
    frames: Iterable[tuple[float, np.ndarray]],
    camera: CameraCalibration,
    floor: FloorCalibration,
    settings: TrackSettings,
    *,
    start_event: threading.Event | None = None,
    key_time: list[float] | None = None,
    view: LiveView | None = None,
    last_frame_s: float | None = None,
    warn: Callable[[str], None] | None = None,
) -> tuple[list[FrameRecord], list[tuple[float, bytes]], float]:
    """Detect and locate the tag in every frame until the run is over.

    ``view`` (a :class:`tracking.live.LiveView`) is offered every frame; offering costs a few
    references, the drawing happens on the view's own thread. ``last_frame_s`` (a video's last
    frame time) lets a run that cannot be complete be told through ``warn`` as soon as that is
    known: at the first frame when the video is shorter than a run, else when the run starts.

    Returns:
        (frame records, downscaled JPEGs with their times, tracker throughput in frames/s).
    """
    told: list[str] = []

    def say(line: str) -> None:
        told.append(line)
        if warn is not None:
            warn(line)

    scenes = TrackingScenes(camera, floor, settings, warnings=told) if view is not None else None
    live_start: tuple[float, float, float] | None = None
    tracker = RegionTracker(settings.tag_id)
    locator = TagLocator(camera, floor, height_m=settings.tag_height_m, yaw_rad=settings.tag_yaw_rad)
    records: list[FrameRecord] = []
    images: list[tuple[float, bytes]] = []
    next_image = 0.0
    stop_at = math.inf
    rest: list[Observation] = []
    beyond = 0
    busy_s = 0.0
    for k, (t, frame) in enumerate(frames):
        if k == 0:
            _check_sizes(camera, floor, frame)
            if last_frame_s is not None and last_frame_s - t < settings.duration_s - 1e-6:
                say(
                    f"the video holds {last_frame_s - t:.2f} s of frames, less than a {settings.duration_s:g} s run: "
                    "the run cannot be complete (record the whole run"
                    + (
                        " and a few seconds of the robot standing still before it moves)"
                        if settings.start == "motion"
                        else ")"
                    )
                )
        started = time.perf_counter()
        detection = tracker.update(frame)
        observation = None
        if detection is not None:
            x, y, heading = locator.locate(detection)
            observation = Observation(k, t, x, y, heading)
        elapsed = time.perf_counter() - started
        busy_s += elapsed
        records.append(FrameRecord(k, t, detection, observation, 1000 * elapsed))
        if t >= next_image:
            images.append((t, frame_jpeg(frame, detection)))
            next_image = t + settings.image_every_s
        # When is the run over? Known once the start is: it ends duration_s after it.
        if stop_at == math.inf:
            if settings.start == "now" and observation is not None:
                stop_at = t + settings.duration_s
            elif settings.start == "key" and start_event is not None and start_event.is_set():
                stop_at = (key_time[0] if key_time else t) + settings.duration_s
            elif settings.start == "motion" and observation is not None:
                # the same test as motion_start, online: three poses in a row away or turned
                rest.append(observation)
                if len(rest) > 5:
                    moved = motion_start(rest[:5] + [observation], threshold_m=settings.motion_threshold_m)
                    beyond = beyond + 1 if moved is not None else 0
                    if beyond >= 3:
                        stop_at = t + settings.duration_s
                    rest.pop()
            if stop_at < math.inf:
                live_start = _live_start(settings, rest, observation, records)
                t0 = stop_at - settings.duration_s
                if settings.start == "motion":
                    seen = [r.observation for r in records if r.observation is not None]
                    t0 = motion_start(seen, threshold_m=settings.motion_threshold_m) or t0
                if last_frame_s is not None and settings.duration_s - 1e-6 <= last_frame_s - records[0].t_s:
                    if last_frame_s < t0 + settings.duration_s - 1e-6:
                        say(
                            f"the run starts at {t0:.2f} s of the video and the video ends at {last_frame_s:.2f} s: "
                            f"only {max(0.0, last_frame_s - t0):.2f} of the run's {settings.duration_s:g} s are in it, "
                            "so it will be incomplete"
                            + (
                                " (the robot must stand still for a moment first: record longer before it moves)"
                                if settings.start == "motion"
                                else ""
                            )
                        )
            if stop_at == math.inf and t > settings.max_wait_s:
                break
        if scenes is not None:
            moment = TrackMoment(
                frame,
                None if detection is None else detection.corners_px,
                records,
                len(records),
                t,
                time.monotonic(),
                live_start,
                None if stop_at == math.inf else stop_at - settings.duration_s,
                _phase(settings, stop_at, t),
            )
            view.show_lazy(lambda moment=moment: scenes.scene(moment))
        if t > stop_at + 1.0:
            break
    fps = len(records) / busy_s if busy_s > 0 else 0.0
    return records, images, fps


def _live_start(settings: TrackSettings, rest: list[Observation], observation: Observation | None, records) -> tuple:
    """The start pose as known the moment the run starts (the scored one is refined afterwards)."""
    if settings.start == "motion" and rest:
        return (
            float(np.median([o.x_m for o in rest])),
            float(np.median([o.y_m for o in rest])),
            float(np.angle(np.mean(np.exp(1j * np.array([o.heading_rad for o in rest]))))),
        )
    last = observation or next((r.observation for r in reversed(records) if r.observation is not None), None)
    return (last.x_m, last.y_m, last.heading_rad) if last is not None else None


def _phase(settings: TrackSettings, stop_at: float, t: float) -> str:
    if stop_at == math.inf:
        return {
            "motion": "waiting for the robot to move",
            "key": "waiting for Enter in the tracker's terminal",
            "now": "waiting for the robot's tag",
        }[settings.start]
    return "running" if t <= stop_at else "run over, finishing"


def score_run(records: Sequence[FrameRecord], settings: TrackSettings, *, key_t_s: float | None = None) -> TrackedRun:
    """Outlier rejection, gaps, smoothing, start, 5 Hz resampling and the SPEC 5 score.

    Raises:
        TrackingError: the tag was never seen, or the run never started.
    """
    observations = [r.observation for r in records if r.observation is not None]
    if not observations:
        raise TrackingError(
            f"tag {settings.tag_id}: expected the robot's tag36h11 tag in view, it was never seen in {len(records)} frames"
        )
    kept, rejected = reject_outliers(observations)
    gaps = find_gaps(kept, max_interval_s=settings.max_interval_s)
    smoothed = smooth(kept, gaps)
    if settings.start == "now":
        t0 = smoothed[0].t_s
    elif settings.start == "key":
        if key_t_s is None:
            raise TrackingError("start: expected Enter to be pressed to start the run (--start key), it never was")
        t0 = key_t_s
    else:
        found = motion_start(smoothed, threshold_m=settings.motion_threshold_m)
        if found is None:
            raise TrackingError(
                f"start: expected the robot to move ({settings.motion_threshold_m * 1000:.0f} mm, --start motion), it never did"
            )
        t0 = found
    start = interpolate_pose(smoothed, t0)
    if settings.start == "motion":  # it stood still until t0: where it stood is its start pose
        standing = [o for o in smoothed if t0 - 0.5 <= o.t_s <= t0]
        if len(standing) >= 3:
            start = (
                float(np.median([o.x_m for o in standing])),
                float(np.median([o.y_m for o in standing])),
                float(np.angle(np.mean(np.exp(1j * np.array([o.heading_rad for o in standing]))))),
            )
    resampled = resample(smoothed, gaps, t0_s=t0, duration_s=settings.duration_s, rate_hz=SAMPLE_HZ)
    samples = to_start_frame(resampled, start)
    score = point_navigation_fitness([(s.x_m, s.y_m) for s in samples], settings.targets)
    complete = records[-1].t_s >= t0 + settings.duration_s - 1e-6
    return TrackedRun(
        settings=settings,
        frames=list(records),
        kept=kept,
        rejected=rejected,
        smoothed=smoothed,
        gaps=gaps,
        t0_s=t0,
        start=start,
        samples=samples,
        fitness=score.fitness,
        targets_reached=score.targets_reached,
        path_length_m=score.path_length,
        complete=complete,
        heading_travel=heading_travel(smoothed, t0, settings.duration_s),
    )


# -------------------------------------------------------------------------------------------- CLI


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


def track_source(
    source: str,
    camera: CameraCalibration,
    floor: FloorCalibration,
    settings: TrackSettings,
    *,
    view: LiveView | None = None,
    warn: Callable[[str], None] | None = None,
    camera_size: tuple[int, int] | None = None,
    camera_fps: float | None = None,
) -> TrackedRun:
    """Open ``source``, track it and score the run (no files written); ``warn`` is told of
    settings that look wrong as soon as they are known. A camera is asked for ``camera_size``
    (default: the camera calibration's image size) and ``camera_fps``.

    With a ``view``, a video file plays at its recorded frame rate (as a camera would deliver
    it), so a person watching the page sees the run as it happened.
    """
    size = camera_size if camera_size is not None else (camera.image_size if is_camera(source) else None)
    with FrameSource(source, realtime=view is not None, size=size, fps=camera_fps) as frames:
        event: threading.Event | None = None
        key_time: list[float] = []
        if settings.start == "key":
            if not frames.live:
                raise TrackingError("start: --start key needs a live camera; use motion or now for a video")
            event = threading.Event()
            t_start = time.monotonic()

            def wait_key() -> None:
                input("tracking.track: press Enter to start the run\n")
                key_time.append(time.monotonic() - t_start)
                event.set()

            threading.Thread(target=wait_key, daemon=True).start()
        last_frame_s = (frames.frame_count - 1) / frames.fps if not frames.live and frames.frame_count > 0 else None
        records, images, fps = track_frames(
            frames,
            camera,
            floor,
            settings,
            start_event=event,
            key_time=key_time,
            view=view,
            last_frame_s=last_frame_s,
            warn=warn,
        )
    if not records:
        raise SourceError(f"{source}: source: expected frames, got none")
    run = score_run(records, settings, key_t_s=key_time[0] if key_time else None)
    run.images = images
    run.tracker_fps = fps
    if warn is not None:
        for line in heading_warnings(run):
            warn(line)
    return run


def main(argv: list[str] | None = None) -> int:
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
    args = parser.parse_args(argv)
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
        with contextlib.ExitStack() as stack:
            view = None
            if args.view:  # a source that cannot be read is refused before the view is announced
                FrameSource(args.source, size=args.camera_size, fps=args.camera_fps).close()
                view = stack.enter_context(LiveView("tracking.track", port=args.view_port))
                print(f"tracking.track: live view on {view.url} (open it in a browser)", file=sys.stderr, flush=True)
            if args.camera_size is not None and tuple(args.camera_size) != tuple(camera.image_size):
                raise SourceError(
                    f"--camera-size: expected the size the camera calibration {args.camera} was made at "
                    f"({camera.image_size[0]}x{camera.image_size[1]}), got {args.camera_size[0]}x{args.camera_size[1]}"
                )
            run = track_source(args.source, camera, floor, settings, view=view, warn=warn,
                               camera_size=args.camera_size, camera_fps=args.camera_fps)  # fmt: skip
    except (CalibrationFileError, SourceError, ViewError, RobotFileError, RobotTagError) as error:
        print(error, file=sys.stderr)
        return 2
    except TrackingError as error:
        print(f"{args.source}: {error}", file=sys.stderr)
        return 2
    provenance = {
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
    try:
        write_outputs(run, args.out, provenance=provenance)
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

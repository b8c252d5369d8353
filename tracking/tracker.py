"""The tracker: find the robot's tag in every frame, locate it on the floor and score the run
(SPEC 9, physical protocol). ``python -m tracking.track`` is its command line.

Per frame, the robot's tag36h11 tag is found with pupil-apriltags in a window around its last
place (the whole frame only when it was lost), its corners are undistorted and their rays cut
with the plane of the tag, its height above the floor, using the camera pose of the floor
calibration. The centre of the four floor corners is the robot's position, the direction from
the tag's left edge to its right edge plus the mounting yaw its heading.

The run starts (:attr:`TrackSettings.start`) when the robot first moves (``motion``: 1 cm from
where it stood), when Enter is pressed (``key``, live cameras), or at the first detection
(``now``); it lasts ``duration_s``. Outliers are rejected, gaps marked, the track smoothed,
resampled to 5 Hz, moved into the robot's start frame (origin at its start point, +x along its
start heading, +y to its left, as the simulation's spawn) and scored with
``shared_cpg.point_navigation_fitness``.

Settings that look wrong are told through ``warn`` as soon as that is known: a video too short
for a complete run (at its first frame, or when the run starts), and after the run a heading
that disagrees with the direction of travel (a wrong mounting yaw).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from shared_cpg import PHYSICAL_TARGETS, point_navigation_fitness
from shared_cpg.protocol import PHYSICAL_PROTOCOL
from shared_cpg.tracked_run import SAMPLE_HZ
from tracking.calibration_files import CameraCalibration, FloorCalibration

from .detect import RegionTracker, TagDetection
from .geometry import TagLocator
from .live import LiveView
from .live_scenes import TrackingScenes, TrackMoment
from .run_files import frame_jpeg
from .source import FrameSource, SourceError, is_camera
from .trajectory import (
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


class _RunClock:
    """When the run is over, found online: ``duration_s`` after its start, once that is known.

    The ``motion`` start is :func:`tracking.trajectory.motion_start`'s test done online: three
    poses in a row away from, or turned from, where the robot stood.
    """

    def __init__(
        self, settings: TrackSettings, start_event: threading.Event | None, key_time: list[float] | None
    ) -> None:
        self.settings = settings
        self.start_event = start_event
        self.key_time = key_time
        self.stop_at = math.inf
        self.rest: list[Observation] = []
        self.beyond = 0

    @property
    def started(self) -> bool:
        """Whether the run's start is known."""
        return self.stop_at < math.inf

    def update(self, t: float, observation: Observation | None) -> None:
        """Take the frame at ``t`` (its observation, None where the tag was not found)."""
        settings = self.settings
        if settings.start == "now" and observation is not None:
            self.stop_at = t + settings.duration_s
        elif settings.start == "key" and self.start_event is not None and self.start_event.is_set():
            self.stop_at = (self.key_time[0] if self.key_time else t) + settings.duration_s
        elif settings.start == "motion" and observation is not None:
            self.rest.append(observation)
            if len(self.rest) > 5:
                moved = motion_start(self.rest[:5] + [observation], threshold_m=settings.motion_threshold_m)
                self.beyond = self.beyond + 1 if moved is not None else 0
                if self.beyond >= 3:
                    self.stop_at = t + settings.duration_s
                self.rest.pop()


def _warn_short_video(settings: TrackSettings, t: float, last_frame_s: float | None, say: Callable) -> None:
    """Tell, at the first frame (time ``t``), a video shorter than a run."""
    if last_frame_s is not None and last_frame_s - t < settings.duration_s - 1e-6:
        say(
            f"the video holds {last_frame_s - t:.2f} s of frames, less than a {settings.duration_s:g} s run: "
            "the run cannot be complete (record the whole run"
            + (" and a few seconds of the robot standing still before it moves)" if settings.start == "motion" else ")")
        )


def _warn_late_start(
    settings: TrackSettings, records: list[FrameRecord], stop_at: float, last_frame_s: float | None, say: Callable
) -> None:
    """Tell, when the run starts, a video long enough for a run that ends before this one does."""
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


def _locate_frame(
    k: int, t: float, frame: np.ndarray, tracker: RegionTracker, locator: TagLocator
) -> tuple[FrameRecord, float]:
    """Find and locate the tag in frame ``k``: (its record, the seconds that took)."""
    started = time.perf_counter()
    detection = tracker.update(frame)
    observation = None
    if detection is not None:
        x, y, heading = locator.locate(detection)
        observation = Observation(k, t, x, y, heading)
    elapsed = time.perf_counter() - started
    return FrameRecord(k, t, detection, observation, 1000 * elapsed), elapsed


def _offer_frame(
    view: LiveView,
    scenes: TrackingScenes,
    frame: np.ndarray,
    records: list[FrameRecord],
    live_start: tuple | None,
    stop_at: float,
    settings: TrackSettings,
) -> None:
    """Offer the view the latest frame; its scene is drawn on the view's thread."""
    detection, t = records[-1].detection, records[-1].t_s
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
    clock = _RunClock(settings, start_event, key_time)
    records: list[FrameRecord] = []
    images: list[tuple[float, bytes]] = []
    next_image = 0.0
    busy_s = 0.0
    for k, (t, frame) in enumerate(frames):
        if k == 0:
            _check_sizes(camera, floor, frame)
            _warn_short_video(settings, t, last_frame_s, say)
        record, elapsed = _locate_frame(k, t, frame, tracker, locator)
        busy_s += elapsed
        records.append(record)
        if t >= next_image:
            images.append((t, frame_jpeg(frame, record.detection)))
            next_image = t + settings.image_every_s
        if not clock.started:
            clock.update(t, record.observation)
            if clock.started:
                live_start = _live_start(settings, clock.rest, record.observation, records)
                _warn_late_start(settings, records, clock.stop_at, last_frame_s, say)
            elif t > settings.max_wait_s:
                break
        if scenes is not None:
            _offer_frame(view, scenes, frame, records, live_start, clock.stop_at, settings)
        if t > clock.stop_at + 1.0:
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

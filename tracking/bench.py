"""Accuracy and speed of the overhead tracker, measured on the digital twin.

    python -m tracking.bench [--robot examples/snake.robot.json] [--duration 8]

Renders a 1280x720, 30 fps overhead video of a robot simulated in MuJoCo (a tag on its core,
floor tags, lens distortion, noise, blur, uneven light; the robot hidden for 10 frames), then:

* calibrates the floor from the video and tracks it with ``tracking.track``; prints the median
  and maximum position error (mm) and heading error (degrees) of every tracked frame against
  the twin's ground truth, and whether the hidden frames form a marked gap;
* times the tracker on the decoded frames three ways in the same run: following the tag in a
  window around its last place (what ``tracking.track`` does), and detecting in the whole
  frame at decimation 2 and 1, each as frames per second and as a multiple of a 30 fps feed;
  plus the decoding rate of the video itself.

The thresholds the tests hold the tracker to are :data:`MAX_MEDIAN_ERROR_MM`,
:data:`MAX_ERROR_MM` and :data:`MAX_HEADING_ERROR_DEG`.
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from shared_cpg.cli import OneLineParser, number, output_folder

if TYPE_CHECKING:
    from tracking.track import TrackedRun
    from tracking.twin import Pose, TwinVideo

MAX_MEDIAN_ERROR_MM = 5.0
MAX_ERROR_MM = 20.0
MAX_HEADING_ERROR_DEG = 3.0
FEED_FPS = 30.0


@dataclass(frozen=True)
class Accuracy:
    """Tracked frames against the twin's truth (floor frame)."""

    frames_compared: int
    median_error_mm: float
    max_error_mm: float
    median_heading_error_deg: float
    max_heading_error_deg: float
    hidden_frames: int
    hidden_frames_in_gaps: int
    max_step_mm: float


def accuracy(run: TrackedRun, truth: Sequence[tuple[Pose, bool]]) -> Accuracy:
    """Compare a :class:`tracking.track.TrackedRun` with ``[(Pose, visible), ...]`` per frame.

    ``max_step_mm`` is the largest distance between consecutive smoothed poses that no marked
    gap separates: a track that jumps (instead of leaving a gap) shows it here.
    """
    errors, headings = [], []
    for o in run.smoothed:
        pose, _ = truth[o.frame]
        errors.append(1000 * math.hypot(o.x_m - pose.x_m, o.y_m - pose.y_m))
        headings.append(math.degrees(abs(math.remainder(o.heading_rad - pose.heading_rad, 2 * math.pi))))
    hidden = [k for k, (_, visible) in enumerate(truth) if not visible and k < len(run.frames)]
    t = {r.frame: r.t_s for r in run.frames}
    in_gap = sum(any(g.after_s < t[k] < g.before_s for g in run.gaps) for k in hidden)
    cuts = {g.after_s for g in run.gaps}
    steps = [
        1000 * math.hypot(b.x_m - a.x_m, b.y_m - a.y_m)
        for a, b in zip(run.smoothed, run.smoothed[1:], strict=False)
        if a.t_s not in cuts
    ]
    return Accuracy(
        len(errors),
        float(np.median(errors)),
        float(np.max(errors)),
        float(np.median(headings)),
        float(np.max(headings)),
        len(hidden),
        in_gap,
        float(max(steps, default=0.0)),
    )


def make_twin_run(
    folder: Path,
    *,
    robot_path: str | None,
    duration_s: float = 8.0,
    fps: float = 30.0,
    hidden: range = range(0),
    start: tuple[float, float, float] = (-0.3, 0.2, 0.4),
    lead_in_s: float = 1.0,
    seed: int = 0,
    noise_sigma: float = 2.5,
    blur_sigma_px: float = 0.7,
    image_size: tuple[int, int] = (1280, 720),
    suffix: str = ".mp4",
    progress: Callable[[int, int], None] | None = None,
) -> TwinVideo:
    """Render a twin video (simulated robot, or a scripted path when ``robot_path`` is None) and
    write ``camera.json`` / ``floor_layout.json`` beside it; returns the TwinVideo."""
    from tracking.calibration_files import save_camera, save_layout
    from tracking.twin import (
        Imaging,
        Pose,
        TwinRenderer,
        default_arena,
        place_on_floor,
        render_video,
        scripted_poses,
        simulated_poses,
    )

    arena = default_arena(image_size=image_size)
    if robot_path:
        from shared_cpg import load_robot

        local = simulated_poses(load_robot(robot_path), duration_s=duration_s, fps=fps)
    else:
        local = scripted_poses(duration_s, fps)
    poses = place_on_floor(local, start=Pose(0.0, *start))
    folder.mkdir(parents=True, exist_ok=True)
    renderer = TwinRenderer(arena, Imaging(noise_sigma=noise_sigma, blur_sigma_px=blur_sigma_px, seed=seed))
    video = render_video(
        folder / f"video{suffix}",
        renderer,
        poses,
        fps=fps,
        hidden_frames=hidden,
        lead_in_frames=round(lead_in_s * fps),
        progress=progress,
    )
    save_camera(arena.camera, folder / "camera.json")
    save_layout(arena.layout, folder / "floor_layout.json")
    return video


def throughput(frames: list[np.ndarray], tag_id: int) -> dict[str, float]:
    """Frames per second of window tracking and of whole-frame detection (decimation 2 and 1)."""
    from tracking.detect import RegionTracker, detect_tags, make_detector

    results = {}
    tracker = RegionTracker(tag_id)
    t = time.perf_counter()
    for f in frames:
        tracker.update(f)
    results["window tracking (tracking.track)"] = len(frames) / (time.perf_counter() - t)
    for decimate in (2.0, 1.0):
        detector = make_detector(decimate=decimate)
        subset = frames[: max(len(frames) // 3, 10)]
        t = time.perf_counter()
        for f in subset:
            detect_tags(f, detector)
        results[f"whole frame, decimate {decimate:g}"] = len(subset) / (time.perf_counter() - t)
    return results


def occlusion(frames: list[np.ndarray], tag_id: int, *, start: int, length: int) -> dict[str, dict[str, float]]:
    """The search while the tag is hidden: the frames ``start`` to ``start + length`` with the
    tag blacked out (a hand over it, where a first pass found it), tracked with the whole frame
    searched on every lost frame (the search before 2026-12-24, ``full_every=1``) and with
    today's (a growing window around where it was last seen, the whole frame every 4th lost
    frame). Per policy: mean and worst milliseconds per hidden frame, whole-frame detector runs
    during the hidden frames, and frames until the tag was found again after it came back."""
    from tracking.detect import RegionTracker

    first = RegionTracker(tag_id)
    places = [first.update(f) for f in frames]
    hidden = []
    for k, f in enumerate(frames):
        d = places[k]
        if start <= k < start + length and d is not None:
            f = f.copy()
            lo, hi = d.corners_px.min(axis=0) - d.size_px, d.corners_px.max(axis=0) + d.size_px
            f[max(int(lo[1]), 0) : int(hi[1]), max(int(lo[0]), 0) : int(hi[0])] = 0
        hidden.append(f)
    out = {}
    for name, options in (("whole frame every lost frame (before)", {"full_every": 1}),
                          ("window first, then the whole frame (today)", {})):  # fmt: skip
        tracker = RegionTracker(tag_id, **options)
        costs, back, searches = [], None, 0
        for k, f in enumerate(hidden):
            t = time.perf_counter()
            done = tracker.full_searches
            hit = tracker.update(f)
            spent = time.perf_counter() - t
            if start <= k < start + length:
                costs.append(spent)
                searches += tracker.full_searches - done
            elif k >= start + length and back is None and hit is not None:
                back = k - (start + length)
        out[name] = {"mean_ms": 1000 * float(np.mean(costs)), "max_ms": 1000 * float(np.max(costs)),
                     "frames_to_find_again": float("nan") if back is None else float(back),
                     "whole_frame_searches": float(searches)}  # fmt: skip
    return out


def _parser() -> OneLineParser:
    """The command line of ``python -m tracking.bench``."""
    parser = OneLineParser(prog="python -m tracking.bench", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--robot",
        default="examples/snake.robot.json",
        help="robot.json to simulate (default examples/snake.robot.json)",
    )
    parser.add_argument(
        "--duration",
        type=number(0.0, 600.0, low_open=True),
        default=8.0,
        help="seconds of motion to render (default 8)",
    )
    parser.add_argument("--keep", type=output_folder, help="keep the rendered video and outputs in this folder")
    parser.add_argument("--noise", type=number(0.0, 100.0), default=2.5, help="sensor noise, grey levels (default 2.5)")
    parser.add_argument("--blur", type=number(0.0, 20.0), default=0.7, help="optical blur sigma, pixels (default 0.7)")
    return parser


def _ok(good: bool) -> str:
    """A limit's verdict: "ok" or "FAIL"."""
    return "ok" if good else "FAIL"


def _good(acc: Accuracy) -> bool:
    """Whether the tracked frames are within the accuracy limits."""
    return (
        acc.median_error_mm <= MAX_MEDIAN_ERROR_MM
        and acc.max_error_mm <= MAX_ERROR_MM
        and acc.max_heading_error_deg <= MAX_HEADING_ERROR_DEG
    )


def _print_accuracy(acc: Accuracy, run: TrackedRun, tag_height_m: float) -> None:
    """Print the tracked frames' errors against the limits, and the run's score."""
    print(f"accuracy over {acc.frames_compared} tracked frames (tag {tag_height_m * 1000:.1f} mm above the floor):")
    print(
        f"  position error  median {acc.median_error_mm:6.2f} mm (limit {MAX_MEDIAN_ERROR_MM:g}) {_ok(acc.median_error_mm <= MAX_MEDIAN_ERROR_MM)}"
        f"   max {acc.max_error_mm:6.2f} mm (limit {MAX_ERROR_MM:g}) {_ok(acc.max_error_mm <= MAX_ERROR_MM)}"
    )
    print(
        f"  heading error   median {acc.median_heading_error_deg:6.2f} deg             max {acc.max_heading_error_deg:6.2f} deg (limit {MAX_HEADING_ERROR_DEG:g}) {_ok(acc.max_heading_error_deg <= MAX_HEADING_ERROR_DEG)}"
    )
    print(
        f"  hidden frames   {acc.hidden_frames} hidden, {acc.hidden_frames_in_gaps} inside a marked gap; largest step between consecutive tracked frames outside gaps {acc.max_step_mm:.1f} mm"
    )
    print(
        f"  run: fitness {run.fitness:.4f}, {run.targets_reached} targets, path {run.path_length_m:.3f} m, {len(run.gaps)} gap(s), {len(run.rejected)} outliers"
    )


def _print_throughput(frames: list[np.ndarray], tag_id: int, decode_fps: float) -> None:
    """Time the tracker on the decoded frames and print each way's rate against a live feed."""
    rates = throughput(frames, tag_id)
    window = rates["window tracking (tracking.track)"]
    print(f"throughput on this machine ({len(frames)} frames 1280x720; a live feed is {FEED_FPS:g} fps):")
    print(f"  {'video decoding (mp4v)':36s} {decode_fps:7.1f} frames/s  {decode_fps / FEED_FPS:5.1f} x real time")
    for name, fps in rates.items():
        print(
            f"  {name:36s} {fps:7.1f} frames/s  {fps / FEED_FPS:5.1f} x real time  ({window / fps:4.1f}x slower than window tracking)"
            if fps != window
            else f"  {name:36s} {fps:7.1f} frames/s  {fps / FEED_FPS:5.1f} x real time"
        )
    both = 1.0 / (1.0 / decode_fps + 1.0 / window)
    print(f"  {'decode + window tracking':36s} {both:7.1f} frames/s  {both / FEED_FPS:5.1f} x real time")


def _print_occlusion(frames: list[np.ndarray], tag_id: int) -> None:
    """Time the search while the tag is hidden, both ways, and print them side by side."""
    length = min(60, len(frames) // 3)
    costs = occlusion(frames, tag_id, start=len(frames) // 3, length=length)
    before, now = costs.values()
    print(f"the tag hidden for {length} frames (a {1000 / FEED_FPS:.0f} ms budget a frame at {FEED_FPS:g} fps):")
    for name, c in costs.items():
        print(
            f"  {name:38s} mean {c['mean_ms']:6.1f} ms, worst {c['max_ms']:6.1f} ms a hidden frame; "
            f"found again {c['frames_to_find_again']:.0f} frame(s) after it came back"
        )
    print(f"  mean cost of a hidden frame, today's against before: {now['mean_ms'] / before['mean_ms']:.2f}x")


def _decoded(path: Path) -> tuple[list[np.ndarray], float]:
    """Every frame of the video at ``path``, and the rate they were decoded at (frames/s)."""
    from tracking.source import FrameSource

    frames = []
    t = time.perf_counter()
    with FrameSource(str(path)) as source:
        for _, f in source:
            frames.append(f)
    return frames, len(frames) / (time.perf_counter() - t)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)

    from tracking.calibration_files import load_camera
    from tracking.floor_calibration import calibrate_floor_from_source
    from tracking.track import TrackSettings, track_source

    folder = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="tracking-bench-"))
    t = time.perf_counter()
    hidden = range(120, 130)
    from tracking.twin import print_progress

    video = make_twin_run(
        folder,
        robot_path=args.robot,
        duration_s=args.duration,
        hidden=hidden,
        noise_sigma=args.noise,
        blur_sigma_px=args.blur,
        progress=print_progress,
    )
    render_s = time.perf_counter() - t
    print(
        f"twin: {len(video.poses)} frames 1280x720 of {args.robot} (noise {args.noise:g} grey levels, blur {args.blur:g} px) "
        f"rendered in {render_s:.1f} s -> {video.path}"
    )
    camera = load_camera(folder / "camera.json")
    from tracking.calibration_files import load_layout

    floor = calibrate_floor_from_source(str(video.path), camera, load_layout(folder / "floor_layout.json"))
    print(
        f"floor calibration: {len(floor.tags_used)} tags, corner residual median {floor.residual_mm_median:.2f} mm, max {floor.residual_mm_max:.2f} mm"
    )
    settings = TrackSettings(duration_s=args.duration - 0.5)
    run = track_source(str(video.path), camera, floor, settings)
    acc = accuracy(run, list(zip(video.poses, video.visible, strict=True)))
    _print_accuracy(acc, run, settings.tag_height_m)
    frames, decode_fps = _decoded(video.path)
    _print_throughput(frames, settings.tag_id, decode_fps)
    _print_occlusion(frames, settings.tag_id)
    print(f"outputs: {folder}")
    return 0 if _good(acc) else 1


if __name__ == "__main__":
    sys.exit(main())

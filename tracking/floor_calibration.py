"""Floor calibration: where the overhead camera is, from tag36h11 tags at known floor places.

The tags of a ``floor-layout`` file are found in a few frames (their corners averaged over the
frames), and two things are fitted on the undistorted corners:

* the camera's pose over the floor (``cv2.solvePnP``, planar IPPE then Levenberg-Marquardt),
  which lets the tracker cut a pixel's ray with the plane of the robot's tag, h above the floor
  (``tracking.geometry``). A homography fitted at floor height would be off by about
  h * d / H for a point d from the image centre seen from height H (28 mm median for a tag
  8 cm up, docs/field-notes.md);
* the pixel -> floor-metres homography at floor height on undistorted pixels, kept in the file
  for tools that only need the floor.

The residuals (known corner place vs where the fitted pose puts its pixel) are reported and
stored; a fit worse than ``--max-residual-mm`` is refused.

    python -m calibration.floor --source floor.png --camera camera.json --layout floor_layout.json --out floor.json
"""

from __future__ import annotations

import contextlib
import math
import sys
import threading
from collections.abc import Callable, Iterable

import cv2
import numpy as np

from shared_cpg.cli import OneLineParser, integer, number, output_file
from shared_cpg.outputs import json_of_format

from .calibration_files import (
    FLOOR_FORMAT,
    CalibrationFileError,
    CameraCalibration,
    FloorCalibration,
    FloorLayout,
    load_camera,
    load_layout,
    save_floor,
)
from .detect import detect_tags, make_detector
from .geometry import pixels_to_floor, undistort_pixels
from .live import LiveView, ViewError, add_view_options
from .live_scenes import FloorScenes
from .source import FrameSource, SourceError

MIN_TAGS = 3


class FloorCalibrationError(ValueError):
    """The floor could not be calibrated from these frames; the message is one line."""


def observe_floor_tags(
    frames: Iterable[np.ndarray], layout: FloorLayout, *, on_frame: Callable[[np.ndarray, list], None] | None = None
) -> dict[int, np.ndarray]:
    """Median corners (4, 2) of every layout tag seen in the frames, by tag id.

    ``on_frame(frame, detections)`` is called for every frame (the live view)."""
    wanted = {t.id for t in layout.tags}
    detector = make_detector(decimate=1.0)
    seen: dict[int, list[np.ndarray]] = {}
    for frame in frames:
        found = detect_tags(frame, detector)
        if on_frame is not None:
            on_frame(frame, found)
        for d in found:
            if d.tag_id in wanted:
                seen.setdefault(d.tag_id, []).append(d.corners_px)
    return {tag_id: np.median(np.stack(c), axis=0) for tag_id, c in sorted(seen.items())}


def fit_floor(
    camera: CameraCalibration, layout: FloorLayout, observed: dict[int, np.ndarray], *, image_size: tuple[int, int]
) -> FloorCalibration:
    """Fit the camera's floor pose and the floor homography to observed tag corners.

    Raises:
        FloorCalibrationError: fewer than :data:`MIN_TAGS` layout tags observed, or frames of
            another size than the camera calibration's.
    """
    if tuple(image_size) != tuple(camera.image_size):
        raise FloorCalibrationError(
            f"frames are {image_size[0]}x{image_size[1]} but the camera calibration is for "
            f"{camera.image_size[0]}x{camera.image_size[1]}; calibrate the camera at this resolution"
        )
    by_id = {t.id: t for t in layout.tags}
    ids = [i for i in observed if i in by_id]
    if len(ids) < MIN_TAGS:
        expected = ", ".join(str(t.id) for t in layout.tags)
        raise FloorCalibrationError(
            f"expected at least {MIN_TAGS} of the floor tags ({expected}) in view, found {len(ids)}"
            + (f" ({', '.join(map(str, ids))})" if ids else "")
        )
    object_points = np.concatenate([layout.corners_m(by_id[i]) for i in ids])
    image_points = np.concatenate([observed[i] for i in ids])
    ok, rvec, tvec = cv2.solvePnP(object_points, image_points, camera.K, camera.dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise FloorCalibrationError("solvePnP found no camera pose for the floor tags")
    rvec, tvec = cv2.solvePnPRefineLM(object_points, image_points, camera.K, camera.dist, rvec, tvec)
    H, _ = cv2.findHomography(undistort_pixels(camera, image_points), object_points[:, :2], 0)
    draft = FloorCalibration(
        image_size=tuple(image_size),  # type: ignore[arg-type]
        rvec=tuple(float(v) for v in rvec.ravel()),  # type: ignore[arg-type]
        tvec=tuple(float(v) for v in tvec.ravel()),  # type: ignore[arg-type]
        homography=tuple(tuple(float(v) for v in row) for row in H / H[2, 2]),  # type: ignore[arg-type]
        residual_mm_median=0.0,
        residual_mm_max=0.0,
        tags_used=tuple(ids),
    )
    residual = 1000 * np.linalg.norm(pixels_to_floor(camera, draft, image_points) - object_points[:, :2], axis=1)
    return FloorCalibration(
        draft.image_size,
        draft.rvec,
        draft.tvec,
        draft.homography,
        float(np.median(residual)),
        float(residual.max()),
        draft.tags_used,
        tuple((i, tuple((float(x), float(y)) for x, y, _ in layout.corners_m(by_id[i]))) for i in ids),
    )


def likely_cause(camera: CameraCalibration, layout: FloorLayout, observed: dict[int, np.ndarray]) -> str | None:
    """Why the layout's tags do not fit the image, when one reason explains it; else None.

    The tags' centres do not depend on their yaws or their size, so a floor homography fitted on
    the centres alone (RANSAC, 2 cm: a misplaced tag is an outlier) measures, for every tag,
    where it lies, how it is turned and how big it is, to compare with the layout.
    """
    by_id = {t.id: t for t in layout.tags}
    ids = [i for i in observed if i in by_id]
    if len(ids) < 4:
        return None
    centres_px = undistort_pixels(camera, np.array([observed[i].mean(axis=0) for i in ids]))
    centres_m = np.array([(by_id[i].x_m, by_id[i].y_m) for i in ids])
    H, inliers = cv2.findHomography(centres_px, centres_m, cv2.RANSAC, 0.02)
    if H is None or int(inliers.sum()) < 4:
        return None
    causes = []
    sizes = []
    for i, inlier in zip(ids, inliers.ravel(), strict=True):
        tag = by_id[i]
        corners = cv2.perspectiveTransform(undistort_pixels(camera, observed[i]).reshape(-1, 1, 2), H).reshape(-1, 2)
        centre = corners.mean(axis=0)
        if not inlier:
            causes.append(
                f"tag {i} lies {100 * np.hypot(*(centre - (tag.x_m, tag.y_m))):.0f} cm from its layout place "
                f"(seen near x_m {centre[0]:.2f}, y_m {centre[1]:.2f}; layout {tag.x_m:g}, {tag.y_m:g})"
            )
            continue
        forward = (corners[1] + corners[2] - corners[0] - corners[3]) / 2
        seen_yaw = math.atan2(forward[1], forward[0])
        off = math.remainder(seen_yaw - tag.yaw_rad, 2 * math.pi)
        if abs(off) > math.radians(5):
            causes.append(
                f"tag {i}'s corners fit turned by {math.degrees(off):+.0f} degrees: its yaw_rad is probably "
                f"{round(math.remainder(seen_yaw, 2 * math.pi), 3) + 0.0:.3f}, not {tag.yaw_rad:g}"
            )
        sizes.append(float(np.mean(np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1))))
    if not causes and sizes:
        seen = float(np.median(sizes))
        if abs(seen / layout.tag_size_m - 1) > 0.03:
            causes.append(f"the tags' black squares measure about {seen:.3f} m, not tag_size_m {layout.tag_size_m:g}")
    return "; ".join(causes) if causes else None


def calibrate_floor_from_source(
    source: str,
    camera: CameraCalibration,
    layout: FloorLayout,
    *,
    frames: int = 10,
    view: LiveView | None = None,
    cause: list[str | None] | None = None,
) -> FloorCalibration:
    """Read up to ``frames`` frames from ``source`` and fit the floor; ``cause`` (a list) gets
    :func:`likely_cause` of the fit appended.

    With a ``view`` and a live camera, frames are shown with the tags found until Enter is
    pressed (to aim the camera), then the calibration frames are taken; the fitted floor is
    shown at the end.
    """
    scenes = FloorScenes(camera, layout) if view is not None else None
    grabbed = []
    with FrameSource(source) as src:
        if scenes is not None and src.live:
            _preview(src, view, scenes)

        def show(frame: np.ndarray, detections: list) -> None:
            if scenes is not None:
                view.show(scenes.scene(frame, detections, phase="taking the calibration frames"))

        for _, frame in src:
            grabbed.append(frame)
            if len(grabbed) >= frames:
                break
    if not grabbed:
        raise SourceError(f"{source}: source: expected at least one frame, got none")
    h, w = grabbed[0].shape[:2]
    last: list = []
    observed = observe_floor_tags(grabbed, layout, on_frame=lambda f, d: (last.clear(), last.append(d), show(f, d)))
    floor = fit_floor(camera, layout, observed, image_size=(w, h))
    if cause is not None:
        cause.append(likely_cause(camera, layout, observed))
    if scenes is not None:
        view.show(scenes.scene(grabbed[-1], last[0] if last else [], phase="fitted", floor=floor))
    return floor


def _preview(src: FrameSource, view: LiveView, scenes: FloorScenes) -> None:
    """Show the live camera with the tags found until Enter is pressed."""
    pressed = threading.Event()

    def wait() -> None:
        try:
            input("calibration.floor: aim the camera (live view), then press Enter to calibrate\n")
        except EOFError:
            pass
        pressed.set()

    threading.Thread(target=wait, daemon=True).start()
    detector = make_detector(decimate=2.0)
    for _, frame in src:
        view.show(scenes.scene(frame, detect_tags(frame, detector), phase="aiming: press Enter to calibrate"))
        if pressed.is_set():
            return


def _parser() -> OneLineParser:
    """The command line of ``python -m calibration.floor``."""
    parser = OneLineParser(
        prog="python -m calibration.floor",
        description="Find the floor tags and fit the camera's pose over the floor (pixel -> floor metres).",
    )
    parser.add_argument("--source", required=True, help="camera index, video file, image file or folder of images")
    parser.add_argument("--camera", required=True, help="camera calibration (python -m calibration.camera)")
    parser.add_argument("--layout", required=True, help="floor-layout JSON: the tags' ids, places and size")
    parser.add_argument(
        "--out",
        type=output_file("a floor calibration", json_of_format(FLOOR_FORMAT)),
        default="floor.json",
        help="floor calibration to write (default floor.json)",
    )
    parser.add_argument(
        "--frames", type=integer(1, 10_000), default=10, help="frames to average the tag corners over (default 10)"
    )
    parser.add_argument(
        "--max-residual-mm",
        type=number(0.0, 1000.0, low_open=True),
        default=10.0,
        help="refuse a fit worse than this (default 10 mm)",
    )
    add_view_options(
        parser, "the floor tags found, then the fitted floor; with a camera, aim it there and press Enter to calibrate"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        camera = load_camera(args.camera)
        layout = load_layout(args.layout)
        with contextlib.ExitStack() as stack:
            view = None
            if args.view:  # a source that cannot be read is refused before the view is announced
                FrameSource(args.source).close()
                view = stack.enter_context(LiveView("calibration.floor", port=args.view_port))
                print(f"calibration.floor: live view on {view.url} (open it in a browser)", file=sys.stderr, flush=True)
            floor_cause: list[str | None] = []
            try:
                floor = calibrate_floor_from_source(
                    args.source, camera, layout, frames=max(args.frames, 1), view=view, cause=floor_cause
                )
            except (SourceError, FloorCalibrationError) as error:
                if view is not None:
                    view.finish({"phase": "stopped"}, f"stopped: {error}", failed=True)
                raise
            if view is not None:
                fits = floor.residual_mm_max <= args.max_residual_mm
                view.finish(
                    {"phase": "fitted" if fits else "refused"},
                    f"fitted: corner residual max {floor.residual_mm_max:.2f} mm"
                    + (
                        f"; writing {args.out}"
                        if fits
                        else f", over --max-residual-mm {args.max_residual_mm}: not written"
                    ),
                    failed=not fits,
                )
            if view is not None and sys.stdin.isatty():
                input("calibration.floor: the fitted floor is on the live view; press Enter to finish\n")
    except (CalibrationFileError, SourceError, ViewError) as error:
        print(error, file=sys.stderr)
        return 2
    except FloorCalibrationError as error:
        print(f"{args.source}: floor: {error}", file=sys.stderr)
        return 2
    height = floor.camera_position_m[2]
    summary = (
        f"{len(floor.tags_used)} tags ({', '.join(map(str, floor.tags_used))}), camera {height:.3f} m above the floor, "
        f"corner residual median {floor.residual_mm_median:.2f} mm, max {floor.residual_mm_max:.2f} mm"
    )
    if floor.residual_mm_max > args.max_residual_mm:
        cause = floor_cause[0] if floor_cause else None
        advice = f"likely cause: {cause}" if cause else "check the layout file's tag places, yaws and size"
        print(
            f"{args.source}: floor: residual {floor.residual_mm_max:.1f} mm exceeds --max-residual-mm {args.max_residual_mm}; "
            f"{advice} ({summary})",
            file=sys.stderr,
        )
        return 2
    save_floor(floor, args.out)
    print(f"calibration.floor: {summary}; wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

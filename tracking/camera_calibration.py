"""Camera calibration: intrinsics and lens distortion from views of a chessboard or ChArUco board.

    python -m calibration.camera --source images/ --board chessboard --squares 10x7 --square 0.025 --out camera.json
    python -m calibration.camera --source 0 --board charuco --squares 7x5 --square 0.04 --marker 0.03

The board is found in every frame of the source (for a video or a camera, at most one view per
``--every`` seconds, up to ``--max-views``), its corners refined to sub-pixel accuracy
(``findChessboardCornersSB``, or the ChArUco corners interpolated from the markers), and
``cv2.calibrateCamera`` fits the camera matrix and five distortion coefficients (k1 k2 p1 p2
k3). The RMS reprojection error says how well one camera model explains all views: a
calibration worse than ``--max-rms`` (1 px) is refused with one line and exit code 2, and
nothing is written (a blurred, moving or bent board, or frames from two cameras, do this).

``--squares`` counts squares (columns x rows), not inner corners; a chessboard of 10 x 7
squares has 9 x 6 inner corners.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from shared_cpg.cli import OneLineParser, integer, number, output_file
from shared_cpg.outputs import json_of_format

from .calibration_files import CAMERA_FORMAT, CameraCalibration, save_camera
from .source import FrameSource, SourceError

BOARDS = ("chessboard", "charuco")
MIN_VIEWS = 5


class CameraCalibrationError(ValueError):
    """The camera could not be calibrated well enough; the message is one line."""


@dataclass(frozen=True)
class BoardSpec:
    """A calibration board: ``squares`` = (columns, rows) of squares, sizes in metres."""

    kind: str = "chessboard"
    squares: tuple[int, int] = (10, 7)
    square_m: float = 0.025
    marker_m: float = 0.018
    dictionary: str = "DICT_5X5_100"

    def charuco(self) -> cv2.aruco.CharucoBoard:
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(self.squares, self.square_m, self.marker_m, dictionary)

    def describe(self) -> dict:
        d = {"kind": self.kind, "squares": list(self.squares), "square_m": self.square_m}
        if self.kind == "charuco":
            d.update(marker_m=self.marker_m, dictionary=self.dictionary)
        return d


class BoardFinder:
    """Finds a board's corners in grey frames: (object points (N, 3), image points (N, 2)) or None."""

    def __init__(self, spec: BoardSpec):
        self.spec = spec
        if spec.kind == "charuco":
            self.board = spec.charuco()
            self.detector = cv2.aruco.CharucoDetector(self.board)
        else:
            nx, ny = spec.squares[0] - 1, spec.squares[1] - 1
            grid = np.mgrid[0:nx, 0:ny].T.reshape(-1, 2)
            self.object_points = np.column_stack([grid * spec.square_m, np.zeros(len(grid))]).astype(np.float32)

    def find(self, gray: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        return self.search(gray)[0]

    def search(self, gray: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray] | None, str]:
        """(the board's points or None, why it was not found: "" when it was)."""
        if self.spec.kind == "charuco":
            corners, ids, _, _ = self.detector.detectBoard(gray)
            count = 0 if ids is None else len(ids)
            if count < 6:
                return None, (
                    f"{count} ChArUco corners found, expected at least 6 "
                    f"(check --squares, --marker and --dictionary {self.spec.dictionary})"
                )
            obj, img = self.board.matchImagePoints(corners, ids)
            return (obj.reshape(-1, 3).astype(np.float32), img.reshape(-1, 2).astype(np.float32)), ""
        pattern = (self.spec.squares[0] - 1, self.spec.squares[1] - 1)
        found, corners = cv2.findChessboardCornersSB(
            gray, pattern, flags=cv2.CALIB_CB_ACCURACY + cv2.CALIB_CB_NORMALIZE_IMAGE
        )
        if not found:
            cols, rows = self.spec.squares
            return None, (
                f"no {cols}x{rows}-square chessboard found ({pattern[0]}x{pattern[1]} inner corners; "
                "the whole board must be in view and sharp)"
            )
        return (self.object_points, corners.reshape(-1, 2).astype(np.float32)), ""


@dataclass
class BoardViews:
    """The board views taken from a source, where each came from, and what could not be used.

    Attributes:
        views: (object points (N, 3), image points (N, 2)) per view.
        names: where each view came from (the image file, or the frame's time in a video).
        skipped: (image, why) for every image of a folder that gave no view; for a video or a
            camera, one entry counting the frames without the board.
        image_size: (width, height) of the frames.
        looked_at: images (or video frames, one per interval) searched for the board.
        from_images: the views come from a folder of image files.
    """

    views: list[tuple[np.ndarray, np.ndarray]]
    names: list[str]
    skipped: list[tuple[str, str]]
    image_size: tuple[int, int]
    looked_at: int = 0
    from_images: bool = False


def calibrate_views(
    views: list[tuple[np.ndarray, np.ndarray]], *, image_size: tuple[int, int], spec: BoardSpec
) -> tuple[CameraCalibration, list[float]]:
    """Fit intrinsics and distortion to board views (object points, image points).

    Returns:
        (the calibration, each view's RMS reprojection error in pixels).

    Raises:
        CameraCalibrationError: fewer than :data:`MIN_VIEWS` views.
    """
    if len(views) < MIN_VIEWS:
        raise CameraCalibrationError(f"expected the board in at least {MIN_VIEWS} views, found it in {len(views)}")
    obj = [v[0] for v in views]
    img = [v[1] for v in views]
    rms, K, dist, _, _, _, _, per_view = cv2.calibrateCameraExtended(obj, img, image_size, None, None)
    camera = CameraCalibration(
        image_size=tuple(image_size),  # type: ignore[arg-type]
        camera_matrix=tuple(tuple(float(v) for v in row) for row in K),  # type: ignore[arg-type]
        distortion=tuple(float(v) for v in dist.ravel()[:5]),
        rms_px=float(rms),
        views=len(views),
        board=tuple(sorted(spec.describe().items())),
    )
    return camera, [float(e) for e in np.ravel(per_view)]


def _image_views(source: FrameSource, finder: BoardFinder, max_views: int) -> BoardViews:
    """Every image of a folder: a view, or a named reason why not."""
    result = BoardViews([], [], [], (0, 0), from_images=True)
    for path in source.image_paths:
        name = str(path)
        result.looked_at += 1
        if len(result.views) >= max_views:
            result.skipped.append((name, f"not needed: --max-views {max_views} views were already taken"))
            continue
        frame = cv2.imread(name, cv2.IMREAD_GRAYSCALE)
        if frame is None:
            result.skipped.append((name, "not a readable image"))
            continue
        h, w = frame.shape[:2]
        if result.image_size == (0, 0):
            result.image_size = (w, h)
        elif result.image_size != (w, h):
            first_w, first_h = result.image_size
            result.skipped.append((name, f"{w}x{h} pixels, expected {first_w}x{first_h} like the first image"))
            continue
        found, why = finder.search(frame)
        if found is None:
            result.skipped.append((name, why))
            continue
        result.views.append(found)
        result.names.append(name)
    return result


def collect_views(source: str, spec: BoardSpec, *, max_views: int = 40, every_s: float = 0.5) -> BoardViews:
    """Board views from a source: every image of a folder (each one that gives no view is named
    with the reason), or at most one per ``every_s`` of a video's or camera's time."""
    finder = BoardFinder(spec)
    with FrameSource(source) as frames:
        if frames.image_paths:
            result = _image_views(frames, finder, max_views)
            if result.image_size == (0, 0):
                raise SourceError(f"{source}: source: expected readable images, none could be read")
            return result
        result = BoardViews([], [], [], (0, 0))
        missed = ""
        last = -np.inf
        for t, frame in frames:
            h, w = frame.shape[:2]
            if result.image_size == (0, 0):
                result.image_size = (w, h)
            elif result.image_size != (w, h):
                raise CameraCalibrationError(
                    f"expected frames of one size, got {result.image_size[0]}x{result.image_size[1]} and {w}x{h}"
                )
            if t - last < every_s:
                continue
            result.looked_at += 1
            found, why = finder.search(frame)
            if found is None:
                missed = why
                continue
            result.views.append(found)
            result.names.append(f"{source} at {t:.2f} s")
            last = t
            if frames.live:
                print(f"calibration.camera: view {len(result.views)}/{max_views}", file=sys.stderr)
            if len(result.views) >= max_views:
                break
    if result.image_size == (0, 0):
        raise SourceError(f"{source}: source: expected at least one frame, got none")
    without = result.looked_at - len(result.views)
    if without:
        result.skipped.append((source, f"{without} of {result.looked_at} frames looked at: {missed}"))
    return result


def parse_squares(text: str) -> tuple[int, int]:
    cols, rows = (int(v) for v in text.lower().split("x"))
    if cols < 3 or rows < 3:
        raise ValueError(text)
    return cols, rows


def _parser() -> OneLineParser:
    """The command line of ``python -m calibration.camera``."""
    parser = OneLineParser(
        prog="python -m calibration.camera",
        description="Calibrate the overhead camera (intrinsics + distortion) from views of a board.",
    )
    parser.add_argument("--source", required=True, help="camera index (0), a video file, or a folder of images")
    parser.add_argument("--board", choices=BOARDS, default="chessboard", help="board kind (default chessboard)")
    parser.add_argument(
        "--squares", default="10x7", help="squares per row x per column (default 10x7, i.e. 9x6 inner corners)"
    )
    parser.add_argument(
        "--square", type=number(0.0, 1.0, low_open=True), default=0.025, help="edge of one square, m (default 0.025)"
    )
    parser.add_argument(
        "--marker", type=number(0.0, 1.0, low_open=True), default=0.018, help="ChArUco marker edge, m (default 0.018)"
    )
    parser.add_argument("--dictionary", default="DICT_5X5_100", help="ChArUco marker dictionary (default DICT_5X5_100)")
    parser.add_argument(
        "--out",
        type=output_file("a camera calibration", json_of_format(CAMERA_FORMAT)),
        default="camera.json",
        help="calibration file to write (default camera.json)",
    )
    parser.add_argument(
        "--max-rms",
        type=number(0.0, 100.0, low_open=True),
        default=1.0,
        help="refuse a calibration worse than this RMS, px (default 1)",
    )
    parser.add_argument("--max-views", type=integer(3, 1000), default=40, help="views to use at most (default 40)")
    parser.add_argument(
        "--every",
        type=number(0.0, 3600.0, low_open=True),
        default=0.5,
        help="seconds between views taken from a video or camera (default 0.5)",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        squares = parse_squares(args.squares)
    except ValueError:
        print(
            f"--squares: expected COLSxROWS of at least 3x3 squares, such as 10x7, got {args.squares!r}",
            file=sys.stderr,
        )
        return 2
    if args.board == "charuco" and not hasattr(cv2.aruco, args.dictionary):
        print(
            f"--dictionary: expected an OpenCV ArUco dictionary name such as DICT_5X5_100, got {args.dictionary!r}",
            file=sys.stderr,
        )
        return 2
    spec = BoardSpec(args.board, squares, args.square, args.marker, args.dictionary)
    try:
        found = collect_views(args.source, spec, max_views=args.max_views, every_s=args.every)
        for name, why in found.skipped:
            print(f"calibration.camera: not used: {name}: {why}", file=sys.stderr)
        camera, per_view = calibrate_views(found.views, image_size=found.image_size, spec=spec)
    except SourceError as error:
        print(error, file=sys.stderr)
        return 2
    except CameraCalibrationError as error:
        print(f"{args.source}: calibration: {error}", file=sys.stderr)
        return 2
    fx, fy, cx, cy = camera.K[0, 0], camera.K[1, 1], camera.K[0, 2], camera.K[1, 2]
    used = f"{camera.views} views"
    if found.from_images:
        used = f"{camera.views} of {found.looked_at} images"
    summary = (
        f"{used}, RMS reprojection error {camera.rms_px:.3f} px; fx {fx:.1f} fy {fy:.1f} cx {cx:.1f} cy {cy:.1f} px"
    )
    if camera.rms_px > args.max_rms:
        worst = sorted(zip(per_view, found.names, strict=True), reverse=True)[:3]
        listed = ", ".join(f"{name} {error:.2f} px" for error, name in worst)
        print(
            f"{args.source}: calibration: RMS reprojection error {camera.rms_px:.2f} px exceeds --max-rms {args.max_rms:g} px; "
            f"refusing (worst views: {listed}; check the board is flat and sharp, the --squares/--square sizes, "
            "and that all views come from this camera)",
            file=sys.stderr,
        )
        return 2
    save_camera(camera, args.out)
    print(f"calibration.camera: {summary}; wrote {Path(args.out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

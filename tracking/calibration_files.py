"""The calibration files of the overhead camera: what they hold, how they are read and written.

Three JSON documents, each tagged with a ``format`` so a file of the wrong kind is refused with
one line instead of being half-understood (documented in ``docs/tracking.md``):

* ``camera-calibration`` (``camera.json``): image size, camera matrix, distortion coefficients
  (OpenCV's k1 k2 p1 p2 k3 order) and the RMS reprojection error of the fit;
* ``floor-layout`` (``floor_layout.json``): where the tag36h11 tags lie on the floor (centre,
  yaw and edge length of each tag's black square, metres, floor frame x/y on the floor, z up);
* ``floor-calibration`` (``floor.json``): the camera's pose over the floor (floor -> camera,
  Rodrigues vector + translation, metres), the pixel -> floor homography fitted on undistorted
  points, and the fit's residuals.

Readers are strict and raise :class:`CalibrationFileError`, whose message is one line naming
the file, the field and what was expected; writers are atomic (temp file + rename). Only
``json`` is used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shared_cpg.files import write_json_atomic
from shared_cpg.strict_json import DataFileError, describe, is_int, is_number, parse

CAMERA_FORMAT = "camera-calibration"
FLOOR_LAYOUT_FORMAT = "floor-layout"
FLOOR_FORMAT = "floor-calibration"
VERSION = 1

#: What each format is for, used to tell a user which option a misplaced file belongs to.
_KIND_HINT = {
    CAMERA_FORMAT: "a camera calibration (python -m calibration.camera; pass it as --camera)",
    FLOOR_LAYOUT_FORMAT: "a floor tag layout (pass it to calibration.floor as --layout)",
    FLOOR_FORMAT: "a floor calibration (python -m calibration.floor; pass it as --floor)",
}


class CalibrationFileError(DataFileError):
    """A calibration file that cannot be used; the message is one line."""


@dataclass(frozen=True)
class CameraCalibration:
    """Pinhole intrinsics plus lens distortion of one camera at one resolution.

    Attributes:
        image_size: (width, height) in pixels the intrinsics belong to.
        camera_matrix: 3 x 3 rows [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] in pixels; pixel centres
            at integer coordinates (OpenCV's convention).
        distortion: OpenCV distortion coefficients (k1, k2, p1, p2, k3).
        rms_px: RMS reprojection error of the calibration (0 for a camera known exactly).
        views: number of board views the fit used.
        board: free-form description of the board (kind, size), for the record.
    """

    image_size: tuple[int, int]
    camera_matrix: tuple[tuple[float, float, float], ...]
    distortion: tuple[float, ...]
    rms_px: float = 0.0
    views: int = 0
    board: tuple[tuple[str, Any], ...] = ()

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the textbook name
        return np.array(self.camera_matrix, dtype=np.float64)

    @property
    def dist(self) -> np.ndarray:
        return np.array(self.distortion, dtype=np.float64)

    @property
    def fx(self) -> float:
        return self.camera_matrix[0][0]


@dataclass(frozen=True)
class FloorTag:
    """A tag lying on the floor: centre (m), yaw of its x axis from floor +x (rad)."""

    id: int
    x_m: float
    y_m: float
    yaw_rad: float = 0.0


@dataclass(frozen=True)
class FloorLayout:
    """The tags laid on the floor; ``tag_size_m`` is the edge of each tag's black square."""

    tags: tuple[FloorTag, ...]
    tag_size_m: float
    family: str = "tag36h11"

    def corners_m(self, tag: FloorTag) -> np.ndarray:
        """The tag's four corners (floor x, y, z=0) in the tag image's TL, TR, BR, BL order."""
        return tag_corners_m((tag.x_m, tag.y_m), tag.yaw_rad, self.tag_size_m, height_m=0.0)


@dataclass(frozen=True)
class FloorCalibration:
    """The camera's pose over the floor, from tags at known places.

    Attributes:
        image_size: (width, height) of the frames the calibration was made from.
        rvec: Rodrigues rotation floor -> camera.
        tvec: translation floor -> camera (m): X_cam = R X_floor + t.
        homography: 3 x 3 map from undistorted pixels (camera matrix applied) to floor metres at
            floor height, fitted on the tag corners.
        residual_mm_median: median distance between a tag corner's known floor place and where
            the fitted pose maps its pixel.
        residual_mm_max: the largest such distance.
        tags_used: ids of the floor tags found and used.
        tag_corners_m: (id, four (x, y) floor corners) of each tag used, from the layout, so a
            tool that has only this file can outline the floor tags (the tracker's live view);
            empty in files written before it was recorded.
    """

    image_size: tuple[int, int]
    rvec: tuple[float, float, float]
    tvec: tuple[float, float, float]
    homography: tuple[tuple[float, float, float], ...]
    residual_mm_median: float
    residual_mm_max: float
    tags_used: tuple[int, ...]
    tag_corners_m: tuple[tuple[int, tuple[tuple[float, float], ...]], ...] = ()

    @property
    def rotation(self) -> np.ndarray:
        import cv2

        return cv2.Rodrigues(np.array(self.rvec, dtype=np.float64))[0]

    @property
    def camera_position_m(self) -> np.ndarray:
        """The camera's centre in floor coordinates."""
        return -self.rotation.T @ np.array(self.tvec, dtype=np.float64)


def tag_corners_m(centre_m: tuple[float, float], yaw_rad: float, size_m: float, *, height_m: float) -> np.ndarray:
    """Corners of a square tag lying face up: TL, TR, BR, BL of its image, as (4, 3) floor points.

    The tag image's columns run along the tag's x axis (yaw from floor +x) and its rows along the
    tag's -y axis, so seen from above the image is not mirrored.
    """
    half = size_m / 2.0
    local = np.array([[-half, half], [half, half], [half, -half], [-half, -half]])
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    rot = np.array([[c, -s], [s, c]])
    xy = local @ rot.T + np.asarray(centre_m, dtype=np.float64)
    return np.column_stack([xy, np.full(4, height_m)])


# ---------------------------------------------------------------------------------------- writing


def camera_to_dict(camera: CameraCalibration) -> dict[str, Any]:
    return {
        "format": CAMERA_FORMAT,
        "version": VERSION,
        "image_size": list(camera.image_size),
        "camera_matrix": [list(row) for row in camera.camera_matrix],
        "distortion": list(camera.distortion),
        "rms_px": camera.rms_px,
        "views": camera.views,
        "board": dict(camera.board),
    }


def layout_to_dict(layout: FloorLayout) -> dict[str, Any]:
    return {
        "format": FLOOR_LAYOUT_FORMAT,
        "version": VERSION,
        "family": layout.family,
        "tag_size_m": layout.tag_size_m,
        "tags": [{"id": t.id, "x_m": t.x_m, "y_m": t.y_m, "yaw_rad": t.yaw_rad} for t in layout.tags],
    }


def floor_to_dict(floor: FloorCalibration) -> dict[str, Any]:
    return {
        "format": FLOOR_FORMAT,
        "version": VERSION,
        "image_size": list(floor.image_size),
        "rvec": list(floor.rvec),
        "tvec": list(floor.tvec),
        "homography": [list(row) for row in floor.homography],
        "residual_mm_median": floor.residual_mm_median,
        "residual_mm_max": floor.residual_mm_max,
        "tags_used": list(floor.tags_used),
        "tag_corners_m": [{"id": i, "corners": [list(c) for c in corners]} for i, corners in floor.tag_corners_m],
    }


def save_camera(camera: CameraCalibration, path: str | Path) -> None:
    write_json_atomic(path, camera_to_dict(camera))


def save_layout(layout: FloorLayout, path: str | Path) -> None:
    write_json_atomic(path, layout_to_dict(layout))


def save_floor(floor: FloorCalibration, path: str | Path) -> None:
    write_json_atomic(path, floor_to_dict(floor))


# ---------------------------------------------------------------------------------------- reading


#: No integer in a calibration file (pixels, counts, tag ids) is larger than this.
INTEGER_MAX = 1_000_000


def _finite(value: float) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:  # an integer beyond any double
        return False


class _Reader:
    def __init__(self, source: str):
        self.source = source

    def fail(self, field: str, message: str) -> CalibrationFileError:
        return CalibrationFileError(self.source, field, message)

    def document(
        self, path: Path, expected_format: str, keys: set[str], optional: frozenset[str] = frozenset()
    ) -> dict[str, Any]:
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as error:
            reason = error.strerror if isinstance(error, OSError) else str(error)
            raise self.fail("file", f"expected a readable UTF-8 JSON file ({reason})") from None
        # The toolkit's one strict JSON reader: duplicate keys, deep nesting and bad JSON are one line.
        data = parse(text, source=self.source, error=CalibrationFileError, what=f"a {expected_format} file")
        if not isinstance(data, dict):
            raise self.fail("document", "expected a JSON object")
        kind = data.get("format")
        if kind != expected_format:
            what = _KIND_HINT.get(kind, "") if isinstance(kind, str) else ""
            got = f"{kind!r}" + (f", which is {what}" if what else "")
            raise self.fail("format", f"expected {expected_format!r} ({_KIND_HINT[expected_format]}), got {got}")
        if data.get("version") != VERSION:
            raise self.fail("version", f"expected {VERSION}, got {data.get('version')!r}")
        unknown = sorted(set(data) - keys - optional - {"format", "version"})
        if unknown:
            raise self.fail(unknown[0], f"unknown field; expected one of {', '.join(sorted(keys | optional))}")
        missing = [k for k in sorted(keys) if k not in data]
        if missing:
            raise self.fail(missing[0], "missing required field")
        return data

    def number(self, value: Any, field: str, *, positive: bool = False) -> float:
        if not is_number(value) or not _finite(value):
            raise self.fail(
                field,
                f"expected a finite number, got {describe(value) if not is_int(value) else 'an integer beyond a double'}",
            )
        if positive and value <= 0:
            raise self.fail(field, f"expected a positive number, got {value!r}")
        return float(value)

    def integer(self, value: Any, field: str) -> int:
        if not is_int(value):
            raise self.fail(field, f"expected an integer, got {describe(value)}")
        if abs(value) > INTEGER_MAX:
            raise self.fail(field, f"expected an integer from {-INTEGER_MAX} to {INTEGER_MAX}")
        return value

    def vector(self, value: Any, field: str, length: int) -> tuple[float, ...]:
        if not isinstance(value, list) or len(value) != length:
            raise self.fail(field, f"expected an array of {length} numbers")
        return tuple(self.number(v, f"{field}[{i}]") for i, v in enumerate(value))

    def matrix3(self, value: Any, field: str) -> tuple[tuple[float, float, float], ...]:
        if not isinstance(value, list) or len(value) != 3:
            raise self.fail(field, "expected a 3 x 3 array of numbers")
        return tuple(self.vector(row, f"{field}[{i}]", 3) for i, row in enumerate(value))  # type: ignore[misc]

    def image_size(self, value: Any, field: str) -> tuple[int, int]:
        if not isinstance(value, list) or len(value) != 2:
            raise self.fail(field, "expected [width, height] in pixels")
        w, h = (self.integer(v, f"{field}[{i}]") for i, v in enumerate(value))
        if w <= 0 or h <= 0:
            raise self.fail(field, f"expected positive [width, height], got {value!r}")
        return w, h


def load_camera(path: str | Path) -> CameraCalibration:
    """Read ``camera.json`` (format ``camera-calibration``)."""
    path = Path(path)
    r = _Reader(str(path))
    data = r.document(path, CAMERA_FORMAT, {"image_size", "camera_matrix", "distortion", "rms_px", "views", "board"})
    matrix = r.matrix3(data["camera_matrix"], "camera_matrix")
    if matrix[0][0] <= 0 or matrix[1][1] <= 0 or matrix[2] != (0.0, 0.0, 1.0):
        raise r.fail("camera_matrix", "expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
    dist = data["distortion"]
    if not isinstance(dist, list) or len(dist) not in (4, 5, 8, 12, 14):
        raise r.fail("distortion", "expected an array of 4, 5, 8, 12 or 14 OpenCV distortion coefficients")
    board = data["board"]
    if not isinstance(board, dict):
        raise r.fail("board", "expected an object")
    return CameraCalibration(
        image_size=r.image_size(data["image_size"], "image_size"),
        camera_matrix=matrix,
        distortion=r.vector(dist, "distortion", len(dist)),
        rms_px=r.number(data["rms_px"], "rms_px"),
        views=r.integer(data["views"], "views"),
        board=tuple(sorted(board.items())),
    )


def load_layout(path: str | Path) -> FloorLayout:
    """Read ``floor_layout.json`` (format ``floor-layout``)."""
    path = Path(path)
    r = _Reader(str(path))
    data = r.document(path, FLOOR_LAYOUT_FORMAT, {"family", "tag_size_m", "tags"})
    if data["family"] != "tag36h11":
        raise r.fail("family", f"expected 'tag36h11', got {data['family']!r}")
    size = r.number(data["tag_size_m"], "tag_size_m", positive=True)
    if not isinstance(data["tags"], list) or len(data["tags"]) < 4:
        raise r.fail("tags", "expected an array of at least 4 tags (a homography needs 4 points, spread out)")
    tags = []
    seen: set[int] = set()
    for i, t in enumerate(data["tags"]):
        where = f"tags[{i}]"
        if not isinstance(t, dict) or not {"id", "x_m", "y_m"} <= set(t) or set(t) - {"id", "x_m", "y_m", "yaw_rad"}:
            raise r.fail(where, "expected an object with id, x_m, y_m and optional yaw_rad")
        tag_id = r.integer(t["id"], f"{where}.id")
        if tag_id in seen:
            raise r.fail(f"{where}.id", f"expected unique tag ids, {tag_id} is listed twice")
        seen.add(tag_id)
        tags.append(
            FloorTag(
                tag_id,
                r.number(t["x_m"], f"{where}.x_m"),
                r.number(t["y_m"], f"{where}.y_m"),
                r.number(t.get("yaw_rad", 0.0), f"{where}.yaw_rad"),
            )
        )
    return FloorLayout(tuple(tags), size)


def load_floor(path: str | Path) -> FloorCalibration:
    """Read ``floor.json`` (format ``floor-calibration``)."""
    path = Path(path)
    r = _Reader(str(path))
    keys = {"image_size", "rvec", "tvec", "homography", "residual_mm_median", "residual_mm_max", "tags_used"}
    data = r.document(path, FLOOR_FORMAT, keys, frozenset({"tag_corners_m"}))
    if not isinstance(data["tags_used"], list):
        raise r.fail("tags_used", "expected an array of tag ids")
    corners = []
    for i, tag in enumerate(data.get("tag_corners_m", [])):
        where = f"tag_corners_m[{i}]"
        if not isinstance(tag, dict) or set(tag) != {"id", "corners"}:
            raise r.fail(where, "expected an object with id and corners")
        if not isinstance(tag["corners"], list) or len(tag["corners"]) != 4:
            raise r.fail(f"{where}.corners", "expected 4 [x, y] floor points in metres")
        points = tuple(tuple(r.vector(c, f"{where}.corners[{k}]", 2)) for k, c in enumerate(tag["corners"]))
        corners.append((r.integer(tag["id"], f"{where}.id"), points))
    return FloorCalibration(
        image_size=r.image_size(data["image_size"], "image_size"),
        rvec=r.vector(data["rvec"], "rvec", 3),  # type: ignore[arg-type]
        tvec=r.vector(data["tvec"], "tvec", 3),  # type: ignore[arg-type]
        homography=r.matrix3(data["homography"], "homography"),
        residual_mm_median=r.number(data["residual_mm_median"], "residual_mm_median"),
        residual_mm_max=r.number(data["residual_mm_max"], "residual_mm_max"),
        tags_used=tuple(r.integer(v, f"tags_used[{i}]") for i, v in enumerate(data["tags_used"])),
        tag_corners_m=tuple(corners),  # type: ignore[arg-type]
    )

"""Camera steering: find the red target in the on-board camera image and turn it into theta.

Detection (SPEC 9): convert the frame to HSV, keep the pixels inside any of the hardware file's
red ranges (red wraps around hue 0, hence two ranges by default), clean the mask with a 3x3
opening, and take the largest connected blob of at least ``min_area_px`` pixels. Its centroid
column ``u`` (pixel indices, 0 at the left edge) gives the steering angle with a pinhole model::

    cx = (width - 1) / 2,   fx = (width / 2) / tan(hfov / 2),   theta = atan((u - cx) / fx)

so theta > 0 when the target is right of the image centre, which with a forward-facing camera
is shared_cpg's convention (theta > 0: target on the right, SPEC 4). No blob: no target seen,
theta is None and the brain runs unsteered (and the firmware logs it).

:class:`CameraSteering` runs the camera and the detector in a thread of its own; the control
loop only calls :meth:`CameraSteering.latest`, which returns the newest detection at once (or
None when it is older than ``max_age_s``), so the loop never waits for a frame. Frame sources
are picamera2 when it is installed (``source="auto"`` or ``"picamera2"``) and otherwise any
OpenCV ``VideoCapture`` source: a device index, a video file (played at its own frame rate, as
a camera would deliver it), or a stream URL.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import cv2
import numpy as np

from shared_cpg.native import quiet_native

from .hardware import CameraSettings

# OpenCV's own warnings ("can't open camera by index") would print before the one line that says
# what is wrong; every failure to open or read a source is reported by CameraError instead.
cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)


class CameraError(RuntimeError):
    """The camera cannot be opened or read; the message is one line."""


@dataclass(frozen=True)
class Detection:
    """The result of looking for the target in one frame.

    ``theta_rad`` is None when no target was seen; ``u_px``/``v_px`` are the blob centroid in
    pixel indices, ``area_px`` its size; ``time_s`` is when the frame was taken (loop clock).
    """

    time_s: float
    frame_index: int
    theta_rad: float | None
    u_px: float | None = None
    v_px: float | None = None
    area_px: int = 0

    @property
    def seen(self) -> bool:
        return self.theta_rad is not None


def theta_from_column(u_px: float, *, width_px: int, hfov_rad: float) -> float:
    """Steering angle (rad, > 0 right of centre) of image column ``u_px``."""
    cx = (width_px - 1) / 2.0
    fx = (width_px / 2.0) / math.tan(hfov_rad / 2.0)
    return math.atan((u_px - cx) / fx)


class RedTargetDetector:
    """HSV threshold + largest blob, with the thresholds of :class:`CameraSettings`."""

    def __init__(self, settings: CameraSettings):
        self.settings = settings
        self.hfov_rad = math.radians(settings.hfov_deg)
        self._ranges = [(np.array(lo, dtype=np.uint8), np.array(hi, dtype=np.uint8)) for lo, hi in settings.hsv_ranges]
        self._kernel = np.ones((3, 3), dtype=np.uint8)

    def mask(self, frame_bgr: np.ndarray) -> np.ndarray:
        """The cleaned binary mask of red pixels (255 = red)."""
        hsv = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2HSV)
        mask = np.zeros(hsv.shape[:2], dtype=np.uint8)
        for lo, hi in self._ranges:
            mask |= cv2.inRange(hsv, lo, hi)
        return cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._kernel)

    def detect(self, frame_bgr: np.ndarray, *, time_s: float = 0.0, frame_index: int = 0) -> Detection:
        """Look for the target in a BGR frame (any size: theta uses the frame's own width)."""
        if frame_bgr is None or frame_bgr.ndim != 3 or frame_bgr.shape[2] != 3:
            raise CameraError(f"expected a BGR colour frame, got shape {getattr(frame_bgr, 'shape', None)}")
        mask = self.mask(frame_bgr)
        n, _labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
        if n <= 1:
            return Detection(time_s, frame_index, None)
        areas = stats[1:, cv2.CC_STAT_AREA]
        best = int(np.argmax(areas)) + 1
        area = int(stats[best, cv2.CC_STAT_AREA])
        if area < self.settings.min_area_px:
            return Detection(time_s, frame_index, None, area_px=area)
        u, v = (float(c) for c in centroids[best])
        theta = theta_from_column(u, width_px=frame_bgr.shape[1], hfov_rad=self.hfov_rad)
        return Detection(time_s, frame_index, theta, u, v, area)


class FrameSource(Protocol):
    """Where frames come from: ``read()`` returns a BGR frame, or None when the source ended."""

    def read(self) -> np.ndarray | None: ...

    def close(self) -> None: ...


class VideoCaptureSource:
    """Any OpenCV ``VideoCapture`` source. A video file is paced at its own frame rate."""

    def __init__(
        self, source: str | int, *, width_px: int | None = None, height_px: int | None = None, fps: float | None = None
    ):
        self.source = source
        with quiet_native():
            self.capture = cv2.VideoCapture(source)
        if not self.capture.isOpened():
            raise CameraError(f"camera.source: expected an OpenCV video source, {source!r} cannot be opened")
        self.is_file = isinstance(source, str) and not source.isdigit() and "://" not in source
        if not self.is_file:
            if width_px:
                self.capture.set(cv2.CAP_PROP_FRAME_WIDTH, width_px)
                self.capture.set(cv2.CAP_PROP_FRAME_HEIGHT, height_px)
            if fps:
                self.capture.set(cv2.CAP_PROP_FPS, fps)
        file_fps = self.capture.get(cv2.CAP_PROP_FPS) if self.is_file else 0.0
        self.period_s = 1.0 / file_fps if file_fps and file_fps > 0 else 0.0
        self._next_s: float | None = None
        with quiet_native():
            ok, first = self.capture.read()
        if not ok or first is None:
            self.capture.release()
            raise CameraError(f"camera.source: expected frames from {source!r}, none could be read")
        self._first: np.ndarray | None = first

    def read(self) -> np.ndarray | None:
        if self.is_file and self.period_s:
            now = time.monotonic()
            if self._next_s is None:
                self._next_s = now
            elif self._next_s > now:
                time.sleep(self._next_s - now)
            self._next_s += self.period_s
        if self._first is not None:
            frame, self._first = self._first, None
            return frame
        ok, frame = self.capture.read()
        return frame if ok else None

    def close(self) -> None:
        self.capture.release()


class Picamera2Source:
    """The Raspberry Pi camera through picamera2 (BGR frames at the configured size)."""

    def __init__(self, *, width_px: int, height_px: int, fps: float):
        from picamera2 import Picamera2  # only on a Pi

        self.camera = Picamera2()
        # picamera2's "RGB888" is stored B, G, R in memory: exactly OpenCV's BGR.
        config = self.camera.create_video_configuration(
            main={"size": (width_px, height_px), "format": "RGB888"}, controls={"FrameRate": fps}
        )
        self.camera.configure(config)
        self.camera.start()

    def read(self) -> np.ndarray | None:
        return self.camera.capture_array("main")

    def close(self) -> None:
        self.camera.stop()
        self.camera.close()


def picamera2_available() -> bool:
    try:
        import picamera2  # noqa: F401
    except ImportError:
        return False
    return True


def open_frame_source(settings: CameraSettings, *, source: str | int | None = None) -> FrameSource:
    """The frame source named by ``source`` (or the hardware file's ``camera.source``).

    ``"auto"``: picamera2 when installed, else OpenCV device 0. A string of digits is a device index.

    Raises:
        CameraError: one line saying which source could not be opened.
    """
    chosen = settings.source if source is None else source
    if isinstance(chosen, str) and chosen.isdigit():
        chosen = int(chosen)
    if chosen == "picamera2" or (chosen == "auto" and picamera2_available()):
        try:
            return Picamera2Source(width_px=settings.width_px, height_px=settings.height_px, fps=settings.fps)
        except ImportError:
            raise CameraError("camera.source: expected picamera2 to be installed (pip install picamera2)") from None
        except Exception as error:  # picamera2/libcamera raise many kinds of errors
            raise CameraError(f"camera.source: the Pi camera could not be started ({error})") from None
    if chosen == "auto":
        chosen = 0
    return VideoCaptureSource(chosen, width_px=settings.width_px, height_px=settings.height_px, fps=settings.fps)


class CameraSteering:
    """Grabs frames and detects the target in a thread of its own; :meth:`latest` never blocks.

    Args:
        source: where frames come from (opened already; closed by :meth:`stop`).
        detector: the red-target detector.
        clock: the control loop's clock, so detection times compare with tick times.
        max_age_s: detections older than this count as "no target seen".
        on_detection: called in the camera thread with every detection and its frame
            (logging); must be quick.
    """

    def __init__(
        self,
        source: FrameSource,
        detector: RedTargetDetector,
        *,
        clock: Callable[[], float] = time.monotonic,
        max_age_s: float = 0.5,
        on_detection: Callable[[Detection, np.ndarray], None] | None = None,
    ):
        self.source = source
        self.detector = detector
        self.clock = clock
        self.max_age_s = max_age_s
        self.on_detection = on_detection
        self.frames = 0
        self.frames_with_target = 0
        self.ended = False
        self.error: str | None = None
        self._latest: Detection | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="camera-steering", daemon=True)

    def start(self) -> CameraSteering:
        self._thread.start()
        return self

    def process(self, frame: np.ndarray) -> Detection:
        """Detect in one frame and publish the result (the thread's body; usable inline)."""
        detection = self.detector.detect(frame, time_s=self.clock(), frame_index=self.frames)
        self.frames += 1
        self.frames_with_target += detection.seen
        self._latest = detection
        if self.on_detection is not None:
            self.on_detection(detection, frame)
        return detection

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                frame = self.source.read()
                if frame is None:
                    self.ended = not self._stop.is_set()  # the source ran out on its own
                    return
                self.process(frame)
        except Exception as error:  # a camera failing mid-run must not stop the robot
            self.error = f"{error.__class__.__name__}: {error}"
            self.ended = True

    def latest(self, now_s: float | None = None) -> Detection | None:
        """The newest detection, or None if there is none younger than ``max_age_s``."""
        detection = self._latest
        if detection is None:
            return None
        now_s = self.clock() if now_s is None else now_s
        return detection if now_s - detection.time_s <= self.max_age_s else None

    def stop(self) -> None:
        """Stop the thread and close the source (sources whose ``read`` waits for frames pushed
        by someone else set ``close_unblocks`` so that closing them first ends the wait)."""
        self._stop.set()
        if getattr(self.source, "close_unblocks", False):
            self.source.close()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self.source.close()


def encode_jpeg(frame_bgr: np.ndarray, *, quality: int = 70) -> bytes:
    """JPEG bytes of a frame (for ``foxglove.CompressedImage`` in the log)."""
    ok, data = cv2.imencode(".jpg", frame_bgr, [int(cv2.IMWRITE_JPEG_QUALITY), quality])
    if not ok:
        raise CameraError("could not encode a frame as JPEG")
    return data.tobytes()


def draw_detection(frame_bgr: np.ndarray, detection: Detection) -> np.ndarray:
    """A copy of the frame with the detected blob centre and the image centre line marked."""
    out = frame_bgr.copy()
    h, w = out.shape[:2]
    cv2.line(out, (w // 2, 0), (w // 2, h - 1), (255, 255, 255), 1)
    if detection.seen and detection.u_px is not None and detection.v_px is not None:
        centre = (round(detection.u_px), round(detection.v_px))
        cv2.drawMarker(out, centre, (0, 255, 0), cv2.MARKER_CROSS, max(8, w // 20), 2)
        cv2.putText(
            out, f"{math.degrees(detection.theta_rad):+.1f} deg", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 255, 0), 1
        )
    else:
        cv2.putText(out, "no target", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 255), 1)
    return out


def frame_info(detection: Detection) -> dict[str, Any]:
    """The detection as a plain JSON message for the log."""
    return {
        "frame": detection.frame_index,
        "seen": detection.seen,
        "theta_rad": detection.theta_rad,
        "u_px": detection.u_px,
        "v_px": detection.v_px,
        "area_px": detection.area_px,
    }

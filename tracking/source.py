"""Where frames come from: a camera, a video file, an image file or a folder of images.

A camera is named by its index (``--source 0``), its device (``/dev/video0``) or any OpenCV
capture string (``rtsp://...``, a GStreamer pipeline with ``!``); a size and rate can be asked of
it (``size``, ``fps``: a camera that gives another size is refused in one line). A camera's
frame k is stamped when it was grabbed (the capture's own clock, ``CAP_PROP_POS_MSEC``, where the
driver gives one; else the monotonic clock at the grab, before decoding), a video file gives
frame k the time k / fps (its frame rate as recorded), images are numbered in name order at 1
frame per second. Every source yields grey frames (uint8) as ``(t_s, frame)``; a source that
cannot be opened or read raises :class:`SourceError` with one line naming it.
"""

from __future__ import annotations

import stat
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from shared_cpg.native import quiet_native

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


class SourceError(ValueError):
    """A frame source that cannot be used; the message is one line."""


def is_camera(spec: str) -> bool:
    """Whether a source names a camera: an index, a device under /dev, or a capture string (a
    URL, or a GStreamer pipeline)."""
    return spec.isdigit() or spec.startswith("/dev/") or "://" in spec or " ! " in spec


def _grey(frame: np.ndarray) -> np.ndarray:
    return frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)


class FrameSource:
    """Iterate ``(t_s, grey_frame)``. ``fps`` is the nominal rate (0 when unknown).

    ``realtime=True`` plays a video file at its recorded rate (frame k no earlier than k / fps
    seconds after the first), as a camera would deliver it; its times stay k / fps.
    """

    def __init__(
        self, spec: str, *, realtime: bool = False, size: tuple[int, int] | None = None, fps: float | None = None
    ):
        self.spec = spec
        self.realtime = realtime
        self.live = is_camera(spec)
        self._images: list[Path] = []
        self.frame_count = 0
        self._capture: cv2.VideoCapture | None = None
        path = Path(spec)
        if self.live:
            self._open_camera(spec, size, fps)
        elif path.is_dir():
            self._images = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
            if not self._images:
                raise SourceError(
                    f"{spec}: source: expected a folder of images ({', '.join(IMAGE_SUFFIXES)}), found none"
                )
            self.fps = 1.0
        elif path.suffix.lower() in IMAGE_SUFFIXES:
            if not path.is_file():
                raise SourceError(f"{spec}: source: expected an image file, it does not exist")
            self._images = [path]
            self.fps = 1.0
        else:
            if not path.is_file():
                raise SourceError(
                    f"{spec}: source: expected a video file, a folder of images or a camera index; no such file"
                )
            with quiet_native():
                self._capture = cv2.VideoCapture(str(path))
                ok = self._capture.isOpened()
                if ok:
                    ok, _ = self._capture.read()
                    self._capture.set(cv2.CAP_PROP_POS_FRAMES, 0)
            if not ok:
                raise SourceError(f"{spec}: source: expected a readable video file, OpenCV could not decode a frame")
            self.fps = float(self._capture.get(cv2.CAP_PROP_FPS) or 0.0)
            if not self.fps > 0:
                raise SourceError(f"{spec}: source: expected a video with a frame rate, found none")
            self.frame_count = int(self._capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0)

    def _open_camera(self, spec: str, size: tuple[int, int] | None, fps: float | None) -> None:
        what = f"camera {spec}" if spec.isdigit() else spec
        if spec.startswith("/dev/"):
            try:
                mode = Path(spec).stat().st_mode
            except OSError:
                raise SourceError(f"{spec}: source: expected a camera device, there is no such device") from None
            if not stat.S_ISCHR(mode):
                raise SourceError(f"{spec}: source: expected a camera device (a character device such as /dev/video0)")
        with quiet_native():
            self._capture = cv2.VideoCapture(int(spec) if spec.isdigit() else spec)
            opened = self._capture.isOpened()
            if opened and size is not None:
                self._capture.set(cv2.CAP_PROP_FRAME_WIDTH, size[0])
                self._capture.set(cv2.CAP_PROP_FRAME_HEIGHT, size[1])
            if opened and fps is not None:
                self._capture.set(cv2.CAP_PROP_FPS, fps)
        if not opened:
            raise SourceError(f"{spec}: source: expected a working camera, {what} could not be opened")
        self.size = (
            int(self._capture.get(cv2.CAP_PROP_FRAME_WIDTH)),
            int(self._capture.get(cv2.CAP_PROP_FRAME_HEIGHT)),
        )
        self.fps = float(self._capture.get(cv2.CAP_PROP_FPS) or 0.0)
        if size is not None and self.size != tuple(size):
            self._capture.release()
            raise SourceError(
                f"{spec}: --camera-size: asked {what} for {size[0]}x{size[1]}, it gives {self.size[0]}x{self.size[1]}"
            )
        if fps is not None and self.fps > 0 and abs(self.fps - fps) > 0.5:
            self._capture.release()
            raise SourceError(f"{spec}: --camera-fps: asked {what} for {fps:g} frames/s, it gives {self.fps:g}")

    @property
    def image_paths(self) -> list[Path]:
        """The image files of a folder or image source, in frame order (empty for videos and cameras)."""
        return list(self._images)

    def __iter__(self) -> Iterator[tuple[float, np.ndarray]]:
        if self._images:
            for k, path in enumerate(self._images):
                frame = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
                if frame is None:
                    raise SourceError(f"{path}: source: expected a readable image file")
                yield float(k), frame
            return
        assert self._capture is not None
        start = time.monotonic()
        k = 0
        clock: float | None = None  # the capture's clock (ms) at frame 0, if it has one
        t = previous_grab = 0.0
        while True:
            if self.live:  # stamped at the grab: the capture's clock where it has one, else ours
                if not self._capture.grab():
                    return
                grabbed = time.monotonic() - start
                ok, frame = self._capture.retrieve()
                ms = float(self._capture.get(cv2.CAP_PROP_POS_MSEC) or 0.0)
                if k == 0:
                    clock = ms if ms > 0 else None
                    t = 0.0 if clock is not None else grabbed
                elif clock is not None and (ms - clock) / 1000.0 > t:
                    t = (ms - clock) / 1000.0
                else:  # no clock of its own, or one that did not move: ours, from the last frame
                    t = t + (grabbed - previous_grab) if clock is not None else grabbed
                previous_grab = grabbed
            else:
                ok, frame = self._capture.read()
                t = k / self.fps
            if not ok:
                return
            if self.realtime and not self.live:  # play a video at its recorded rate
                ahead = start + t - time.monotonic()
                if ahead > 0:
                    time.sleep(ahead)
            yield t, _grey(frame)
            k += 1

    def close(self) -> None:
        if self._capture is not None:
            self._capture.release()

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""Where frames come from: a camera index, a video file, an image file or a folder of images.

``--source 0`` opens camera 0 (timestamps from the monotonic clock at capture), a video file
gives frame k the time k / fps (its frame rate as recorded), images are numbered in name order
at 1 frame per second. Every source yields grey frames (uint8) as ``(t_s, frame)``; a source
that cannot be opened or read raises :class:`SourceError` with one line naming it.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from shared_cpg.native import quiet_native

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


class SourceError(ValueError):
    """A frame source that cannot be used; the message is one line."""


def _grey(frame: np.ndarray) -> np.ndarray:
    return frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)


class FrameSource:
    """Iterate ``(t_s, grey_frame)``. ``fps`` is the nominal rate (0 when unknown).

    ``realtime=True`` plays a video file at its recorded rate (frame k no earlier than k / fps
    seconds after the first), as a camera would deliver it; its times stay k / fps.
    """

    def __init__(self, spec: str, *, realtime: bool = False):
        self.spec = spec
        self.realtime = realtime
        self.live = spec.isdigit()
        self._images: list[Path] = []
        self.frame_count = 0
        self._capture: cv2.VideoCapture | None = None
        path = Path(spec)
        if self.live:
            with quiet_native():
                self._capture = cv2.VideoCapture(int(spec))
            if not self._capture.isOpened():
                raise SourceError(f"{spec}: source: expected a working camera with this index, none could be opened")
            self.fps = float(self._capture.get(cv2.CAP_PROP_FPS) or 0.0)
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
        while True:
            ok, frame = self._capture.read()
            if not ok:
                return
            t = time.monotonic() - start if self.live else k / self.fps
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

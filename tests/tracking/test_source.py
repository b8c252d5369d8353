"""Frame sources: cameras by index, device or capture string, their size and rate, and when each
frame was captured. The camera is stubbed at OpenCV's boundary (``cv2.VideoCapture``): no video
device can be loaded on the test machines (v4l2loopback needs a kernel module)."""

from __future__ import annotations

import os
import time

import cv2
import numpy as np
import pytest

from tracking import source as source_module
from tracking.source import FrameSource, SourceError, is_camera


class FakeCamera:
    """What ``cv2.VideoCapture`` of a camera does: it grants only the sizes it has, delivers a
    frame per grab, and reports the capture clock (``CAP_PROP_POS_MSEC``) if ``clock_ms`` is set."""

    opened: list = []

    def __init__(self, spec, sizes=((640, 480), (1280, 720)), clock_ms=None, fps=30.0, frames=5):
        FakeCamera.opened.append(spec)
        self.sizes, self.size, self.clock_ms, self.fps = sizes, sizes[0], clock_ms, fps
        self.wanted: list = [None, None]
        self.left, self.k = frames, -1

    def isOpened(self):  # noqa: N802 (OpenCV's name)
        return True

    def set(self, prop, value):
        if prop == cv2.CAP_PROP_FRAME_WIDTH:
            self.wanted[0] = int(value)
        elif prop == cv2.CAP_PROP_FRAME_HEIGHT:
            self.wanted[1] = int(value)
            if tuple(self.wanted) in self.sizes:
                self.size = tuple(self.wanted)
        elif prop == cv2.CAP_PROP_FPS:
            self.fps = value if value <= 30 else self.fps
        return True

    def get(self, prop):
        return {cv2.CAP_PROP_FRAME_WIDTH: self.size[0], cv2.CAP_PROP_FRAME_HEIGHT: self.size[1],
                cv2.CAP_PROP_FPS: self.fps,
                cv2.CAP_PROP_POS_MSEC: 0.0 if self.clock_ms is None or self.k < 0 else 1000.0 + self.k * self.clock_ms,
                }.get(prop, 0.0)  # fmt: skip

    def grab(self):
        if self.left == 0:
            return False
        self.left -= 1
        self.k += 1
        return True

    def retrieve(self):
        return True, np.full((self.size[1], self.size[0], 3), self.k, dtype=np.uint8)

    def read(self):
        return (self.grab() and self.retrieve()) or (False, None)

    def release(self):
        pass


@pytest.fixture
def camera(monkeypatch):
    made = {}

    def factory(spec, *args, **kwargs):
        made["camera"] = FakeCamera(spec, **made.get("options", {}))
        return made["camera"]

    monkeypatch.setattr(source_module.cv2, "VideoCapture", factory)
    FakeCamera.opened = []
    return made


@pytest.mark.parametrize(
    "spec, live",
    [("0", True), ("/dev/video0", True), ("rtsp://cam.local/stream", True), ("v4l2src ! videoconvert ! appsink", True),
     ("run.mp4", False), ("frames/", False)],
)  # fmt: skip
def test_what_names_a_camera(spec, live):
    assert is_camera(spec) is live


def test_a_camera_by_device_path_is_opened_by_that_path(camera, tmp_path):
    if not os.path.exists("/dev/null"):
        pytest.skip("no /dev/null on this system")
    # /dev/null is a character device, as /dev/video0 is: the path goes to OpenCV unchanged
    with FrameSource("/dev/null", size=(1280, 720)) as frames:
        assert frames.live and frames.size == (1280, 720)
    assert FakeCamera.opened == ["/dev/null"]
    with FrameSource("2") as frames:
        assert FakeCamera.opened[-1] == 2 and frames.size == (640, 480)


def test_a_missing_or_wrong_device_is_one_line_naming_it(tmp_path):
    with pytest.raises(SourceError, match=r"/dev/video97: source: expected a camera device, there is no such device"):
        FrameSource("/dev/video97")
    if os.path.isdir("/dev/shm"):
        with pytest.raises(SourceError, match="a character device such as /dev/video0"):
            FrameSource("/dev/shm")


def test_a_real_device_that_cannot_be_opened_is_named():
    if not os.path.exists("/dev/null"):
        pytest.skip("no /dev/null on this system")
    with pytest.raises(
        SourceError, match=r"/dev/null: source: expected a working camera, /dev/null could not be opened"
    ):
        FrameSource("/dev/null")


def test_the_size_and_rate_asked_of_a_camera_are_checked(camera):
    camera["options"] = {"sizes": ((640, 480),)}
    with pytest.raises(SourceError, match=r"--camera-size: asked camera 0 for 1280x720, it gives 640x480"):
        FrameSource("0", size=(1280, 720))
    camera["options"] = {}
    with pytest.raises(SourceError, match=r"--camera-fps: asked camera 0 for 60 frames/s, it gives 30"):
        FrameSource("0", fps=60.0)
    with FrameSource("0", size=(1280, 720), fps=15.0) as frames:
        assert frames.size == (1280, 720) and frames.fps == 15.0


def test_frames_are_stamped_by_the_capture_clock_where_there_is_one(camera):
    camera["options"] = {"clock_ms": 40.0}
    with FrameSource("0") as frames:
        times = [t for t, _ in frames]
    assert times == pytest.approx([0.0, 0.04, 0.08, 0.12, 0.16])  # the camera's clock, not the reads'


def test_without_a_capture_clock_frames_are_stamped_at_the_grab(camera, monkeypatch):
    clock = iter(np.arange(100.0, 200.0, 0.5))
    monkeypatch.setattr(source_module.time, "monotonic", lambda: next(clock))
    with FrameSource("0") as frames:
        times = [t for t, frame in frames]
    # start at 100.0; each frame's stamp is the clock at its grab, before its decoding
    assert times == [0.5, 1.0, 1.5, 2.0, 2.5]
    assert time.monotonic is not None

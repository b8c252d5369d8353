"""Camera steering on generated video: theta's sign and size for a target left, right, centre
and absent; the detector thread never blocks the loop; the full loop steers from a video."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from gpiozero.pins.mock import MockFactory, MockPWMPin

from firmware_pi.camera import (
    CameraError,
    CameraSteering,
    RedTargetDetector,
    VideoCaptureSource,
    open_frame_source,
    theta_from_column,
)
from firmware_pi.fake_bus import fake_servo_hat
from firmware_pi.hardware import CameraSettings, hardware_from_dict
from firmware_pi.loop import WallClock
from firmware_pi.run import run
from mcap_log import read_messages, read_schemas
from tests.firmware_pi.helpers import hardware_dict, hinge_ids, vector_robot

W, H = 160, 120
HFOV_DEG = 62.2
SETTINGS = CameraSettings(width_px=W, height_px=H, hfov_deg=HFOV_DEG)
#: Target column (square centre) per video segment; None = no target.
SEGMENTS = {"left": 24, "centre": 80, "right": 136, "absent": None}


def _frame(centre_u: int | None) -> np.ndarray:
    frame = np.full((H, W, 3), (120, 130, 125), np.uint8)  # grey floor
    cv2.rectangle(frame, (0, 90), (W - 1, H - 1), (90, 100, 95), -1)
    cv2.circle(frame, (40, 100), 6, (0, 140, 255), -1)  # an orange distractor: not the target
    if centre_u is not None:
        cv2.rectangle(frame, (centre_u - 9, 50), (centre_u + 9, 68), (30, 20, 210), -1)  # red cube, 19 px
    return frame


def _video(path: Path, segments: list[int | None], *, frames_each: int = 8, fps: float = 30.0) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (W, H))
    assert writer.isOpened()
    for u in segments:
        for _ in range(frames_each):
            writer.write(_frame(u))
    writer.release()
    return path


def _expected_theta(u: float) -> float:
    return math.atan((u - (W - 1) / 2) / ((W / 2) / math.tan(math.radians(HFOV_DEG) / 2)))


def test_theta_from_column_geometry():
    hfov = math.radians(HFOV_DEG)
    assert theta_from_column((W - 1) / 2, width_px=W, hfov_rad=hfov) == 0.0
    # the outer edge of the image is half the field of view away
    assert theta_from_column(W - 0.5, width_px=W, hfov_rad=hfov) == pytest.approx(hfov / 2, rel=0.02)
    assert theta_from_column(-0.5, width_px=W, hfov_rad=hfov) == pytest.approx(-hfov / 2, rel=0.02)
    assert theta_from_column(120, width_px=W, hfov_rad=hfov) > 0  # right of centre: theta > 0 (SPEC 4)


def test_video_left_right_centre_absent(tmp_path: Path):
    path = _video(tmp_path / "targets.avi", list(SEGMENTS.values()))
    source = VideoCaptureSource(str(path))
    detector = RedTargetDetector(SETTINGS)
    results = []
    while (frame := source.read()) is not None:
        results.append(detector.detect(frame))
    source.close()
    assert len(results) == 8 * len(SEGMENTS)
    by_segment = dict(zip(SEGMENTS, [results[i * 8 : (i + 1) * 8] for i in range(len(SEGMENTS))], strict=True))
    for name, u in SEGMENTS.items():
        for d in by_segment[name]:
            if u is None:
                assert not d.seen and d.theta_rad is None
                continue
            assert d.seen and abs(d.u_px - u) < 1.0  # MJPEG blurs edges, not centroids
            assert d.theta_rad == pytest.approx(_expected_theta(u), abs=math.radians(0.5))
    left, centre, right = (by_segment[n][0].theta_rad for n in ("left", "centre", "right"))
    assert left < -math.radians(20) and right > math.radians(20) and abs(centre) < math.radians(1)


def test_largest_red_blob_wins_and_tiny_specks_are_ignored():
    detector = RedTargetDetector(CameraSettings(width_px=W, height_px=H, min_area_px=20))
    frame = _frame(None)
    cv2.rectangle(frame, (10, 10), (13, 13), (30, 20, 210), -1)  # 16 px: below min_area
    assert not detector.detect(frame).seen
    cv2.rectangle(frame, (100, 40), (130, 70), (30, 20, 210), -1)  # the big one
    cv2.rectangle(frame, (20, 40), (30, 50), (30, 20, 210), -1)
    d = detector.detect(frame)
    assert d.seen and d.u_px == pytest.approx(115.0) and d.area_px == 31 * 31


def test_hue_wrap_both_red_ranges_are_red():
    detector = RedTargetDetector(SETTINGS)
    for bgr in [(20, 20, 220), (60, 0, 200)]:  # hue ~0 and hue ~170 (magenta-ish red)
        frame = _frame(None)
        cv2.rectangle(frame, (60, 40), (80, 60), bgr, -1)
        assert detector.detect(frame).seen, bgr


def test_steering_thread_never_blocks_and_goes_stale(tmp_path: Path):
    path = _video(tmp_path / "right.avi", [SEGMENTS["right"]], frames_each=15, fps=30.0)
    clock = WallClock()
    steering = CameraSteering(
        VideoCaptureSource(str(path)), RedTargetDetector(SETTINGS), clock=clock.now, max_age_s=0.2
    )
    assert steering.latest() is None  # nothing yet
    steering.start()
    seen = []
    t_end = time.monotonic() + 10.0
    while time.monotonic() < t_end and not steering.ended:
        d = steering.latest()
        if d is not None:
            seen.append(d.theta_rad)
        time.sleep(0.01)
    assert steering.ended and steering.frames == 15 and steering.error is None
    assert seen and all(t == pytest.approx(_expected_theta(SEGMENTS["right"]), abs=0.01) for t in seen)
    time.sleep(0.3)
    assert steering.latest() is None  # the video ended: the last detection is too old to steer by
    steering.stop()


class _StuckCamera:
    """A camera whose next frame never comes (until it is closed)."""

    close_unblocks = True

    def __init__(self):
        self.release = threading.Event()

    def read(self):
        self.release.wait()
        return None

    def close(self):
        self.release.set()


def test_latest_does_not_wait_for_a_stuck_camera():
    camera = _StuckCamera()
    steering = CameraSteering(camera, RedTargetDetector(SETTINGS), max_age_s=0.2).start()
    frame = _frame(SEGMENTS["left"])
    steering.process(frame)  # one detection published, then the camera hangs in read()
    assert steering.latest().theta_rad == pytest.approx(_expected_theta(SEGMENTS["left"]), abs=0.01)
    time.sleep(0.3)
    assert steering.latest() is None  # stale: no steering from an old frame, and no waiting
    assert not camera.release.is_set()  # the camera thread is still stuck in read()
    steering.stop()


def test_bad_sources_are_one_line_errors(tmp_path: Path):
    with pytest.raises(
        CameraError, match=r"camera.source: expected an OpenCV video source, '.*missing.avi' cannot be opened"
    ):
        open_frame_source(SETTINGS, source=str(tmp_path / "missing.avi"))
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"\x00" * 100)
    with pytest.raises(CameraError) as info:
        open_frame_source(SETTINGS, source=str(junk))
    assert "\n" not in str(info.value)


def test_the_loop_steers_from_the_video(tmp_path: Path):
    """Target on the right: theta > 0 reaches the brain and slows the right-side joints (y < 0)."""
    robot, _ = vector_robot("spider")
    hw = hardware_from_dict(
        hardware_dict(hinge_ids(robot), camera={"width_px": W, "height_px": H, "hfov_deg": HFOV_DEG})
    )
    path = _video(tmp_path / "right.avi", [SEGMENTS["right"]] * 2 + [None], frames_each=10, fps=20.0)
    bus, chip = fake_servo_hat()
    log = tmp_path / "run.mcap"
    result = run(
        robot,
        hw,
        bus=bus,
        duration_s=2.0,
        frame_source=VideoCaptureSource(str(path)),
        log_path=log,
        neutral_hold_s=0.1,
        pin_factory=MockFactory(pin_class=MockPWMPin),
    )
    assert result.stats.target_seen_ticks > 0
    steering = [m for _, _, m in read_messages(log, topics=["/steering"])]
    thetas = [m["theta_rad"] for m in steering if m["seen"]]
    assert thetas and all(t == pytest.approx(_expected_theta(SEGMENTS["right"]), abs=0.01) for t in thetas)
    assert not steering[-1]["seen"]  # the video ends with no target: steering stops
    events = [m["message"] for _, _, m in read_messages(log, topics=["/log"])]
    assert "no target seen: no steering" in events and "target seen: steering" in events
    detections = [m for _, _, m in read_messages(log, topics=["/camera/detection"])]
    assert len(detections) >= 20 and read_schemas(log)["/camera/image"] == "foxglove.CompressedImage"
    # right joints (negative y) are scaled by g(theta) < 1 while steering; the brain's own
    # unsteered outputs are logged beside the commands, so compare them tick by tick
    sides = {h.id: (h.position[1] > 0) - (h.position[1] < 0) for h in robot.body.hinges}
    joints = [m for _, _, m in read_messages(log, topics=["/joints"])]
    from shared_cpg import Controller

    reference = Controller(robot)
    next_tick = 0
    for joint_msg, steer_msg in zip(joints, steering, strict=True):
        for _ in range(joint_msg["tick"] - next_tick):  # ticks a loaded machine skipped
            reference.tick(None)
        next_tick = joint_msg["tick"] + 1
        unsteered = reference.tick(None)
        for hinge, target, free in zip(joint_msg["hinges"], joint_msg["targets_rad"], unsteered, strict=True):
            if steer_msg["seen"] and sides[hinge] < 0:
                assert abs(target) <= abs(free) + 1e-12
            else:
                assert target == pytest.approx(free)

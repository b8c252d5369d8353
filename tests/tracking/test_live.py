"""The live view: served on 127.0.0.1, seen in a real headless Chromium, never in the tracker's way."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
import urllib.request

import cv2
import numpy as np
import pytest

from tests.tracking.browser import Chromium, find_chromium
from tracking import floor_calibration as floor_cli
from tracking import live
from tracking.live import LiveView, Scene
from tracking.source import FrameSource
from tracking.track import TrackSettings, track_frames, track_source

from .conftest import ROBOT, ROOT


def _chromium() -> str:
    exe = find_chromium()
    if exe is None:
        if os.environ.get("CI") == "true":
            pytest.fail("chromium is not installed; CI installs it (.ci/run: apt-get install chromium)")
        pytest.skip(
            "chromium is not installed (Debian: apt-get install chromium); the live view's browser test needs it"
        )
    return exe


def _get(url: str) -> bytes:
    with urllib.request.urlopen(url, timeout=10) as response:
        return response.read()


def _magenta(image: np.ndarray) -> int:
    """Pixels of the trajectory's colour (magenta, allowing for JPEG)."""
    b, g, r = (image[..., i].astype(int) for i in range(3))
    return int(np.count_nonzero((r > 170) & (b > 170) & (g < 110)))


def _crop(png: bytes, rect: dict) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    x, y, w, h = (int(round(rect[k])) for k in ("x", "y", "width", "height"))
    return image[y + 2 : y + h - 2, x + 2 : x + w - 2]


def test_tracker_live_view_in_a_headless_browser(twin_run, tmp_path):
    """``tracking.track --view`` on a video: the page loads, its camera image changes between two
    screenshots, the trajectory is drawn on the image and on the plan, the status is shown; the
    run's result is the same as without the view."""
    exe = _chromium()
    out = tmp_path / "run"
    with Chromium(exe, tmp_path / "profile") as browser:
        tracker = subprocess.Popen(
            [
                sys.executable, "-m", "tracking.track", "--source", str(twin_run.video),
                "--camera", str(twin_run.camera_path), "--floor", str(twin_run.floor_path), "--out", str(out),
                "--robot", str(ROBOT), "--robot-tag", str(twin_run.robot_tag_path), "--terrain", "flat",
                "--view", "--view-port", "0",
            ],
            cwd=ROOT, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
        )  # fmt: skip
        try:
            line = tracker.stderr.readline()
            assert line.startswith("tracking.track: live view on http://127.0.0.1:"), line
            url = line.split(" on ")[1].split()[0]
            browser.open(url)
            assert browser.wait_for("document.readyState === 'complete' && document.title") == (
                "tracking.track - live view"
            )
            # 2.5 s into the run (the robot stands still for the video's first second), 2 s before its end
            browser.wait_for("window.liveView.imagesLoaded >= 1 && window.liveView.last.status.time_into_run_s >= 2.5")
            first_image = browser.evaluate("window.liveView.imagesLoaded")
            first = browser.screenshot()
            browser.wait_for(f"window.liveView.imagesLoaded >= {first_image + 2}")
            second = browser.screenshot()
            status = browser.evaluate("window.liveView.last.status")
            rows = browser.evaluate("document.getElementById('status').innerText")
            camera = browser.evaluate(
                "JSON.parse(JSON.stringify(document.getElementById('camera').getBoundingClientRect()))"
            )
            plan = browser.evaluate(
                "JSON.parse(JSON.stringify(document.getElementById('plan').getBoundingClientRect()))"
            )
            natural = browser.evaluate("window.liveView.natural")
        finally:
            stdout, stderr = tracker.communicate(timeout=120)
    assert tracker.returncode == 0, stderr
    assert natural == [960, 540]  # the 1280 x 720 frame, downscaled for the page
    (tmp_path / "first.png").write_bytes(first)
    (tmp_path / "second.png").write_bytes(second)
    a, b = _crop(first, camera), _crop(second, camera)
    assert a.shape == b.shape and a.size > 100_000
    assert np.abs(a.astype(int) - b.astype(int)).mean() > 0.5  # the camera image moved on
    assert _magenta(b) > 30  # the trajectory over the camera image
    assert _magenta(_crop(second, plan)) > 30  # and on the plan view
    assert status["tag_found"] is True and status["frames"] > 0
    for name in ("tag found", "frames per second", "time into run s", "targets reached"):
        assert name in rows
    # the view changes nothing in what is tracked and scored
    headless = track_source(str(twin_run.video), twin_run.camera, twin_run.floor, TrackSettings())
    assert json.loads((out / "fitness.json").read_text())["fitness"] == pytest.approx(headless.fitness, abs=1e-9)


def test_page_status_and_frame_are_served_offline(twin_run):
    """The page fetches nothing from elsewhere; status and frame come from the tool itself."""
    with LiveView("test", port=0) as view:
        frames = FrameSource(str(twin_run.video))
        records, _, _ = track_frames(
            (f for k, f in zip(range(20), frames, strict=False)), twin_run.camera, twin_run.floor,
            TrackSettings(start="now"), view=view,
        )  # fmt: skip
        frames.close()
        assert view.flush()
        page = _get(view.url).decode()
        status = json.loads(_get(view.url + "status.json"))
        jpeg = cv2.imdecode(np.frombuffer(_get(view.url + "frame.jpg"), np.uint8), cv2.IMREAD_COLOR)
    assert "http" not in page.replace("http://127.0.0.1", "")  # no CDN, no external script or font
    assert "<script>" in page and "status.json" in page and "frame.jpg" in page
    assert status["image"] >= 1 and status["status"]["frames"] == 20 and status["status"]["tag_found"] is True
    assert status["status"]["phase"] == "running" and status["plan"]["targets"] and not status["plan"]["provisional"]
    assert jpeg.shape == (540, 960, 3)


def test_tracking_never_waits_for_the_drawing_or_a_stalled_browser(twin_run, monkeypatch):
    """The drawing thread blocked and two browsers that never read: every frame is still tracked,
    and once the drawing resumes a new browser gets the newest frame."""
    release = threading.Event()
    drawn = []
    real_draw = live.draw_scene

    def blocked_draw(scene, **kwargs):
        release.wait()
        drawn.append(scene.status.get("frames"))
        return real_draw(scene, **kwargs)

    monkeypatch.setattr(live, "draw_scene", blocked_draw)
    with LiveView("test", port=0) as view:
        stalled = []
        for request in (b"GET /frame.jpg HTTP/1.1\r\nHost: x\r\n\r\n", b"GET /status.json HTTP/1.1\r\n"):
            s = socket.create_connection(("127.0.0.1", view.port))
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1024)
            s.sendall(request)  # and never read, or never finish the request
            stalled.append(s)
        result = []
        worker = threading.Thread(
            target=lambda: result.append(
                track_frames(
                    FrameSource(str(twin_run.video)), twin_run.camera, twin_run.floor,
                    TrackSettings(start="now", duration_s=2.0), view=view,
                )
            ),
            daemon=True,
        )  # fmt: skip
        worker.start()
        worker.join(timeout=120)
        assert not worker.is_alive(), "the tracker waited for the live view"
        records = result[0][0]
        assert records[-1].t_s > 3.0 and len(records) == records[-1].frame + 1  # 2 s run + 1 s tail, all tracked
        assert drawn == []
        release.set()
        deadline = time.monotonic() + 60
        while json.loads(_get(view.url + "status.json"))["status"].get("frames") != len(records):
            assert time.monotonic() < deadline, "the newest frame was never drawn"
            time.sleep(0.05)
        for s in stalled:
            s.close()
    # the scene taken before the block and the newest one: everything between was skipped
    assert len(drawn) == 2 and drawn[-1] == len(records)


def test_floor_calibration_view_outlines_the_tags_and_shows_the_fit(twin_run, monkeypatch, capsys, tmp_path):
    scenes = []
    real_show = LiveView.show
    monkeypatch.setattr(LiveView, "show", lambda self, scene: (scenes.append(scene), real_show(self, scene)))
    out = tmp_path / "floor.json"
    args = ["--source", str(twin_run.video), "--camera", str(twin_run.camera_path)]
    args += ["--layout", str(twin_run.folder / "floor_layout.json"), "--out", str(out), "--frames", "3"]
    assert floor_cli.main([*args, "--view", "--view-port", "0"]) == 0
    err = capsys.readouterr().err
    assert err.startswith("calibration.floor: live view on http://127.0.0.1:")
    assert [s.status["phase"] for s in scenes] == ["taking the calibration frames"] * 3 + ["fitted"]
    assert sorted(scenes[0].status["floor_tags_found"]) == list(range(1, 9))
    assert sum(kind == "floor_tag" for _, kind, _ in scenes[0].outlines) == 8
    fitted = scenes[-1]
    assert fitted.status["residual_mm_max"] < 5 and len(fitted.paths) == 8 + 2  # tags reprojected, axes
    image = live.draw_scene(fitted)
    assert image.shape == (540, 960, 3)


def test_a_port_in_use_is_one_line_exit_2(twin_run, capsys, tmp_path):
    with LiveView("test", port=0) as taken:
        rc = floor_cli.main(
            [
                "--source", str(twin_run.video), "--camera", str(twin_run.camera_path),
                "--layout", str(twin_run.folder / "floor_layout.json"), "--out", str(tmp_path / "f.json"),
                "--view", "--view-port", str(taken.port),
            ]
        )  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert err.startswith(f"--view-port: expected a free TCP port on 127.0.0.1, {taken.port} is not")
    assert not (tmp_path / "f.json").exists()


def test_scene_drawing_downscales_and_draws_every_kind():
    frame = np.full((720, 1280), 100, np.uint8)
    scene = Scene(
        frame,
        outlines=[(np.array([[100, 100], [200, 100], [200, 200], [100, 200]], float), "tag", "robot tag 0")],
        paths=[(np.array([[0, 0], [1279, 719]], float), "trajectory", False, 2)],
        marks=[(np.array([640, 360], float), "target", "P1")],
    )
    image = live.draw_scene(scene)
    assert image.shape == (540, 960, 3)
    assert _magenta(image) > 500  # the diagonal trajectory
    assert tuple(image[75, 112]) == live.COLOURS["tag"]  # the outline's top edge, scaled by 0.75

"""The live view: served on 127.0.0.1, seen in a real headless Chromium, never in the tracker's way."""

from __future__ import annotations

import base64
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


def _rect(browser: Chromium, element: str) -> dict:
    return browser.evaluate(f"JSON.parse(JSON.stringify(document.getElementById('{element}').getBoundingClientRect()))")


def _floor_tag_blue(image: np.ndarray) -> int:
    """Pixels of the floor tags' outline colour (BGR 255, 160, 0, allowing for JPEG)."""
    b, g, r = (image[..., i].astype(int) for i in range(3))
    return int(np.count_nonzero((b > 200) & (g > 110) & (g < 210) & (r < 80)))


def test_tracker_live_view_in_a_headless_browser(twin_run, tmp_path):
    """``tracking.track --view`` on a video, seen at 1280 x 800: the page loads and fits the window
    (the plan beside the image, the status above the fold); the camera image moves on, with the
    trajectory, the robot's tag and the floor tags drawn; the page shows at least 80 % of the
    images the view draws, through the robot's occlusion; when the run ends it shows the scored
    fitness and phase; the run's result is the same as without the view."""
    exe = _chromium()
    out = tmp_path / "run"
    with Chromium(exe, tmp_path / "profile", width=1280, height=800) as browser:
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
            camera, plan, table = _rect(browser, "camera"), _rect(browser, "plan"), _rect(browser, "status")
            natural = browser.evaluate("window.liveView.natural")
            page = browser.evaluate(
                "[document.documentElement.scrollWidth, document.documentElement.scrollHeight, innerWidth, innerHeight]"
            )
            browser.wait_for("window.liveView.final", timeout_s=60)
            counts = browser.evaluate("window.liveView")
            outcome = browser.evaluate("document.getElementById('outcome').innerText")
            final_rows = browser.evaluate("document.getElementById('status').innerText")
            final_table = _rect(browser, "status")
        finally:
            stdout, stderr = tracker.communicate(timeout=120)
    assert tracker.returncode == 0, stderr
    assert natural == [960, 540]  # the 1280 x 720 frame, downscaled for the page
    (tmp_path / "first.png").write_bytes(first)
    (tmp_path / "second.png").write_bytes(second)
    # the whole page in a 1280 x 800 window: no scrolling, the plan beside the image, the status in view
    width, height, inner_w, inner_h = page
    assert (inner_w, inner_h) == (1280, 800) and width <= inner_w and height <= inner_h
    assert plan["x"] >= camera["x"] + camera["width"] and plan["y"] < camera["y"] + camera["height"]
    assert camera["y"] + camera["height"] <= inner_h and table["y"] + table["height"] <= inner_h
    assert final_table["y"] + final_table["height"] <= inner_h
    a, b = _crop(first, camera), _crop(second, camera)
    assert a.shape == b.shape and a.size > 100_000
    assert np.abs(a.astype(int) - b.astype(int)).mean() > 0.5  # the camera image moved on
    assert _magenta(b) > 30  # the trajectory over the camera image
    assert _magenta(_crop(second, plan)) > 30  # and on the plan view
    assert _floor_tag_blue(b) > 200  # the floor tags outlined where the floor calibration puts them
    assert status["tag_found"] is True and status["frames"] > 0
    for name in ("tag found", "frames per second", "time into run s", "targets reached"):
        assert name in rows
    # images at the rate they are drawn, through the occlusion (frames 95-104 hide the tag)
    drawn = counts["lastImage"] - counts["firstImage"] + 1
    assert drawn >= 20 and counts["imagesLoaded"] >= 0.8 * drawn, counts
    assert counts["tagLost"] >= 1
    # the run's end: the scored fitness and the phase, as the tool wrote them
    fitness = json.loads((out / "fitness.json").read_text())["fitness"]
    assert f"fitness {fitness:.4f}" in outcome and str(out) in outcome
    assert counts["last"]["status"]["phase"] == "finished" and f"{fitness:.4f}" in final_rows
    # the view changes nothing in what is tracked and scored
    headless = track_source(str(twin_run.video), twin_run.camera, twin_run.floor, TrackSettings())
    assert fitness == pytest.approx(headless.fitness, abs=1e-9)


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
    assert "<script>" in page and 'EventSource("/events")' in page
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


def test_labels_never_overprint_each_other_or_the_robots_tag():
    """The robot standing on the floor's origin: its tag's label, the origin's, the start's and a
    target's all land clear of each other and of the tag's outline."""
    frame = np.full((720, 1280), 100, np.uint8)
    tag = np.array([[600, 340], [680, 340], [680, 420], [600, 420]], float)
    scene = Scene(
        frame,
        outlines=[(tag, "tag", "robot tag 0")],
        marks=[
            (np.array([640, 380], float), "text", "floor (0, 0)"),
            (np.array([642, 378], float), "start", "start"),
            (np.array([700, 330], float), "target", "P1"),
        ],
    )
    labels: list = []
    image = live.draw_scene(scene, labels=labels)
    assert [text for text, _ in labels] == ["robot tag 0", "floor (0, 0)", "start", "P1"]
    tag_box = tuple(int(v) for v in (450, 255, 61, 61))  # the outline, scaled by 0.75
    boxes = [box for _, box in labels]
    for i, box in enumerate(boxes):
        x, y, w, h = box
        assert 0 <= x and 0 <= y and x + w <= image.shape[1] and y + h <= image.shape[0]
        assert not live._overlaps(box, tag_box, margin=0)
        for other in boxes[i + 1 :]:
            assert not live._overlaps(box, other, margin=0), (box, other)


def _sse_messages(sock: socket.socket, count: int) -> list[dict]:
    buffer, messages = b"", []
    while len(messages) < count:
        chunk = sock.recv(1 << 16)
        if not chunk:
            break
        buffer += chunk
        while b"\n\n" in buffer:
            block, buffer = buffer.split(b"\n\n", 1)
            if block.startswith(b"data: "):
                messages.append(json.loads(block[6:]))
    return messages


def test_the_stream_pushes_each_image_with_its_status_and_then_the_outcome(twin_run):
    """``/events``: an image as soon as one is drawn, with the status of the same moment; at
    close, the final message with the outcome the tool gave, and the stream ends."""
    with LiveView("test", port=0) as view:
        sock = socket.create_connection(("127.0.0.1", view.port), timeout=20)
        sock.sendall(b"GET /events HTTP/1.1\r\nHost: x\r\n\r\n")
        frames = FrameSource(str(twin_run.video))
        records, _, _ = track_frames(
            (f for k, f in zip(range(12), frames, strict=False)), twin_run.camera, twin_run.floor,
            TrackSettings(start="now"), view=view,
        )  # fmt: skip
        frames.close()
        assert view.flush()
        first = _sse_messages(sock, 1)[0]
        view.finish({"phase": "finished", "fitness": 0.5}, "finished: fitness 0.5000")
    rest = _sse_messages(sock, 10)
    sock.close()
    image = cv2.imdecode(np.frombuffer(base64.b64decode(first["jpeg"]), np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (540, 960, 3) and first["image"] >= 1 and first["status"]["frames"] >= 1
    final = rest[-1]
    assert final["final"] is True and final["outcome"] == "finished: fitness 0.5000" and not final["failed"]
    assert final["status"]["phase"] == "finished" and final["status"]["frames"] == 12  # merged into the last
    assert all(m["image"] <= final["image"] for m in rest)


def test_floor_tags_recorded_in_the_floor_file_and_old_files_still_read(twin_run, tmp_path):
    """The floor file carries the corners of the tags it was fitted on (the tracker's page
    outlines them); a file written before that still reads, with none."""
    from tracking.calibration_files import CalibrationFileError, load_floor, load_layout

    layout = load_layout(twin_run.folder / "floor_layout.json")
    corners = dict(twin_run.floor.tag_corners_m)
    assert sorted(corners) == sorted(t.id for t in layout.tags)
    tag = layout.tags[0]
    assert np.allclose(corners[tag.id], layout.corners_m(tag)[:, :2])
    data = json.loads(twin_run.floor_path.read_text())
    del data["tag_corners_m"]
    old = tmp_path / "old.json"
    old.write_text(json.dumps(data))
    assert load_floor(old).tag_corners_m == () and load_floor(old).rvec == twin_run.floor.rvec
    data["tag_corners_m"] = [{"id": 1, "corners": [[0, 0], [1, 0], [1, 1]]}]
    old.write_text(json.dumps(data))
    with pytest.raises(CalibrationFileError, match=r"tag_corners_m\[0\]\.corners: expected 4"):
        load_floor(old)

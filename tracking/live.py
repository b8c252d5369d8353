"""The live view: a page on 127.0.0.1 showing what the overhead camera sees while a tool runs.

    python -m tracking.track --source 0 ... --view          # then open http://127.0.0.1:8765/
    python -m calibration.floor --source 0 ... --view

The page (:mod:`tracking.live_page`: one HTML file, its script inline, nothing fetched from
elsewhere, so it works offline) holds one server-sent-events stream open, ``/events``, on
which every image the view draws is pushed with its status and plan: the camera image with the
robot's tag and the floor tags outlined, the floor frame's axes, the targets and their reach
radius, the trajectory so far, and beside it a plan view of the floor and the status (tag found,
frames per second, time into the run, targets reached). When the tool finishes, one last
message carries its outcome (the scored fitness, where the results are), and the page keeps
showing it. ``/status.json`` and ``/frame.jpg`` serve the newest status and image to scripts.

Threads, and why tracking never waits for a browser: the tool calls :meth:`LiveView.show`
with the frame and what it knows, which only replaces one reference under a lock (no copy, no
drawing, no encoding). A drawing thread takes the newest of those, at most ``max_fps`` times a
second, draws the overlay with OpenCV on a downscaled copy and encodes one JPEG; frames shown
in between are simply skipped. The HTTP server (standard library, one thread per request,
daemon threads, a socket timeout) only hands out the newest JPEG and status bytes, so a slow or
stalled browser holds one of its own threads, never the tracker or the drawing thread; a stream
that has not taken the newest image when a newer one comes skips to the newer one.

Only ``127.0.0.1`` is served: the page shows the lab, and nothing on it needs to be reachable
from elsewhere.
"""

from __future__ import annotations

import base64
import http.server
import json
import math
import socketserver
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from shared_cpg.cli import integer

from .live_page import PAGE

DEFAULT_PORT = 8765
HOST = "127.0.0.1"


def add_view_options(parser: Any, shows: str) -> None:
    """``--view`` and ``--view-port``, the same for every command with a live view; ``shows`` says
    what the page shows (and anything else ``--view`` changes)."""
    parser.add_argument("--view", action="store_true", help=f"serve a live view on http://{HOST}:PORT/ ({shows})")
    parser.add_argument(
        "--view-port",
        type=integer(0, 65535),
        default=DEFAULT_PORT,
        help=f"port of the live view (default {DEFAULT_PORT}; 0: any free one)",
    )


#: BGR colours of the overlay (the page's legend uses the same ones).
COLOURS = {
    "tag": (0, 200, 255),
    "floor_tag": (255, 160, 0),
    "trajectory": (255, 0, 255),
    "target": (40, 40, 230),
    "target_reached": (60, 200, 60),
    "axis_x": (0, 0, 255),
    "axis_y": (0, 200, 0),
    "start": (60, 200, 60),
    "text": (255, 255, 255),
}


class ViewError(OSError):
    """The live view could not be served (port in use, no such address); one line."""


@dataclass
class Scene:
    """What to draw over one frame, in the frame's pixels.

    Attributes:
        frame: the grey (or BGR) camera frame, full size.
        outlines: (corners (N, 2) px, colour name, label) of tags to outline (closed).
        paths: (points (N, 2) px, colour name, closed, thickness) polylines: the trajectory, the
            floor axes, target circles.
        marks: (point px, colour name, label) small labelled dots.
        status: the JSON status shown beside the image (tag found, fps, run time...).
        plan: floor-frame data for the page's plan view (trajectory, targets, radius, tags).
    """

    frame: np.ndarray
    outlines: list[tuple[np.ndarray, str, str]] = field(default_factory=list)
    paths: list[tuple[np.ndarray, str, bool, int]] = field(default_factory=list)
    marks: list[tuple[np.ndarray, str, str]] = field(default_factory=list)
    status: dict[str, Any] = field(default_factory=dict)
    plan: dict[str, Any] = field(default_factory=dict)


#: A label's box: (left, top, width, height) in the drawn image's pixels.
Box = tuple[int, int, int, int]

_FONT = cv2.FONT_HERSHEY_SIMPLEX


def _overlaps(a: Box, b: Box, margin: int = 2) -> bool:
    return (
        a[0] < b[0] + b[2] + margin
        and b[0] < a[0] + a[2] + margin
        and a[1] < b[1] + b[3] + margin
        and b[1] < a[1] + a[3] + margin
    )


def place_label(
    size: tuple[int, int], candidates: list[tuple[int, int]], taken: list[Box], image: tuple[int, int]
) -> Box:
    """The first candidate top-left corner whose box lies in the image and clear of ``taken``; if
    none is, the one overlapping the fewest boxes (a label is never dropped)."""
    w, h = size
    best: tuple[int, Box] | None = None
    for x, y in candidates:
        box = (x, y, w, h)
        inside = x >= 0 and y >= 0 and x + w <= image[0] and y + h <= image[1]
        clashes = sum(_overlaps(box, other) for other in taken) + (0 if inside else 100)
        if clashes == 0:
            return box
        if best is None or clashes < best[0]:
            best = (clashes, box)
    assert best is not None
    return best[1]


def _around_point(p: tuple[float, float], w: int, h: int) -> list[tuple[int, int]]:
    x, y = int(round(p[0])), int(round(p[1]))
    spots = []
    for gap in (7, 18, 34):
        spots += [(x + gap, y - gap - h), (x + gap, y + gap), (x - gap - w, y - gap - h), (x - gap - w, y + gap)]
        spots += [(x - w // 2, y - gap - h), (x - w // 2, y + gap)]
    return spots


def _around_box(box: Box, w: int, h: int) -> list[tuple[int, int]]:
    x, y, bw, bh = box
    return [(x, y - 4 - h), (x, y + bh + 4), (x + bw + 4, y), (x - 4 - w, y), (x + bw - w, y - 4 - h)]


def draw_scene(scene: Scene, *, max_width: int = 960, labels: list[tuple[str, Box]] | None = None) -> np.ndarray:
    """The frame, downscaled to at most ``max_width`` pixels wide, with the scene drawn on it (BGR).

    Labels are drawn last, each on a dark box placed next to what it names where it overprints
    no other label and no outlined tag (the robot's label first, then the marks in order);
    ``labels``, when given, receives each (text, box).
    """
    frame = scene.frame
    h, w = frame.shape[:2]
    scale = min(1.0, max_width / w)
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    image = cv2.resize(frame, size, interpolation=cv2.INTER_AREA) if scale < 1.0 else frame.copy()
    if image.ndim == 2:
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)

    def px(points: np.ndarray) -> np.ndarray:
        return np.round(np.asarray(points, dtype=np.float64).reshape(-1, 2) * scale * 8).astype(np.int32)

    def lines(trajectory: bool) -> None:
        for points, colour, closed, thickness in scene.paths:
            if len(points) >= 2 and (colour == "trajectory") == trajectory:
                cv2.polylines(image, [px(points)], closed, COLOURS[colour], thickness, cv2.LINE_AA, shift=3)

    lines(trajectory=False)
    wanted: list[tuple[str, str, float, list[tuple[int, int]]]] = []  # text, colour, font scale, spots
    taken: list[Box] = []
    for corners, colour, label in scene.outlines:
        cv2.polylines(image, [px(corners)], True, COLOURS[colour], 2, cv2.LINE_AA, shift=3)
        points = np.asarray(corners, dtype=np.float64).reshape(-1, 2) * scale
        (x0, y0), (x1, y1) = points.min(axis=0), points.max(axis=0)
        box = (int(x0), int(y0), int(x1 - x0) + 1, int(y1 - y0) + 1)
        taken.append(box)
        if label:
            bw, bh, _ = _text_box(label, 0.45)
            wanted.append((label, colour, 0.45, _around_box(box, bw, bh)))
    # the robot's tag first: where the robot is matters most
    wanted.sort(key=lambda item: item[1] != "tag")
    lines(trajectory=True)  # over the tag's outline: where the robot went matters most
    for point, colour, label in scene.marks:
        centre = tuple(int(v) for v in px(point)[0])
        cv2.circle(image, centre, 4 * 8, COLOURS[colour], -1, cv2.LINE_AA, shift=3)
        if label:
            p = np.asarray(point, dtype=np.float64).reshape(2) * scale
            bw, bh, _ = _text_box(label, 0.5)
            wanted.append((label, colour, 0.5, _around_point((p[0], p[1]), bw, bh)))
    for text, colour, font_scale, spots in wanted:
        bw, bh, base = _text_box(text, font_scale)
        box = place_label((bw, bh), spots, taken, size)
        taken.append(box)
        x, y = box[:2]
        cv2.rectangle(image, (x, y), (x + bw - 1, y + bh - 1), (32, 32, 32), -1)
        cv2.putText(image, text, (x + 2, y + bh - 2 - base), _FONT, font_scale, COLOURS[colour], 1, cv2.LINE_AA)
        if labels is not None:
            labels.append((text, box))
    return image


def _text_box(text: str, font_scale: float) -> tuple[int, int, int]:
    """(width, height, baseline) of a label's dark box (2 px of margin around the text)."""
    (tw, th), base = cv2.getTextSize(text, _FONT, font_scale, 1)
    return tw + 4, th + base + 4, base


class LiveView:
    """Serves the newest scene on ``http://127.0.0.1:PORT/`` (see the module docstring).

    Args:
        title: shown as the page's heading (the tool's name).
        port: TCP port on 127.0.0.1; 0 picks a free one (:attr:`url` says which).
        max_fps: the most images drawn and encoded per second.
        quality: JPEG quality.
        linger_s: at :meth:`close`, how long to wait for open pages to take the final message.
    """

    def __init__(
        self, title: str, *, port: int = DEFAULT_PORT, max_fps: float = 10.0, quality: int = 75, linger_s: float = 3.0
    ):
        self.title = title
        self.max_fps = max_fps
        self.quality = quality
        self.linger_s = linger_s
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)  # a new image, or the final message
        self._pending: Scene | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._jpeg = b""
        self._latest: dict[str, Any] = {"image": 0, "title": title, "status": {}, "plan": {}}
        self._status = _dumps(self._latest)
        self._event = b""  # the newest message for the streams (status, plan and the image in base64)
        self._version = 0  # counts the messages; a stream sends whenever it moved on
        self._final = False
        self._outcome: dict[str, Any] | None = None
        self._streams = 0
        self._image = 0
        self._shown = 0
        self._done = 0
        self.images_drawn = 0
        view = self

        class Handler(http.server.BaseHTTPRequestHandler):
            timeout = 5.0  # a browser that stops reading loses its connection, nothing else

            def do_GET(self) -> None:  # noqa: N802 - the http.server name
                view._serve(self)

            def log_message(self, *args: Any) -> None:
                pass

        class Server(socketserver.ThreadingMixIn, http.server.HTTPServer):
            daemon_threads = True
            allow_reuse_address = True

        try:
            self._server = Server((HOST, port), Handler)
        except OSError as error:
            raise ViewError(
                f"--view-port: expected a free TCP port on {HOST}, {port} is not ({error.strerror}); "
                "pick another, or 0 for any free one"
            ) from None
        self.port = int(self._server.server_address[1])
        self._threads = [
            threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.2}, daemon=True),
            threading.Thread(target=self._draw_loop, daemon=True),
        ]
        for thread in self._threads:
            thread.start()

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.port}/"

    # --------------------------------------------------------------------------- the tool's side

    def show(self, scene: Scene) -> None:
        """Offer a scene; returns at once (the newest scene replaces one not drawn yet)."""
        with self._lock:
            self._pending = scene
            self._shown += 1
        self._wake.set()

    def show_lazy(self, make: Callable[[], Scene]) -> None:
        """Offer a scene built only if and when it is drawn (``make`` runs on the drawing thread)."""
        self.show(_Lazy(make))  # type: ignore[arg-type]

    def finish(self, status: dict[str, Any], summary: str, *, failed: bool = False) -> None:
        """Say how the tool ended: ``status`` (for example the phase and the scored fitness) is
        merged into the last image's status, ``summary`` is the page's headline; sent at
        :meth:`close`, after the last image."""
        self._outcome = {"status": dict(status), "outcome": summary, "failed": failed}

    def close(self) -> None:
        """Draw what is pending, send the final message, give open pages up to ``linger_s`` to
        take it, then stop serving."""
        self._stop.set()
        self._wake.set()
        self._threads[1].join(timeout=5)
        outcome = self._outcome or {"status": {}, "outcome": "the tool has stopped", "failed": False}
        with self._changed:
            final = {
                **self._latest,
                "status": {**self._latest.get("status", {}), **outcome["status"]},
                "final": True,
                "outcome": outcome["outcome"],
                "failed": outcome["failed"],
            }
            self._status = _dumps(final)
            self._event = _dumps({**final, "jpeg": base64.b64encode(self._jpeg).decode("ascii")})
            self._final = True
            self._version += 1
            self._changed.notify_all()
            self._changed.wait_for(lambda: self._streams == 0, timeout=self.linger_s)
        self._server.shutdown()
        self._server.server_close()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------------------- drawing thread

    def flush(self, timeout_s: float = 10.0) -> bool:
        """Wait until every scene offered so far is drawn or skipped (tests, the end of a run)."""
        with self._changed:
            return self._changed.wait_for(lambda: self._done >= self._shown, timeout=timeout_s)

    def _draw_loop(self) -> None:
        period = 1.0 / self.max_fps
        while True:
            self._wake.wait()
            with self._lock:
                scene, self._pending = self._pending, None
                taken = self._shown
                self._wake.clear()
            if scene is not None:
                started = time.monotonic()
                self._draw(scene)
                with self._changed:
                    self._done = taken
                    self._changed.notify_all()
                if not self._stop.is_set():
                    time.sleep(max(0.0, period - (time.monotonic() - started)))
            if self._stop.is_set():
                with self._lock:
                    scene, self._pending = self._pending, None
                    taken = self._shown
                if scene is not None:
                    self._draw(scene)
                with self._changed:
                    self._done = taken
                    self._changed.notify_all()
                return

    def _draw(self, scene: Scene) -> None:
        try:
            if isinstance(scene, _Lazy):
                scene = scene.make()
            image = draw_scene(scene)
            ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
            if not ok:
                return
            jpeg = data.tobytes()
            latest = {
                "image": self._image + 1,
                "title": self.title,
                "status": scene.status,
                "plan": scene.plan,
                "width": int(image.shape[1]),
                "height": int(image.shape[0]),
            }
            status = _dumps(latest)
            event = _dumps({**latest, "jpeg": base64.b64encode(jpeg).decode("ascii")})
        except Exception as error:  # a drawing bug must not stop the tool; the page says it
            message = {
                "image": self._image,
                "title": self.title,
                "error": f"live view: {error.__class__.__name__}: {error}",
            }
            with self._changed:
                self._status = self._event = json.dumps(message).encode()
                self._version += 1
                self._changed.notify_all()
            return
        with self._changed:
            self._image += 1
            self._jpeg, self._latest, self._status, self._event = jpeg, latest, status, event
            self._version += 1
            self._changed.notify_all()
        self.images_drawn += 1

    # ------------------------------------------------------------------------------ server thread

    def _serve(self, handler: http.server.BaseHTTPRequestHandler) -> None:
        path = handler.path.split("?", 1)[0]
        if path == "/events":
            self._stream(handler)
            return
        with self._lock:
            jpeg, status = self._jpeg, self._status
        if path in ("/", "/index.html"):
            body, kind = PAGE.replace("__TITLE__", _html_text(self.title)).encode(), "text/html; charset=utf-8"
        elif path == "/frame.jpg" and jpeg:
            body, kind = jpeg, "image/jpeg"
        elif path == "/status.json":
            body, kind = status, "application/json"
        else:
            handler.send_error(404, "not here: try / , /events, /frame.jpg or /status.json")
            return
        try:
            handler.send_response(200)
            handler.send_header("Content-Type", kind)
            handler.send_header("Content-Length", str(len(body)))
            handler.send_header("Cache-Control", "no-store")
            handler.end_headers()
            handler.wfile.write(body)
        except OSError:  # the browser went away or stopped reading
            pass

    def _stream(self, handler: http.server.BaseHTTPRequestHandler) -> None:
        """Server-sent events: the newest message whenever there is a newer one than the last
        sent (images drawn while one is being written are skipped), until the final one."""
        sent = 0
        with self._lock:
            self._streams += 1
        try:
            handler.send_response(200)
            handler.send_header("Content-Type", "text/event-stream")
            handler.send_header("Cache-Control", "no-store")
            handler.end_headers()
            while True:
                with self._changed:
                    self._changed.wait_for(lambda sent=sent: self._version != sent, timeout=10.0)
                    version, event, final = self._version, self._event, self._final
                if version == sent:  # nothing new for a while: a comment keeps the connection alive
                    handler.wfile.write(b": waiting\n\n")
                    continue
                handler.wfile.write(b"data: " + event + b"\n\n")
                sent = version
                if final:
                    return
        except OSError:  # the browser went away or stopped reading
            pass
        finally:
            with self._changed:
                self._streams -= 1
                self._changed.notify_all()


@dataclass
class _Lazy:
    make: Callable[[], Scene]


def _dumps(message: dict[str, Any]) -> bytes:
    return json.dumps(message, allow_nan=False, default=_json_default).encode()


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(type(value).__name__)


def _html_text(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def finite(value: float | None, digits: int = 4) -> float | None:
    """A number for the status JSON (None for NaN or infinity, which JSON cannot carry)."""
    return None if value is None or not math.isfinite(value) else round(float(value), digits)

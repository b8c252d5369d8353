"""The live view: a page on 127.0.0.1 showing what the overhead camera sees while a tool runs.

    python -m tracking.track --source 0 ... --view          # then open http://127.0.0.1:8765/
    python -m calibration.floor --source 0 ... --view

The page (one HTML file with its script inline, nothing fetched from elsewhere, so it works
offline) polls ``/status.json`` four times a second and reloads ``/frame.jpg`` when a newer
frame is there: the camera image with the detected tags outlined, the floor frame's axes, the
targets and their reach radius, the trajectory so far, and beside it a plan view of the floor
and the status (tag found, frames per second, time into the run, targets reached).

Threads, and why tracking never waits for a browser: the tool calls :meth:`LiveView.show`
with the frame and what it knows, which only replaces one reference under a lock (no copy, no
drawing, no encoding). A drawing thread takes the newest of those, at most ``max_fps`` times a
second, draws the overlay with OpenCV on a downscaled copy and encodes one JPEG; frames shown
in between are simply skipped. The HTTP server (standard library, one thread per request,
daemon threads, a socket timeout) only hands out the newest JPEG and status bytes, so a slow or
stalled browser holds one of its own threads, never the tracker or the drawing thread.

Only ``127.0.0.1`` is served: the page shows the lab, and nothing on it needs to be reachable
from elsewhere.
"""

from __future__ import annotations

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


def draw_scene(scene: Scene, *, max_width: int = 960) -> np.ndarray:
    """The frame, downscaled to at most ``max_width`` pixels wide, with the scene drawn on it (BGR)."""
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
    for corners, colour, label in scene.outlines:
        cv2.polylines(image, [px(corners)], True, COLOURS[colour], 2, cv2.LINE_AA, shift=3)
        if label:
            corner = np.asarray(corners, dtype=np.float64).reshape(-1, 2).min(axis=0) * scale
            cv2.putText(
                image, label, (int(corner[0]), int(corner[1]) - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                COLOURS[colour], 1, cv2.LINE_AA,
            )  # fmt: skip
    lines(trajectory=True)  # over the tag's outline: where the robot went matters most
    for point, colour, label in scene.marks:
        centre = tuple(int(v) for v in px(point)[0])
        cv2.circle(image, centre, 4 * 8, COLOURS[colour], -1, cv2.LINE_AA, shift=3)
        if label:
            p = np.asarray(point, dtype=np.float64).reshape(2) * scale
            cv2.putText(
                image, label, (int(p[0]) + 6, int(p[1]) - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.5, COLOURS[colour], 1,
                cv2.LINE_AA,
            )  # fmt: skip
    return image


class LiveView:
    """Serves the newest scene on ``http://127.0.0.1:PORT/`` (see the module docstring).

    Args:
        title: shown as the page's heading (the tool's name).
        port: TCP port on 127.0.0.1; 0 picks a free one (:attr:`url` says which).
        max_fps: the most images drawn and encoded per second.
        quality: JPEG quality.
    """

    def __init__(self, title: str, *, port: int = DEFAULT_PORT, max_fps: float = 10.0, quality: int = 75):
        self.title = title
        self.max_fps = max_fps
        self.quality = quality
        self._lock = threading.Lock()
        self._pending: Scene | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._jpeg = b""
        self._status = json.dumps({"image": 0, "title": title, "status": {}, "plan": {}}).encode()
        self._image = 0
        self._shown = 0
        self._finished = threading.Condition(self._lock)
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

    def close(self) -> None:
        """Draw what is pending, then stop serving."""
        self._stop.set()
        self._wake.set()
        self._threads[1].join(timeout=5)
        self._server.shutdown()
        self._server.server_close()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------------------- drawing thread

    def flush(self, timeout_s: float = 10.0) -> bool:
        """Wait until every scene offered so far is drawn or skipped (tests, the end of a run)."""
        with self._finished:
            return self._finished.wait_for(lambda: self._done >= self._shown, timeout=timeout_s)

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
                with self._finished:
                    self._done = taken
                    self._finished.notify_all()
                if not self._stop.is_set():
                    time.sleep(max(0.0, period - (time.monotonic() - started)))
            if self._stop.is_set():
                with self._lock:
                    scene, self._pending = self._pending, None
                    taken = self._shown
                if scene is not None:
                    self._draw(scene)
                with self._finished:
                    self._done = taken
                    self._finished.notify_all()
                return

    def _draw(self, scene: Scene) -> None:
        try:
            if isinstance(scene, _Lazy):
                scene = scene.make()
            image = draw_scene(scene)
            ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        except Exception as error:  # a drawing bug must not stop the tool; the page says it
            status = {"title": self.title, "error": f"live view: {error.__class__.__name__}: {error}"}
            with self._lock:
                self._status = json.dumps({"image": self._image, **status}).encode()
            return
        if not ok:
            return
        with self._lock:
            self._image += 1
            self._jpeg = data.tobytes()
            self._status = json.dumps(
                {
                    "image": self._image,
                    "title": self.title,
                    "status": scene.status,
                    "plan": scene.plan,
                    "width": int(image.shape[1]),
                    "height": int(image.shape[0]),
                },
                allow_nan=False,
                default=_json_default,
            ).encode()
        self.images_drawn += 1

    # ------------------------------------------------------------------------------ server thread

    def _serve(self, handler: http.server.BaseHTTPRequestHandler) -> None:
        path = handler.path.split("?", 1)[0]
        with self._lock:
            jpeg, status = self._jpeg, self._status
        if path in ("/", "/index.html"):
            body, kind = PAGE.replace("__TITLE__", _html_text(self.title)).encode(), "text/html; charset=utf-8"
        elif path == "/frame.jpg" and jpeg:
            body, kind = jpeg, "image/jpeg"
        elif path == "/status.json":
            body, kind = status, "application/json"
        else:
            handler.send_error(404, "not here: try / , /frame.jpg or /status.json")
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


@dataclass
class _Lazy:
    make: Callable[[], Scene]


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


PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>__TITLE__ - live view</title>
<style>
body{font-family:sans-serif;margin:12px;background:#1d1f21;color:#e0e0e0}
h1{font-size:18px;margin:0 0 8px}
#main{display:flex;gap:12px;flex-wrap:wrap;align-items:flex-start}
#camera{max-width:960px;width:100%;background:#000;display:block}
#plan{background:#fafafa;border:1px solid #444}
table{border-collapse:collapse;margin-top:8px;font-size:14px}
td{padding:2px 10px 2px 0}td:first-child{color:#9a9a9a}
.bad{color:#ff6b6b}.good{color:#7bd88f}
#legend span{margin-right:12px;font-size:13px}
</style></head><body>
<h1>__TITLE__ <span id="conn" class="bad">connecting...</span></h1>
<div id="main">
<div><img id="camera" alt="camera image"><div id="legend">
<span style="color:#ffc800">&#9632; robot tag</span><span style="color:#00a0ff">&#9632; floor tags</span>
<span style="color:#ff00ff">&#9632; trajectory</span><span style="color:#e62828">&#9675; targets (reach radius)</span>
<span style="color:#ff0000">x</span>/<span style="color:#00c800">y</span> floor axes</div></div>
<div><canvas id="plan" width="420" height="420"></canvas><table id="status"></table></div>
</div>
<script>
"use strict";
const img = document.getElementById("camera"), plan = document.getElementById("plan");
const table = document.getElementById("status"), conn = document.getElementById("conn");
let shown = -1, loading = false, failures = 0;
window.liveView = {statusPolls: 0, imagesLoaded: 0, planPoints: 0, last: null, natural: null};
img.onload = () => {
  loading = false; window.liveView.imagesLoaded += 1; window.liveView.natural = [img.naturalWidth, img.naturalHeight];
};
img.onerror = () => { loading = false; };
function row(name, value, cls) {
  const tr = document.createElement("tr"), a = document.createElement("td"), b = document.createElement("td");
  a.textContent = name; b.textContent = value; if (cls) b.className = cls; tr.append(a, b); return tr;
}
function showStatus(s) {
  table.replaceChildren();
  for (const [name, value] of Object.entries(s)) {
    let text = value, cls = "";
    if (value === true) { text = "yes"; cls = "good"; } else if (value === false) { text = "no"; cls = "bad"; }
    else if (value === null) { text = "-"; } else if (Array.isArray(value)) { text = value.join(", "); }
    table.append(row(name.replaceAll("_", " "), String(text), cls));
  }
}
function drawPlan(p) {
  const ctx = plan.getContext("2d"), W = plan.width, H = plan.height;
  ctx.clearRect(0, 0, W, H);
  const pts = [].concat(p.trajectory || [], p.targets || [], p.tags || [], [[0, 0]]);
  if (p.extent) pts.push(...p.extent);
  let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
  for (const [x, y] of pts) { x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y); }
  const r = p.radius_m || 0.1, pad = r + 0.1, span = Math.max(x1 - x0, y1 - y0) + 2 * pad;
  const s = W / span, cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
  const X = x => W / 2 + (x - cx) * s, Y = y => H / 2 - (y - cy) * s;
  ctx.lineWidth = 2;
  ctx.strokeStyle = "#ff0000"; ctx.beginPath(); ctx.moveTo(X(0), Y(0)); ctx.lineTo(X(0.3), Y(0)); ctx.stroke();
  ctx.strokeStyle = "#00c800"; ctx.beginPath(); ctx.moveTo(X(0), Y(0)); ctx.lineTo(X(0), Y(0.3)); ctx.stroke();
  ctx.fillStyle = "#00a0ff";
  for (const [x, y] of p.tags || []) ctx.fillRect(X(x) - 4, Y(y) - 4, 8, 8);
  (p.targets || []).forEach(([x, y], i) => {
    const reached = i < (p.targets_reached || 0);
    ctx.strokeStyle = reached ? "#3cc83c" : "#e62828"; ctx.setLineDash(p.provisional ? [5, 4] : []);
    ctx.beginPath(); ctx.arc(X(x), Y(y), r * s, 0, 2 * Math.PI); ctx.stroke();
    ctx.fillStyle = ctx.strokeStyle; ctx.fillText("P" + (i + 1), X(x) + 5, Y(y) - 5);
  });
  ctx.setLineDash([]);
  const t = p.trajectory || [];
  window.liveView.planPoints = t.length;
  if (t.length) {
    ctx.strokeStyle = "#ff00ff"; ctx.beginPath(); ctx.moveTo(X(t[0][0]), Y(t[0][1]));
    for (const [x, y] of t) ctx.lineTo(X(x), Y(y));
    ctx.stroke();
    const [ex, ey] = t[t.length - 1]; ctx.fillStyle = "#ff00ff"; ctx.beginPath(); ctx.arc(X(ex), Y(ey), 4, 0, 2 * Math.PI); ctx.fill();
  }
  if (p.start) { ctx.fillStyle = "#3cc83c"; ctx.beginPath(); ctx.arc(X(p.start[0]), Y(p.start[1]), 5, 0, 2 * Math.PI); ctx.fill(); }
  ctx.fillStyle = "#555"; ctx.fillText("floor frame, m (plan view)", 6, H - 6);
}
async function poll() {
  try {
    const response = await fetch("/status.json", {cache: "no-store"});
    const data = await response.json();
    failures = 0; conn.textContent = ""; window.liveView.statusPolls += 1; window.liveView.last = data;
    if (data.error) { conn.textContent = data.error; conn.className = "bad"; }
    showStatus(data.status || {});
    drawPlan(data.plan || {});
    if (data.image > shown && !loading) { loading = true; shown = data.image; img.src = "/frame.jpg?" + data.image; }
  } catch (e) {
    failures += 1;
    if (failures > 2) { conn.textContent = "(no answer: the tool has finished or stopped)"; conn.className = "bad"; }
  }
  setTimeout(poll, 250);
}
poll();
</script></body></html>
"""


# ------------------------------------------------------------------------------ what tools show


def _circle(centre: tuple[float, float], radius: float, height: float, sides: int = 48) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    return np.column_stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a), np.full(sides, height)])


def _to_floor(start: tuple[float, float, float], point: tuple[float, float]) -> tuple[float, float]:
    """A start-frame point in floor coordinates (the start frame: origin S, +x along h0)."""
    sx, sy, h0 = start
    c, s = math.cos(h0), math.sin(h0)
    return sx + c * point[0] - s * point[1], sy + s * point[0] + c * point[1]


@dataclass(frozen=True)
class TrackMoment:
    """What the tracker knows after one frame (cheap to make: references and numbers)."""

    frame: np.ndarray
    corners_px: np.ndarray | None
    records: list  # the tracker's FrameRecord list; only the first ``count`` are read
    count: int
    t_s: float
    wall_s: float
    start: tuple[float, float, float] | None
    t0_s: float | None
    phase: str


class TrackingScenes:
    """Builds the tracker's scenes (runs on the live view's drawing thread only).

    Args:
        camera, floor: the calibrations (to project floor points into the image).
        settings: the run's :class:`tracking.track.TrackSettings`.
        warnings: the tracker's warnings so far (shown in the status; appended to by the tracker).
    """

    def __init__(self, camera: Any, floor: Any, settings: Any, *, warnings: list[str] | None = None):
        self.camera = camera
        self.floor = floor
        self.settings = settings
        self.warnings = warnings if warnings is not None else []
        self._rate: list[tuple[float, int]] = []

    def _project(self, points: np.ndarray) -> np.ndarray:
        from .geometry import floor_to_pixels

        return floor_to_pixels(self.camera, self.floor, np.asarray(points, dtype=np.float64).reshape(-1, 3))

    def _fps(self, moment: TrackMoment) -> float | None:
        self._rate.append((moment.wall_s, moment.count))
        while len(self._rate) > 2 and moment.wall_s - self._rate[0][0] > 2.0:
            self._rate.pop(0)
        (w0, n0), (w1, n1) = self._rate[0], self._rate[-1]
        return (n1 - n0) / (w1 - w0) if w1 > w0 else None

    def targets_reached(self, observations: list, start: tuple[float, float, float], t0: float) -> int:
        """The scorer's count on the track so far: 5 Hz samples from t0, in the start frame."""
        from shared_cpg import point_navigation_fitness

        sx, sy, h0 = start
        c, s = math.cos(h0), math.sin(h0)
        samples, next_t = [], t0
        for o in observations:
            if o.t_s + 1e-9 >= next_t:
                dx, dy = o.x_m - sx, o.y_m - sy
                samples.append((c * dx + s * dy, -s * dx + c * dy))
                next_t += 0.2
        if not samples:
            return 0
        return point_navigation_fitness(samples, self.settings.targets).targets_reached

    def scene(self, moment: TrackMoment) -> Scene:
        settings = self.settings
        h = settings.tag_height_m
        observations = [r.observation for r in moment.records[: moment.count] if r.observation is not None]
        scene = Scene(moment.frame)
        axes = self._project([(0, 0, 0), (0.3, 0, 0), (0, 0.3, 0)])
        scene.paths.append((axes[[0, 1]], "axis_x", False, 2))
        scene.paths.append((axes[[0, 2]], "axis_y", False, 2))
        scene.marks.append((axes[0], "text", "floor (0, 0)"))
        track = np.array([(o.x_m, o.y_m, h) for o in observations]).reshape(-1, 3)
        if len(track) >= 2:
            scene.paths.append((self._project(track), "trajectory", False, 2))
        if moment.corners_px is not None:
            scene.outlines.append((moment.corners_px, "tag", f"robot tag {settings.tag_id}"))
        provisional = moment.start is None
        start = moment.start
        if start is None and observations:
            last = observations[-1]
            start = (last.x_m, last.y_m, last.heading_rad)
        reached = 0
        targets_floor: list[tuple[float, float]] = []
        if start is not None:
            if not provisional and moment.t0_s is not None:
                reached = self.targets_reached([o for o in observations if o.t_s >= moment.t0_s], start, moment.t0_s)
            for i, target in enumerate(settings.targets):
                tx, ty = _to_floor(start, target)
                targets_floor.append((tx, ty))
                colour = "target_reached" if i < reached else "target"
                scene.paths.append((self._project(_circle((tx, ty), 0.1, h)), colour, True, 1 if provisional else 2))
                scene.marks.append((self._project([(tx, ty, h)])[0], colour, f"P{i + 1}"))
            if not provisional:
                scene.marks.append((self._project([(start[0], start[1], h)])[0], "start", "start"))
        into = None if moment.t0_s is None else max(0.0, moment.t_s - moment.t0_s)
        scene.status = {
            "phase": moment.phase,
            "tag_found": moment.corners_px is not None,
            "frames_per_second": finite(self._fps(moment), 1),
            "time_into_run_s": finite(into, 1),
            "run_length_s": settings.duration_s,
            "targets_reached": f"{reached} of {len(settings.targets)}" if not provisional else None,
            "frames": moment.count,
            "frames_with_tag": len(observations),
            "source_time_s": finite(moment.t_s, 2),
        }
        if self.warnings:
            scene.status["warnings"] = " | ".join(self.warnings)
        step = max(1, len(observations) // 600)
        scene.plan = {
            "trajectory": [[round(o.x_m, 4), round(o.y_m, 4)] for o in observations[::step]],
            "targets": [[round(x, 4), round(y, 4)] for x, y in targets_floor],
            "targets_reached": reached,
            "radius_m": 0.1,
            "provisional": provisional,
            "start": None if provisional or start is None else [round(v, 4) for v in start],
        }
        return scene


class FloorScenes:
    """Builds the floor calibration's scenes: the floor tags found, then the fitted floor."""

    def __init__(self, camera: Any, layout: Any):
        self.camera = camera
        self.layout = layout

    def scene(self, frame: np.ndarray, detections: list, *, phase: str, floor: Any = None) -> Scene:
        wanted = {t.id: t for t in self.layout.tags}
        scene = Scene(frame)
        for d in detections:
            kind = "floor_tag" if d.tag_id in wanted else "tag"
            scene.outlines.append(
                (d.corners_px, kind, f"{d.tag_id}" if kind == "floor_tag" else f"{d.tag_id} (not in layout)")
            )
        status: dict[str, Any] = {
            "phase": phase,
            "floor_tags_found": sorted(d.tag_id for d in detections if d.tag_id in wanted),
            "floor_tags_in_layout": sorted(wanted),
        }
        scene.plan = {"tags": [[t.x_m, t.y_m] for t in self.layout.tags], "trajectory": [], "targets": []}
        if floor is not None:
            from .geometry import floor_to_pixels

            for tag in self.layout.tags:
                corners = floor_to_pixels(self.camera, floor, self.layout.corners_m(tag))
                scene.paths.append((corners, "target_reached", True, 1))
            axes = floor_to_pixels(self.camera, floor, np.array([(0, 0, 0), (0.3, 0, 0), (0, 0.3, 0)], dtype=float))
            scene.paths.append((axes[[0, 1]], "axis_x", False, 2))
            scene.paths.append((axes[[0, 2]], "axis_y", False, 2))
            scene.marks.append((axes[0], "text", "floor (0, 0)"))
            status["residual_mm_median"] = finite(floor.residual_mm_median, 2)
            status["residual_mm_max"] = finite(floor.residual_mm_max, 2)
            status["camera_height_m"] = finite(float(floor.camera_position_m[2]), 3)
        scene.status = status
        return scene

"""The files of a tracked run: ``frames.csv``, ``fitness.json``, ``path.png`` and ``track.mcap``.

:func:`write_outputs` writes them into the run's folder, each atomically and ``fitness.json``
last (its presence marks a finished run); the folder's format, and the ``trajectory.csv`` shared
with ``sim.gap``, is :mod:`shared_cpg.tracked_run`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from shared_cpg import tracked_run
from shared_cpg.tracked_run import SAMPLE_HZ, trajectory_csv, write_tracked_run

if TYPE_CHECKING:
    from .track import TrackedRun


def frames_csv(run: TrackedRun) -> str:
    """Every frame: ``t_s`` from the run's start (the clock of the run's other files), ``source_t_s``
    on the source's own clock, detection, outlier flag, raw and smoothed floor pose."""
    smoothed = {o.frame: o for o in run.smoothed}
    rejected = {o.frame for o in run.rejected}
    lines = ["frame,t_s,source_t_s,detected,outlier,raw_x_m,raw_y_m,raw_heading_rad,x_m,y_m,heading_rad,detect_ms"]
    for r in run.frames:
        o, s = r.observation, smoothed.get(r.frame)
        raw = f"{o.x_m:.5f},{o.y_m:.5f},{o.heading_rad:.5f}" if o else ",,"
        smooth_txt = f"{s.x_m:.5f},{s.y_m:.5f},{s.heading_rad:.5f}" if s else ",,"
        lines.append(
            f"{r.frame},{r.t_s - run.t0_s:.4f},{r.t_s:.4f},{int(o is not None)},{int(r.frame in rejected)},"
            f"{raw},{smooth_txt},{r.detect_ms:.2f}"
        )
    return "\n".join(lines) + "\n"


def fitness_document(run: TrackedRun, *, provenance: dict) -> dict:
    s = run.settings
    return {
        "format": tracked_run.FORMAT,
        "version": tracked_run.VERSION,
        "fitness": run.fitness,
        "targets_reached": run.targets_reached,
        "path_length_m": run.path_length_m,
        "targets": [list(t) for t in s.targets],
        "duration_s": s.duration_s,
        "sample_hz": SAMPLE_HZ,
        "complete": run.complete,
        "clock": tracked_run.CLOCK,
        "start": {
            "mode": s.start,
            "source_t_s": run.t0_s,
            "floor_x_m": run.start[0],
            "floor_y_m": run.start[1],
            "floor_heading_rad": run.start[2],
        },
        "frames": len(run.frames),
        "frames_detected": sum(r.observation is not None for r in run.frames),
        "outliers": len(run.rejected),
        "gaps": [{"after_s": g.after_s - run.t0_s, "before_s": g.before_s - run.t0_s} for g in run.gaps],
        "gap_samples": sum(smp.gap for smp in run.samples),
        "tag_id": s.tag_id,
        "tag_height_m": s.tag_height_m,
        "tracker_fps": run.tracker_fps,
        "heading_travel": {  # a wrong mounting yaw: a large offset with a consistency near 1
            "offset_deg": round(math.degrees(run.heading_travel.offset_rad), 3),
            "consistency": round(run.heading_travel.consistency, 4),
            "steps": run.heading_travel.steps,
            "warned": run.heading_travel.warned,
        },
        **provenance,
    }


def path_png(run: TrackedRun) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 6), dpi=100)
    xs = np.array([s.x_m for s in run.samples])
    ys = np.array([s.y_m for s in run.samples])
    ax.plot(xs, ys, "-", color="tab:blue", lw=1.5, label="tracked path (5 Hz)")
    gap = np.array([s.gap for s in run.samples])
    if gap.any():
        ax.plot(xs[gap], ys[gap], "x", color="tab:red", ms=5, label="in a gap (interpolated)")
    ax.plot(0, 0, "o", color="tab:green", ms=9, label="start")
    ax.annotate("", xy=(0.08, 0), xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": "tab:green"})
    for i, (tx, ty) in enumerate(run.settings.targets):
        ax.add_patch(plt.Circle((tx, ty), 0.1, color="tab:red", alpha=0.15))
        ax.plot(tx, ty, "s", color="tab:red", ms=8)
        ax.annotate(f"P{i + 1}", (tx, ty), textcoords="offset points", xytext=(6, 6))
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, start heading)")
    ax.set_ylabel("y (m, to the robot's left)")
    ax.grid(alpha=0.3)
    ax.set_title(f"fitness {run.fitness:.3f}, {run.targets_reached} targets, path {run.path_length_m:.2f} m")
    ax.legend(loc="best", fontsize=8)
    import io

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", bbox_inches="tight")
    plt.close(fig)
    return buffer.getvalue()


def write_mcap(run: TrackedRun, path: Path, *, metadata: dict) -> None:
    from mcap_log import McapLog

    with McapLog(path) as log:
        log.metadata("tracking", {k: v for k, v in metadata.items() if v is not None})
        for r in run.frames:
            ns = int(round(r.t_s * 1e9))
            if r.observation is not None:
                o = r.observation
                log.pose(
                    "/tracking/floor_pose",
                    time_ns=ns,
                    x=o.x_m,
                    y=o.y_m,
                    z=run.settings.tag_height_m,
                    yaw_rad=o.heading_rad,
                    frame_id="floor",
                )
            log.log(
                "/tracking/detection",
                {"frame": r.frame, "detected": r.observation is not None, "detect_ms": r.detect_ms},
                time_ns=ns,
            )
        for s in run.samples:
            ns = int(round((s.t_s + run.t0_s) * 1e9))
            log.pose(
                "/tracking/start_frame_pose", time_ns=ns, x=s.x_m, y=s.y_m, yaw_rad=s.heading_rad, frame_id="start"
            )
            log.log("/tracking/sample", {"t_s": s.t_s, "x_m": s.x_m, "y_m": s.y_m, "gap": s.gap}, time_ns=ns)
        for t, data in run.images:
            if data:
                log.image(
                    "/camera/overhead",
                    time_ns=int(round(t * 1e9)),
                    data=data,
                    format="jpeg",
                    frame_id="overhead_camera",
                )
        log.text(
            f"fitness {run.fitness:.4f}, {run.targets_reached} targets reached",
            time_ns=int(round(run.frames[-1].t_s * 1e9)),
            name="tracking",
        )


def write_outputs(run: TrackedRun, out_dir: str | Path, *, provenance: dict, media: bool = True) -> list[Path]:
    """Write the run's files into ``out_dir``; each file appears whole or not at all.
    ``media=False`` leaves out ``track.mcap`` (its JPEG frames) and ``path.png``: what a fit
    reads (``trajectory.csv``, ``fitness.json``) and the tracker's per-frame record stay, small
    enough to commit."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    png = path_png(run) if media else None
    doc = fitness_document(run, provenance=provenance)
    if media:
        write_mcap(run, out / "track.mcap", metadata={**provenance, "fitness": run.fitness})
    write_tracked_run(out, trajectory=trajectory_csv(run.samples), frames=frames_csv(run), path_png=png, fitness=doc)
    names = ("trajectory.csv", "frames.csv", "track.mcap", "path.png", "fitness.json")
    return [out / n for n in names if media or n not in ("track.mcap", "path.png")]


def frame_jpeg(frame: np.ndarray, detection) -> bytes:
    """A camera frame as the run's log keeps it: half size, the tag outlined, JPEG quality 70
    (``detection``: a :class:`tracking.detect.TagDetection` or None)."""
    small = cv2.resize(frame, (frame.shape[1] // 2, frame.shape[0] // 2), interpolation=cv2.INTER_AREA)
    small = cv2.cvtColor(small, cv2.COLOR_GRAY2BGR)
    if detection is not None:
        cv2.polylines(small, [np.round(detection.corners_px / 2).astype(np.int32)], True, (0, 200, 255), 1)
    ok, data = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 70])
    return data.tobytes() if ok else b""

"""What each tool's live view shows: the scenes drawn by :mod:`tracking.live`.

:class:`TrackingScenes` (``tracking.track --view``): the robot's tag, the floor tags where the
floor calibration put them (a camera that moved shows them off their tags), the floor axes,
the targets with their reach radius, the trajectory, the status and a plan view.
:class:`FloorScenes` (``calibration.floor --view``): the floor tags found, then the fitted floor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .live import Scene, finite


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
        for _, corners in self.floor.tag_corners_m:
            scene.outlines.append((self._project([(x, y, 0.0) for x, y in corners]), "floor_tag", ""))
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
            "tags": [np.round(np.mean(corners, axis=0), 4).tolist() for _, corners in self.floor.tag_corners_m],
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
        scene.plan = {
            "tags": [[t.x_m, t.y_m] for t in self.layout.tags],
            "fit_tags": True,
            "trajectory": [],
            "targets": [],
        }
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

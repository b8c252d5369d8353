"""The tracked-run folder: what ``python -m tracking.track`` writes and ``python -m sim.gap`` reads.

One folder per run on the real floor (SPEC 9)::

    trajectory.csv   the scored 5 Hz path in the robot's start frame (columns: TRAJECTORY_COLUMNS)
    frames.csv       every camera frame: raw and smoothed tag pose, outlier flag, detection time
    path.png         a plot of the path and the targets
    track.mcap       the same for Foxglove (written by the tracker through :mod:`mcap_log`)
    fitness.json     ``{"format": "tracked-run", "version": 1, "fitness": ..., "duration_s": ...,
                     "targets": [[x, y], ...], "targets_reached": ..., ...}``, written last: its
                     presence marks a finished run

The writer and the reader live here, below both the tracker and the simulator, so that neither
imports the other and the format has one definition. Standard library only.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .files import write_bytes_atomic, write_json_atomic
from .protocol import SAMPLE_HZ  # the scored trajectory's rate: the robot's contract defines it

__all__ = [
    "CLOCK",
    "FORMAT",
    "SAMPLE_HZ",
    "TRAJECTORY_COLUMNS",
    "VERSION",
    "RealRun",
    "TrackedRunError",
    "load_tracked_run",
    "trajectory_csv",
    "write_tracked_run",
]

FORMAT = "tracked-run"
VERSION = 1

#: The one time base of a tracked run's files (``fitness.json`` carries it as ``clock``).
CLOCK = (
    "t_s, after_s and before_s in trajectory.csv, frames.csv and fitness.json are seconds from the run's start; "
    "source_t_s is the source's own clock (a video's frame / fps, a camera's seconds since it was opened)"
)
TRAJECTORY_COLUMNS = ("t_s", "x_m", "y_m", "heading_rad", "floor_x_m", "floor_y_m", "floor_heading_rad", "gap")


class TrackedRunError(ValueError):
    """A tracked-run folder that cannot be read; the message is one line naming the file and field."""


@dataclass(frozen=True)
class TrajectorySample:
    """One sample of the scored trajectory: start-frame pose, floor pose, and whether it is in a gap."""

    t_s: float
    x_m: float
    y_m: float
    heading_rad: float
    floor_x_m: float
    floor_y_m: float
    floor_heading_rad: float
    gap: bool


@dataclass(frozen=True)
class RealRun:
    """One tracked run as read back: its fitness and 5 Hz path (t_s, x_m, y_m) in the start frame,
    and what ties it to a robot: the robot's id and the hash of its robot file
    (``shared_cpg.robot_sha256``), and the terrain (None in runs tracked without them)."""

    path: Path
    fitness: float
    targets_reached: int
    duration_s: float
    targets: tuple[tuple[float, float], ...]
    trajectory: tuple[tuple[float, float, float], ...]
    robot_id: str | None = None
    robot_sha256: str | None = None
    terrain: str | None = None


# ---------------------------------------------------------------------------------------- writing


def trajectory_csv(samples: Iterable[TrajectorySample]) -> str:
    """The text of ``trajectory.csv`` (start-frame pose, floor pose, 1 where the sample is in a gap)."""
    lines = [",".join(TRAJECTORY_COLUMNS)]
    lines += [
        f"{s.t_s:.3f},{s.x_m:.5f},{s.y_m:.5f},{s.heading_rad:.5f},{s.floor_x_m:.5f},{s.floor_y_m:.5f},{s.floor_heading_rad:.5f},{int(s.gap)}"
        for s in samples
    ]
    return "\n".join(lines) + "\n"


def write_tracked_run(
    out_dir: str | Path, *, trajectory: str, frames: str, path_png: bytes | None, fitness: dict[str, Any]
) -> None:
    """Write a run's files into ``out_dir``, each whole or not at all, ``fitness.json`` last
    (``path_png`` None: no picture).

    ``fitness`` must carry ``format`` and ``version`` (:data:`FORMAT`, :data:`VERSION`).
    """
    if fitness.get("format") != FORMAT or fitness.get("version") != VERSION:
        raise ValueError(f"fitness.json: expected format {FORMAT!r} version {VERSION}")
    out = Path(out_dir)
    write_bytes_atomic(out / "trajectory.csv", trajectory.encode("utf-8"))
    write_bytes_atomic(out / "frames.csv", frames.encode("utf-8"))
    if path_png is not None:
        write_bytes_atomic(out / "path.png", path_png)
    write_json_atomic(out / "fitness.json", fitness)


# ---------------------------------------------------------------------------------------- reading


def _fail(path: Path, field: str, message: str) -> TrackedRunError:
    return TrackedRunError(f"{path}: {field}: {message}")


def load_tracked_run(folder: str | Path) -> RealRun:
    """Read one tracked-run folder; a malformed one raises :class:`TrackedRunError`."""
    folder = Path(folder)
    doc_path = folder / "fitness.json"
    try:
        doc = json.loads(doc_path.read_text(encoding="utf-8"))
    except OSError as error:
        raise _fail(doc_path, "file", f"expected a readable fitness.json ({error.strerror})") from None
    except json.JSONDecodeError as error:
        raise _fail(
            doc_path, f"line {error.lineno} column {error.colno}", f"expected valid JSON ({error.msg})"
        ) from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else None
        raise _fail(doc_path, "format", f"expected {FORMAT!r} (written by python -m tracking.track), got {got!r}")
    for key in ("fitness", "duration_s"):
        if isinstance(doc.get(key), bool) or not isinstance(doc.get(key), (int, float)) or not math.isfinite(doc[key]):
            raise _fail(doc_path, key, f"expected a finite number, got {doc.get(key)!r}")
    targets = doc.get("targets")
    if not isinstance(targets, list) or not all(isinstance(t, list) and len(t) == 2 for t in targets):
        raise _fail(doc_path, "targets", "expected a list of [x, y] targets")
    traj_path = folder / "trajectory.csv"
    try:
        with open(traj_path, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
        trajectory = tuple((float(r["t_s"]), float(r["x_m"]), float(r["y_m"])) for r in rows)
    except OSError as error:
        raise _fail(traj_path, "file", f"expected a readable trajectory.csv ({error.strerror})") from None
    except (KeyError, TypeError, ValueError):
        raise _fail(
            traj_path, "columns", "expected numeric t_s, x_m and y_m columns (written by python -m tracking.track)"
        ) from None
    if not trajectory:
        raise _fail(traj_path, "rows", "expected at least one sample")
    for key in ("robot_id", "robot_sha256", "terrain"):
        if doc.get(key) is not None and not (isinstance(doc[key], str) and doc[key]):
            raise _fail(doc_path, key, f"expected a non-empty string, got {doc[key]!r}")
    return RealRun(
        folder,
        float(doc["fitness"]),
        int(doc.get("targets_reached", 0)),
        float(doc["duration_s"]),
        tuple((float(t[0]), float(t[1])) for t in targets),
        trajectory,
        robot_id=doc.get("robot_id"),
        robot_sha256=doc.get("robot_sha256"),
        terrain=doc.get("terrain"),
    )

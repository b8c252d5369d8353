"""Twin videos and their ground truth files."""

from __future__ import annotations

import csv
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import cv2

if TYPE_CHECKING:
    pass

from shared_cpg.files import atomic_path, write_bytes_atomic

from .render import TwinRenderer
from .scene import Arena, Pose


@dataclass(frozen=True)
class TwinVideo:
    """A rendered video and the truth behind it."""

    path: Path
    poses: tuple[Pose, ...]
    visible: tuple[bool, ...]
    fps: float
    arena: Arena = field(repr=False)


def video_writer(path: Path, fps: float, size: tuple[int, int]) -> cv2.VideoWriter:
    fourcc = "MJPG" if path.suffix.lower() == ".avi" else "mp4v"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, size, isColor=False)
    if not writer.isOpened():
        raise OSError(f"{path}: cannot open a video writer ({fourcc})")
    if fourcc == "MJPG":
        writer.set(cv2.VIDEOWRITER_PROP_QUALITY, 95)
    return writer


def render_video(
    path: str | Path,
    renderer: TwinRenderer,
    poses: Sequence[Pose],
    *,
    fps: float,
    hidden_frames: Iterable[int] = (),
    lead_in_frames: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> TwinVideo:
    """Render ``poses`` (floor frame, one per frame) to a video file, with ``lead_in_frames`` of the
    robot standing at its first pose before it starts (for ``--start motion``). ``progress(k, n)``
    is called after each frame."""
    path = Path(path)
    hidden = set(hidden_frames)
    all_poses = [poses[0].at(k / fps) for k in range(lead_in_frames)]
    all_poses += [p.at(p.t_s + lead_in_frames / fps) for p in poses]
    with atomic_path(path) as tmp:
        writer = video_writer(tmp, fps, renderer.arena.camera.image_size)
        try:
            for k, pose in enumerate(all_poses):
                writer.write(renderer.render(pose, occluded=k in hidden))
                if progress is not None:
                    progress(k + 1, len(all_poses))
        finally:
            writer.release()
    visible = tuple(k not in hidden for k in range(len(all_poses)))
    return TwinVideo(path, tuple(all_poses), visible, fps, renderer.arena)


def write_ground_truth(video: TwinVideo, path: str | Path) -> None:
    """``frame, t_s, x_m, y_m, heading_rad, visible`` per frame, floor frame."""
    lines = ["frame,t_s,x_m,y_m,heading_rad,visible"]
    lines += [
        f"{k},{p.t_s:.6f},{p.x_m:.6f},{p.y_m:.6f},{p.heading_rad:.6f},{int(v)}"
        for k, (p, v) in enumerate(zip(video.poses, video.visible, strict=True))
    ]
    write_bytes_atomic(path, ("\n".join(lines) + "\n").encode())


def read_ground_truth(path: str | Path) -> list[tuple[Pose, bool]]:
    with open(path, newline="") as f:
        return [
            (Pose(float(r["t_s"]), float(r["x_m"]), float(r["y_m"]), float(r["heading_rad"])), r["visible"] == "1")
            for r in csv.DictReader(f)
        ]

"""``python -m tracking.twin``: write a twin video, its ground truth and the calibration files that go with it."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from shared_cpg import Robot

from shared_cpg.cli import OneLineParser, number, output_folder, seed
from shared_cpg.outputs import OutputError, OutputFolder
from shared_cpg.terrains import TERRAIN_KINDS
from tracking.calibration_files import (
    save_camera,
    save_layout,
)

from .motion import place_on_floor, scripted_poses, simulated_poses
from .render import TwinRenderer
from .scene import Arena, Imaging, Pose, default_arena
from .video import render_video, write_ground_truth


def print_progress(k: int, n: int) -> None:
    """A one-line progress counter on stderr, every 30 frames and at the end."""
    if k % 30 == 0 or k == n:
        print(f"\rtracking.twin: frame {k}/{n}", end="\n" if k == n else "", file=sys.stderr, flush=True)


def _parser() -> OneLineParser:
    """The command line of ``python -m tracking.twin``."""
    parser = OneLineParser(
        prog="python -m tracking.twin",
        description="Render an overhead video of a simulated robot in the tracking arena, with ground truth.",
    )
    parser.add_argument("--robot", help="robot.json to simulate (default: a scripted path, no physics)")
    parser.add_argument("--out", type=output_folder, required=True, help="output folder")
    parser.add_argument(
        "--duration", type=number(0.0, 600.0, low_open=True), default=8.0, help="seconds of motion (default 8)"
    )
    parser.add_argument("--fps", type=number(1.0, 240.0), default=30.0, help="frame rate (default 30)")
    parser.add_argument("--size", default="1280x720", help="image size WxH (default 1280x720)")
    parser.add_argument("--terrain", choices=TERRAIN_KINDS, default="flat", help="simulated terrain (default flat)")
    parser.add_argument(
        "--start", default="-0.3,0.2,0.4", help="start pose x,y,heading_rad on the floor (default -0.3,0.2,0.4)"
    )
    parser.add_argument(
        "--lead-in", type=number(0.0, 60.0), default=1.0, help="seconds standing still before moving (default 1)"
    )
    parser.add_argument(
        "--hide", default="", help="frames during which the robot is hidden, first-last inclusive, e.g. 60-69"
    )
    parser.add_argument("--seed", type=seed(), default=0, help="seed of the noise and floor texture (default 0)")
    parser.add_argument("--format", choices=("mp4", "avi"), default="mp4", help="video container (default mp4)")
    return parser


def _write_mounting(robot: Robot, arena: Arena, out: Path) -> None:
    """Write the twin's robot-tag file: its mounting is known exactly (on the floor it is measured:
    calibration.robot_tag)."""
    from tracking.robot_tag import RobotTag, save_robot_tag

    mounting = RobotTag(
        robot.id,
        arena.robot_tag_id,
        arena.robot_tag_yaw_rad,
        arena.robot_tag_height_m,
        measured={"height_from": "the twin's true mounting"},
    )
    save_robot_tag(mounting, out / "robot.tag.json")


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
        sx, sy, sh = (float(v) for v in args.start.split(","))
        hidden = range(*(int(v) + i for i, v in enumerate(args.hide.split("-")))) if args.hide else range(0)
    except ValueError:
        print("tracking.twin: --size/--start/--hide: expected WxH, x,y,heading and A-B", file=sys.stderr)
        return 2
    arena = default_arena(image_size=(w, h))
    if args.robot:
        from shared_cpg import RobotFileError, load_robot
        from sim.physics.terrain import Terrain

        try:
            robot = load_robot(args.robot)
        except RobotFileError as error:
            print(error, file=sys.stderr)
            return 2
        local = simulated_poses(robot, duration_s=args.duration, fps=args.fps, terrain=Terrain(args.terrain))
    else:
        local = scripted_poses(args.duration, args.fps)
    poses = place_on_floor(local, start=Pose(0.0, sx, sy, sh))
    out = Path(args.out)
    names = (f"video.{args.format}", "ground_truth.csv", "camera.json", "floor_layout.json") + (
        ("robot.tag.json",) if args.robot else ()
    )
    folder = OutputFolder(out, tool="tracking.twin")
    try:
        folder.create()
        folder.check_writable(names)
    except OutputError as error:
        print(error, file=sys.stderr)
        return 2
    renderer = TwinRenderer(arena, Imaging(seed=args.seed))
    video = render_video(
        out / f"video.{args.format}",
        renderer,
        poses,
        fps=args.fps,
        hidden_frames=hidden,
        lead_in_frames=round(args.lead_in * args.fps),
        progress=print_progress,
    )
    write_ground_truth(video, out / "ground_truth.csv")
    save_camera(arena.camera, out / "camera.json")
    save_layout(arena.layout, out / "floor_layout.json")
    if args.robot:
        _write_mounting(robot, arena, out)
    folder.record(names)
    print(
        f"tracking.twin: wrote {video.path} ({len(video.poses)} frames), ground_truth.csv, camera.json, floor_layout.json"
        f"{', robot.tag.json' if args.robot else ''} in {out}"
    )
    return 0

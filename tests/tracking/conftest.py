"""Rendered twin videos shared by the tracking tests (made once per test session).

Under pytest-xdist every worker has its own session; the video is rendered by the first worker
that needs it, into the run's shared temporary folder, under a file lock, and reused by the
others.
"""

from __future__ import annotations

import fcntl
import json
from dataclasses import dataclass
from pathlib import Path

import pytest

from shared_cpg import load_robot
from tracking.calibration_files import CameraCalibration, FloorCalibration, load_camera, load_layout, save_floor
from tracking.floor_calibration import calibrate_floor_from_source
from tracking.robot_tag import RobotTag, save_robot_tag
from tracking.twin import Pose, TwinRenderer, default_arena, read_ground_truth, write_ground_truth

ROOT = Path(__file__).resolve().parents[2]
#: The simulated robot of the tracking videos: the example snake moves and sways the most.
ROBOT = ROOT / "examples" / "snake.robot.json"
FPS = 30.0
LEAD_IN_S = 1.0
MOTION_S = 5.0
HIDDEN = range(95, 105)  # 10 frames, during the motion
START = (-0.3, 0.2, 0.4)


@dataclass(frozen=True)
class TwinRun:
    folder: Path
    video: Path
    camera: CameraCalibration
    floor: FloorCalibration
    truth: list[tuple[Pose, bool]]

    @property
    def camera_path(self) -> Path:
        return self.folder / "camera.json"

    @property
    def floor_path(self) -> Path:
        return self.folder / "floor.json"

    @property
    def robot_tag_path(self) -> Path:
        return self.folder / "robot.tag.json"


def _shared_folder(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    base = tmp_path_factory.getbasetemp()
    under_xdist = hasattr(request.config, "workerinput")
    return (base.parent if under_xdist else base) / "twin-videos"


@pytest.fixture(scope="session")
def twin_run(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> TwinRun:
    """A 6 s, 1280x720, 30 fps overhead video of the MuJoCo-simulated snake, hidden for 10 frames."""
    from tracking.bench import make_twin_run

    folder = _shared_folder(request, tmp_path_factory) / "snake"
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder.parent / "snake.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        done = folder / "done.json"
        if not done.exists():
            video = make_twin_run(
                folder,
                robot_path=str(ROBOT),
                duration_s=MOTION_S,
                fps=FPS,
                hidden=HIDDEN,
                start=START,
                lead_in_s=LEAD_IN_S,
            )
            write_ground_truth(video, folder / "ground_truth.csv")
            camera = load_camera(folder / "camera.json")
            floor = calibrate_floor_from_source(str(video.path), camera, load_layout(folder / "floor_layout.json"))
            save_floor(floor, folder / "floor.json")
            # the twin's mounting is known exactly: its tag is drawn along the core's x, 0.0603 m up
            tag = RobotTag(load_robot(ROBOT).id, 0, 0.0, 0.0603, measured={"height_from": "the twin's true mounting"})
            save_robot_tag(tag, folder / "robot.tag.json")
            done.write_text(json.dumps({"video": video.path.name}))
    from tracking.calibration_files import load_floor

    return TwinRun(
        folder,
        folder / json.loads((folder / "done.json").read_text())["video"],
        load_camera(folder / "camera.json"),
        load_floor(folder / "floor.json"),
        read_ground_truth(folder / "ground_truth.csv"),
    )


@pytest.fixture(scope="session")
def renderer() -> TwinRenderer:
    """The default arena's renderer at 1280x720 (the floor is rendered once, about 2 s)."""
    return TwinRenderer(default_arena())

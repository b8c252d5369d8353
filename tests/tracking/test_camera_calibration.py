"""Camera calibration recovers known intrinsics from rendered boards, and refuses bad fits."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from tracking import camera_calibration as camera_cli
from tracking.calibration_files import CameraCalibration, load_camera
from tracking.camera_calibration import BoardSpec
from tracking.twin import default_arena, render_board_views

SIZE = (640, 360)


def _write_views(folder: Path, cam: CameraCalibration, spec: BoardSpec, *, views: int, seed: int) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    board = spec.squares if spec.kind == "chessboard" else spec.charuco()
    for k, image in enumerate(
        render_board_views(cam, board, square_m=spec.square_m, views=views, rng=np.random.default_rng(seed))
    ):
        cv2.imwrite(str(folder / f"{seed:02d}_{k:02d}.png"), image)
    return folder


@pytest.fixture(scope="module")
def true_camera() -> CameraCalibration:
    return default_arena(image_size=SIZE).camera


@pytest.mark.parametrize(
    ("spec", "args"),
    [
        (BoardSpec("chessboard", (10, 7), 0.025), ["--board", "chessboard", "--squares", "10x7", "--square", "0.025"]),
        (
            BoardSpec("charuco", (7, 5), 0.04, 0.03),
            ["--board", "charuco", "--squares", "7x5", "--square", "0.04", "--marker", "0.03"],
        ),
    ],
    ids=["chessboard", "charuco"],
)
def test_recovers_known_intrinsics_from_rendered_boards(tmp_path, true_camera, spec, args, capsys):
    images = _write_views(tmp_path / "views", true_camera, spec, views=8, seed=3)
    out = tmp_path / "camera.json"
    assert camera_cli.main(["--source", str(images), *args, "--out", str(out)]) == 0
    assert "RMS" in capsys.readouterr().out
    found = load_camera(out)
    assert found.rms_px < 0.5
    assert found.views == 8
    assert found.image_size == SIZE
    K, K_true = found.K, true_camera.K
    assert K[0, 0] == pytest.approx(K_true[0, 0], rel=0.01)
    assert K[1, 1] == pytest.approx(K_true[1, 1], rel=0.01)
    assert K[0, 2] == pytest.approx(K_true[0, 2], abs=3.0)
    assert K[1, 2] == pytest.approx(K_true[1, 2], abs=3.0)
    # the lens model undistorts like the true one where the boards were seen (the central 70 %)
    w, h = SIZE
    grid = np.stack(np.meshgrid(np.linspace(0.15 * w, 0.85 * w, 9), np.linspace(0.15 * h, 0.85 * h, 5)), -1).reshape(
        -1, 1, 2
    )
    a = cv2.undistortPoints(grid, K, found.dist, P=K_true)
    b = cv2.undistortPoints(grid, K_true, true_camera.dist, P=K_true)
    assert np.abs(a - b).max() < 2.0  # rays within 2 px (k1 off by 0.1 would be about 15 px out)
    assert json.loads(out.read_text())["format"] == "camera-calibration"


def test_refuses_a_calibration_worse_than_one_pixel(tmp_path, true_camera, capsys):
    # views from two different cameras in one folder: no single camera explains them
    spec = BoardSpec("chessboard", (10, 7), 0.025)
    other = CameraCalibration(
        SIZE, ((480.0, 0.0, 290.0), (0.0, 470.0, 200.0), (0.0, 0.0, 1.0)), (0.35, 0.1, 0.0, 0.0, 0.0)
    )
    images = _write_views(tmp_path / "views", true_camera, spec, views=5, seed=4)
    _write_views(images, other, spec, views=5, seed=5)
    out = tmp_path / "camera.json"
    assert (
        camera_cli.main(["--source", str(images), "--board", "chessboard", "--squares", "10x7", "--out", str(out)]) == 2
    )
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "RMS" in err and "exceeds --max-rms 1" in err
    assert "worst views: " in err and ".png" in err.split("worst views: ")[1]
    assert not out.exists()


def test_names_each_image_it_could_not_use_and_why(tmp_path, true_camera, capsys):
    spec = BoardSpec("chessboard", (10, 7), 0.025)
    images = _write_views(tmp_path / "views", true_camera, spec, views=6, seed=3)
    blank = np.full((SIZE[1], SIZE[0]), 200, np.uint8)
    cv2.imwrite(str(images / "50_no_board.png"), blank)
    cv2.imwrite(str(images / "51_small.png"), cv2.resize(blank, (320, 180)))
    (images / "52_broken.jpg").write_bytes(b"not an image at all")
    out = tmp_path / "camera.json"
    assert camera_cli.main(["--source", str(images), "--squares", "10x7", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 3
    assert lines[0].startswith(f"calibration.camera: not used: {images / '50_no_board.png'}: ")
    assert "no 10x7-square chessboard found (9x6 inner corners" in lines[0]
    assert f"{images / '51_small.png'}: 320x180 pixels, expected 640x360 like the first image" in lines[1]
    assert f"{images / '52_broken.jpg'}: not a readable image" in lines[2]
    assert "6 of 9 images" in captured.out
    assert load_camera(out).views == 6


def test_too_few_views_and_bad_sources_are_one_line_exit_2(tmp_path, true_camera, capsys):
    spec = BoardSpec("chessboard", (10, 7), 0.025)
    images = _write_views(tmp_path / "views", true_camera, spec, views=2, seed=6)
    out = tmp_path / "camera.json"
    assert camera_cli.main(["--source", str(images), "--out", str(out)]) == 2
    assert "at least 5 views" in capsys.readouterr().err
    assert camera_cli.main(["--source", str(tmp_path / "missing.mp4"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "missing.mp4" in err
    assert camera_cli.main(["--source", str(images), "--squares", "ten", "--out", str(out)]) == 2
    assert "--squares" in capsys.readouterr().err
    assert not out.exists()


def test_calibrates_from_a_video_taking_one_view_per_interval(tmp_path, true_camera, capsys):
    from tracking.twin import video_writer

    spec = BoardSpec("charuco", (7, 5), 0.04, 0.03)
    views = render_board_views(
        true_camera, spec.charuco(), square_m=spec.square_m, views=6, rng=np.random.default_rng(8)
    )
    path = tmp_path / "board.avi"
    writer = video_writer(path, 10.0, SIZE)
    for image in views:
        for _ in range(5):  # each pose held for half a second
            writer.write(image)
    writer.release()
    out = tmp_path / "camera.json"
    args = [
        "--source",
        str(path),
        "--board",
        "charuco",
        "--squares",
        "7x5",
        "--square",
        "0.04",
        "--marker",
        "0.03",
        "--every",
        "0.5",
    ]
    assert camera_cli.main([*args, "--out", str(out)]) == 0
    found = load_camera(out)
    assert found.views == 6
    assert found.K[0, 0] == pytest.approx(true_camera.K[0, 0], rel=0.01)

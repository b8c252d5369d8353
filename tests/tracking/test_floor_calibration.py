"""Floor calibration from rendered floor tags: the camera pose, the height correction, errors."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from tracking import floor_calibration as floor_cli
from tracking.calibration_files import (
    CalibrationFileError,
    load_camera,
    load_floor,
    load_layout,
    save_camera,
    save_layout,
)
from tracking.floor_calibration import fit_floor, observe_floor_tags
from tracking.geometry import floor_to_pixels, pixels_to_floor
from tracking.twin import Imaging, TwinRenderer, default_arena

SIZE = (1280, 720)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    arena = default_arena(image_size=SIZE)
    renderer = TwinRenderer(arena, Imaging(seed=2))
    folder = tmp_path_factory.mktemp("floor")
    frame = renderer.render(None)
    cv2.imwrite(str(folder / "floor.png"), frame)
    save_camera(arena.camera, folder / "camera.json")
    save_layout(arena.layout, folder / "floor_layout.json")
    return arena, frame, folder


def test_recovers_the_camera_pose_from_floor_tags(scene):
    arena, frame, _ = scene
    floor = fit_floor(arena.camera, arena.layout, observe_floor_tags([frame], arena.layout), image_size=SIZE)
    assert floor.tags_used == tuple(t.id for t in arena.layout.tags)
    assert floor.residual_mm_median < 1.0 and floor.residual_mm_max < 2.0
    R_true = cv2.Rodrigues(np.array(arena.rvec))[0]
    true_centre = -R_true.T @ np.array(arena.tvec)
    assert np.linalg.norm(floor.camera_position_m - true_centre) < 0.005
    angle = np.linalg.norm(cv2.Rodrigues(floor.rotation @ R_true.T)[0])
    assert angle < math.radians(0.1)
    # the fitted floor homography maps undistorted pixels to floor metres like the pose does
    pts = np.array([[0.3, -0.2, 0.0], [-1.2, 0.7, 0.0], [1.1, -0.8, 0.0]])
    px = floor_to_pixels(arena.camera, floor, pts)
    from tracking.geometry import undistort_pixels

    h = np.column_stack([undistort_pixels(arena.camera, px), np.ones(3)]) @ np.array(floor.homography).T
    assert np.abs(h[:, :2] / h[:, 2:] - pts[:, :2]).max() < 0.002


def test_tag_above_the_floor_is_placed_by_its_ray_not_the_floor_homography(scene):
    arena, frame, _ = scene
    floor = fit_floor(arena.camera, arena.layout, observe_floor_tags([frame], arena.layout), image_size=SIZE)
    height = 0.08
    centres = [(x, y) for x in (-1.2, 0.0, 1.2) for y in (-0.8, 0.0, 0.8)]
    errors_floor, errors_ray = [], []
    for c in centres:
        px = floor_to_pixels(arena.camera, floor, np.array([[c[0], c[1], height]]))  # a point 8 cm up
        errors_floor.append(np.linalg.norm(pixels_to_floor(arena.camera, floor, px, height_m=0.0)[0] - c))
        errors_ray.append(np.linalg.norm(pixels_to_floor(arena.camera, floor, px, height_m=height)[0] - c))
    assert max(errors_ray) < 1e-6
    assert np.median(errors_floor) > 0.02  # centimetres off, as docs/field-notes.md records
    assert min(errors_floor) < 0.01  # under the camera the parallax is small


def test_cli_writes_floor_json(scene, tmp_path, capsys):
    _, _, folder = scene
    out = tmp_path / "floor.json"
    args = [
        "--source",
        str(folder / "floor.png"),
        "--camera",
        str(folder / "camera.json"),
        "--layout",
        str(folder / "floor_layout.json"),
    ]
    assert floor_cli.main([*args, "--out", str(out)]) == 0
    assert "8 tags" in capsys.readouterr().out
    assert load_floor(out).residual_mm_max < 2.0


def test_too_few_tags_wrong_files_and_sizes_are_one_line_exit_2(scene, tmp_path, capsys):
    arena, frame, folder = scene
    covered = frame.copy()
    covered[:, 200:] = 90  # only the two left-hand tags remain in view
    cv2.imwrite(str(tmp_path / "covered.png"), covered)
    out = tmp_path / "floor.json"
    base = ["--camera", str(folder / "camera.json"), "--layout", str(folder / "floor_layout.json"), "--out", str(out)]
    assert floor_cli.main(["--source", str(tmp_path / "covered.png"), *base]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "at least 3 of the floor tags" in err
    wrong = [
        "--source",
        str(folder / "floor.png"),
        "--camera",
        str(folder / "floor_layout.json"),
        "--layout",
        str(folder / "floor_layout.json"),
        "--out",
        str(out),
    ]
    assert floor_cli.main(wrong) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "format" in err and "floor tag layout" in err
    cv2.imwrite(str(tmp_path / "small.png"), cv2.resize(frame, (640, 360)))
    assert floor_cli.main(["--source", str(tmp_path / "small.png"), *base]) == 2
    assert "640x360" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("{", "line 1"),
        ('{"format": "camera-calibration", "version": 2}', "version"),
        (
            '{"format": "camera-calibration", "version": 1, "image_size": [640, 360], "camera_matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "distortion": [0, 0, 0], "rms_px": 0, "views": 0, "board": {}}',
            "distortion",
        ),
        (
            '{"format": "camera-calibration", "version": 1, "image_size": [640, 360], "camera_matrix": [[-1, 0, 0], [0, 1, 0], [0, 0, 1]], "distortion": [0, 0, 0, 0, 0], "rms_px": 0, "views": 0, "board": {}}',
            "camera_matrix",
        ),
        ('{"format": "camera-calibration", "version": 1, "image_size": [640, 360]}', "board"),
        ('{"format": "camera-calibration", "version": 1, "extra": 1}', "extra"),
    ],
)
def test_malformed_camera_files_name_the_field(tmp_path, text, field):
    path = tmp_path / "camera.json"
    path.write_text(text)
    with pytest.raises(CalibrationFileError) as error:
        load_camera(path)
    message = str(error.value)
    assert message.startswith(f"{path}: {field}") and "\n" not in message


def test_layout_needs_four_unique_tags(tmp_path):
    path = tmp_path / "layout.json"
    tags = [
        {"id": 1, "x_m": 0, "y_m": 0},
        {"id": 1, "x_m": 1, "y_m": 0},
        {"id": 2, "x_m": 0, "y_m": 1},
        {"id": 3, "x_m": 1, "y_m": 1},
    ]
    path.write_text(
        json.dumps({"format": "floor-layout", "version": 1, "family": "tag36h11", "tag_size_m": 0.1, "tags": tags})
    )
    with pytest.raises(CalibrationFileError, match=r"tags\[1\]\.id: expected unique tag ids"):
        load_layout(path)
    path.write_text(
        json.dumps({"format": "floor-layout", "version": 1, "family": "tag36h11", "tag_size_m": 0.1, "tags": tags[:3]})
    )
    with pytest.raises(CalibrationFileError, match="at least 4 tags"):
        load_layout(path)


@pytest.mark.parametrize(
    ("change", "words"),
    [
        (  # the case: a tag laid turned, the layout saying 0
            lambda layout: layout["tags"][3].update(yaw_rad=0.0),
            "likely cause: tag 4's corners fit turned by +90 degrees: its yaw_rad is probably 1.571, not 0",
        ),
        (
            lambda layout: layout["tags"][0].update(yaw_rad=math.pi),
            "likely cause: tag 1's corners fit turned by +180 degrees: its yaw_rad is probably 0.000, not 3.14159",
        ),
        (
            lambda layout: layout["tags"][5].update(x_m=0.3),
            "likely cause: tag 6 lies 30 cm from its layout place (seen near x_m -0.00, y_m -0.85; layout 0.3, -0.85)",
        ),
        (
            lambda layout: layout.update(tag_size_m=0.15),
            "likely cause: the tags' black squares measure about 0.120 m, not tag_size_m 0.15",
        ),
    ],
    ids=["yaw-90", "yaw-180", "place", "size"],
)
def test_a_refused_fit_names_the_likely_cause(scene, tmp_path, capsys, change, words):
    arena, _, folder = scene
    layout = json.loads((folder / "floor_layout.json").read_text())
    change(layout)
    (tmp_path / "layout.json").write_text(json.dumps(layout))
    out = tmp_path / "floor.json"
    args = ["--source", str(folder / "floor.png"), "--camera", str(folder / "camera.json")]
    assert floor_cli.main([*args, "--layout", str(tmp_path / "layout.json"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "exceeds --max-residual-mm" in err
    assert words in err, err
    assert not out.exists()

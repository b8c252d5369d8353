"""The digital twin renders what its camera model predicts, and its CLI writes a usable set."""

from __future__ import annotations

import csv
import math

import numpy as np

from tracking import twin
from tracking.calibration_files import load_camera, load_layout
from tracking.detect import detect_tags, make_detector
from tracking.twin import Pose


def test_rendered_tags_sit_where_the_camera_model_projects_them(renderer):
    pose = Pose(0.0, 0.4, -0.3, 1.1)
    frame = renderer.render(pose)
    found = {d.tag_id: d for d in detect_tags(frame, make_detector())}
    arena = renderer.arena
    assert set(found) == {arena.robot_tag_id} | {t.id for t in arena.layout.tags}
    # the robot's tag: corners at the projection of its 3D corners (TL, TR, BR, BL), sub-pixel
    truth = renderer.robot_corners_px(pose, arena.robot_tag_size_m)
    assert np.abs(found[arena.robot_tag_id].corners_px - truth).max() < 0.3
    # a floor tag, through OpenCV's forward model
    import cv2

    tag = arena.layout.tags[0]
    px, _ = cv2.projectPoints(
        arena.layout.corners_m(tag).reshape(-1, 1, 3),
        np.array(arena.rvec),
        np.array(arena.tvec),
        arena.camera.K,
        arena.camera.dist,
    )
    assert np.abs(found[tag.id].corners_px - px.reshape(-1, 2)).max() < 0.3


def test_hidden_frames_hide_the_robot_and_the_noise_is_seeded(renderer):
    pose = Pose(0.0, 0.0, 0.0, 0.0)
    hidden = renderer.render(pose, occluded=True)
    assert 0 not in {d.tag_id for d in detect_tags(hidden, make_detector())}
    small = twin.default_arena(image_size=(320, 180))
    a, b, c = (twin.TwinRenderer(small, twin.Imaging(seed=seed)) for seed in (5, 5, 6))
    assert np.array_equal(a.render(pose), b.render(pose))
    assert not np.array_equal(a.render(pose), c.render(pose))


def test_cli_writes_video_truth_and_calibration_files(tmp_path, capsys):
    out = tmp_path / "twin"
    assert (
        twin.main(
            [
                "--out",
                str(out),
                "--duration",
                "1",
                "--lead-in",
                "0.5",
                "--size",
                "640x360",
                "--hide",
                "5-8",
                "--format",
                "avi",
            ]
        )
        == 0
    )
    assert "wrote" in capsys.readouterr().out
    with open(out / "ground_truth.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 45
    assert [r["frame"] for r in rows if r["visible"] == "0"] == ["5", "6", "7", "8"]
    assert rows[0]["x_m"] == rows[14]["x_m"]  # standing still during the lead-in
    assert math.isclose(float(rows[15]["t_s"]), 0.5)
    assert load_camera(out / "camera.json").image_size == (640, 360)
    assert len(load_layout(out / "floor_layout.json").tags) == 8
    from tracking.source import FrameSource

    with FrameSource(str(out / "video.avi")) as source:
        assert sum(1 for _ in source) == 45


def test_the_ray_cache_renders_the_frames_rays_per_frame_do():
    """The robot's rays through the lens are kept between frames (tiles of the tag plane); the
    frames are those of the renderer that computes them per frame."""
    small = twin.default_arena(image_size=(320, 180))
    cached, fresh = (twin.TwinRenderer(small, twin.Imaging(seed=3), cache_rays=c) for c in (True, False))
    poses = [Pose(0.0, 0.2 * k - 0.5, 0.1 * k - 0.3, 0.7 * k) for k in range(6)]
    for pose in poses + poses[::-1]:  # a patch over tiles computed before, and over new ones
        assert np.array_equal(cached.render(pose), fresh.render(pose))
    assert cached._tag_plane._tiles  # kept

"""The robot tag's mounting: measured once from the robot facing a floor tag, in a file the tracker needs."""

from __future__ import annotations

import dataclasses
import json
import math
import re

import cv2
import pytest

from tracking import robot_tag as robot_tag_cli
from tracking.calibration_files import save_camera, save_floor, save_layout
from tracking.detect import detect_tags, make_detector
from tracking.floor_calibration import fit_floor, observe_floor_tags
from tracking.robot_tag import RobotTagError, RobotTagMeasurementError, load_robot_tag, measure_mounting
from tracking.twin import Pose, TwinRenderer, default_arena

from .conftest import ROBOT

YAW = math.radians(-90.0)  # the tag stuck on square, a quarter turn: robot heading minus tag heading
SKEWED = math.radians(-70.0)  # a tag stuck on at an angle
HEIGHT = 0.08


def _scene(folder, yaw):
    """Five frames of the robot at (-0.5, 0.3), facing floor tag 4 at (1.35, 0), its tag turned by
    ``yaw`` and 8 cm up; plus the floor calibration made from them."""
    arena = dataclasses.replace(default_arena(), robot_tag_yaw_rad=yaw, robot_tag_height_m=HEIGHT)
    renderer = TwinRenderer(arena)
    heading = math.atan2(0.0 - 0.3, 1.35 - (-0.5))
    frames = [renderer.render(Pose(0.0, -0.5, 0.3, heading)) for _ in range(5)]
    for k, frame in enumerate(frames):
        cv2.imwrite(str(folder / f"facing_{k}.png"), frame)
    floor = fit_floor(arena.camera, arena.layout, observe_floor_tags(frames, arena.layout), image_size=(1280, 720))
    save_camera(arena.camera, folder / "camera.json")
    save_floor(floor, folder / "floor.json")
    save_layout(arena.layout, folder / "floor_layout.json")
    detector = make_detector()
    return folder, arena, floor, [detect_tags(f, detector) for f in frames]


@pytest.fixture(scope="module")
def facing(tmp_path_factory):
    return _scene(tmp_path_factory.mktemp("facing"), YAW)


@pytest.fixture(scope="module")
def skewed(tmp_path_factory):
    return _scene(tmp_path_factory.mktemp("skewed"), SKEWED)


def test_mounting_yaw_and_height_are_measured_from_the_robot_facing_a_floor_tag(skewed):
    # a tag at -70 degrees (measured with skewed=True): the yaw within 0.5 degree, the height within 4 mm
    folder, arena, floor, detections = skewed
    by_size = measure_mounting(
        arena.camera, floor, arena.layout, detections, facing=4, robot_id="snake", tag_size_m=arena.robot_tag_size_m,
        skewed=True,
    )  # fmt: skip
    assert by_size.tag_id == 0 and by_size.robot_id == "snake"
    assert math.degrees(by_size.yaw_rad) == pytest.approx(math.degrees(SKEWED), abs=0.5)
    assert by_size.height_m == pytest.approx(HEIGHT, abs=0.004)
    given = measure_mounting(
        arena.camera, floor, arena.layout, detections, facing=4, robot_id="snake", tag_height_m=HEIGHT, skewed=True
    )
    assert given.height_m == HEIGHT and math.degrees(given.yaw_rad) == pytest.approx(math.degrees(SKEWED), abs=0.5)


def test_frames_of_a_robot_that_moves_are_refused(tmp_path):
    """A run video read past its standing stretch: the robot creeps 2 mm a frame towards the tag;
    the first 2 frames are accepted (a spread of 1 mm), all 8 are refused in one line."""
    arena = dataclasses.replace(default_arena(), robot_tag_yaw_rad=YAW, robot_tag_height_m=HEIGHT)
    renderer = TwinRenderer(arena)
    heading = math.atan2(0.0 - 0.3, 1.35 - (-0.5))
    frames = [
        renderer.render(Pose(0.0, -0.5 + 0.002 * k * math.cos(heading), 0.3 + 0.002 * k * math.sin(heading), heading))
        for k in range(8)
    ]
    floor = fit_floor(arena.camera, arena.layout, observe_floor_tags(frames, arena.layout), image_size=(1280, 720))
    detector = make_detector()
    detections = [detect_tags(f, detector) for f in frames]
    kwargs = dict(facing=4, robot_id="snake", tag_height_m=HEIGHT)
    tag = measure_mounting(arena.camera, floor, arena.layout, detections[:2], **kwargs)
    assert tag.measured["standing_spread_mm"] < 2 and abs(math.degrees(tag.yaw_rad - YAW)) < 2
    with pytest.raises(RobotTagMeasurementError) as refused:
        measure_mounting(arena.camera, floor, arena.layout, detections, **kwargs)
    assert str(refused.value).startswith("--frames: the robot moved during the 8 frames read (its tag up to 7")


def test_a_square_tag_is_accepted_without_skewed_tag(facing):
    folder, arena, floor, detections = facing
    tag = measure_mounting(
        arena.camera, floor, arena.layout, detections, facing=4, robot_id="snake", tag_height_m=HEIGHT
    )
    assert math.degrees(tag.yaw_rad) == pytest.approx(-90.0, abs=1.0)  # 0.56 measured
    assert abs(tag.measured["off_quarter_turn_deg"]) < 1.0


def test_a_robot_not_facing_the_named_tag_is_refused_with_what_was_seen(facing):
    # the robot faces tag 4; naming tag 2 puts its tag 20-odd degrees off every quarter turn
    folder, arena, floor, detections = facing
    with pytest.raises(RobotTagMeasurementError) as refused:
        measure_mounting(arena.camera, floor, arena.layout, detections, facing=2, robot_id="snake", tag_height_m=HEIGHT)
    message = str(refused.value)
    assert message.startswith("--facing: the robot does not face floor tag 2: its tag sits at")
    assert "from the nearest quarter turn" in message and "\n" not in message
    # a tag mounted at an angle on purpose is measured with skewed=True (--skewed-tag)
    wrong = measure_mounting(
        arena.camera, floor, arena.layout, detections, facing=2, robot_id="snake", tag_height_m=HEIGHT, skewed=True
    )
    assert abs(math.degrees(math.remainder(wrong.yaw_rad - YAW, 2 * math.pi))) > 20


def test_a_tag_stuck_at_an_angle_needs_skewed_tag(skewed, tmp_path, capsys):
    folder, arena, floor, detections = skewed
    with pytest.raises(RobotTagMeasurementError, match=r"\+20\.\d from the nearest quarter turn \(-90\)"):
        measure_mounting(arena.camera, floor, arena.layout, detections, facing=4, robot_id="snake", tag_height_m=HEIGHT)
    tag = measure_mounting(
        arena.camera, floor, arena.layout, detections, facing=4, robot_id="snake", tag_height_m=HEIGHT, skewed=True
    )
    assert math.degrees(tag.yaw_rad) == pytest.approx(-70.0, abs=0.5)
    args = ["--robot", str(ROBOT), "--source", str(folder), "--camera", str(folder / "camera.json"), "--floor",
            str(folder / "floor.json"), "--layout", str(folder / "floor_layout.json"), "--facing", "4", "--tag-size", "0.072"]  # fmt: skip
    assert robot_tag_cli.main([*args, "--out", str(tmp_path / "a.json")]) == 2
    assert "does not face floor tag 4" in capsys.readouterr().err and not (tmp_path / "a.json").exists()
    assert robot_tag_cli.main([*args, "--skewed-tag", "--out", str(tmp_path / "b.json")]) == 0


def test_cli_writes_the_robot_tag_file_and_refuses_bad_input(skewed, tmp_path, capsys):
    folder, arena, _, _ = skewed
    out = tmp_path / "snake.tag.json"
    args = ["--robot", str(ROBOT), "--source", str(folder), "--camera", str(folder / "camera.json")]
    args += ["--floor", str(folder / "floor.json"), "--layout", str(folder / "floor_layout.json"), "--facing", "4"]
    args += ["--skewed-tag"]
    assert robot_tag_cli.main([*args, "--tag-size", "0.072", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert re.search(r"mounting yaw -(69\.[5-9]|70\.[0-5]) deg", printed), printed
    assert "towards floor tag 4" in printed and str(out) in printed
    tag = load_robot_tag(out)
    assert tag.robot_id == json.loads(ROBOT.read_text())["id"]
    assert math.degrees(tag.yaw_rad) == pytest.approx(-70.0, abs=0.5)
    assert tag.height_m == pytest.approx(HEIGHT, abs=0.004)
    for extra, words in [
        ([], "--tag-height / --tag-size: expected exactly one"),
        (["--tag-size", "0.072", "--tag-height", "0.06"], "expected exactly one"),
        (["--tag-size", "0.072", "--facing", "9"], "--facing: expected one of the layout's floor tags (1, 2, 3"),
        (["--tag-size", "0.072", "--tag-id", "3"], "--tag-id: tag 3 is a floor tag"),
        (["--tag-size", "0.072", "--tag-id", "5000"], None),
        (["--tag-size", "-1"], "--tag-size: expected a finite number > 0 and <= 1"),
    ]:
        bad = tmp_path / "bad.tag.json"
        try:  # a number out of range stops in the parser (SystemExit 2), the rest returns 2
            rc = robot_tag_cli.main([*args, *extra, "--out", str(bad)])
        except SystemExit as stopped:
            rc = stopped.code
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1 and not bad.exists(), (extra, err)
        if words:
            assert words in err, err


def test_a_missing_or_malformed_robot_tag_file_names_the_command(tmp_path):
    with pytest.raises(
        RobotTagError, match=r"file: expected the robot's tag mounting .* python -m calibration.robot_tag"
    ):
        load_robot_tag(tmp_path / "none.tag.json")
    path = tmp_path / "t.json"
    good = {"format": "robot-tag", "version": 1, "robot_id": "a", "tag_id": 0, "tag_yaw_rad": 0.1, "tag_height_m": 0.06}
    for change, field in [
        ({"format": "floor-layout"}, "format"),
        ({"tag_height_m": "high"}, "tag_height_m"),
        ({"tag_yaw_rad": None}, "tag_yaw_rad"),
        ({"robot_id": ""}, "robot_id"),
        ({"extra": 1}, "extra"),
    ]:
        path.write_text(json.dumps({**good, **change}))
        with pytest.raises(RobotTagError, match=rf"t.json: {field}: "):
            load_robot_tag(path)
    path.write_text(json.dumps(good))
    assert load_robot_tag(path).yaw_rad == 0.1

"""The tracker on rendered twin videos: accuracy, gaps, the start frame, the CLI's files and errors."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from mcap_log import read_messages, read_schemas
from shared_cpg import PHYSICAL_TARGETS, load_robot, point_navigation_fitness, robot_sha256
from tracking import track
from tracking.bench import MAX_ERROR_MM, MAX_HEADING_ERROR_DEG, MAX_MEDIAN_ERROR_MM, accuracy
from tracking.track import TrackSettings, score_run, track_frames, track_source
from tracking.twin import Pose

from .conftest import FPS, HIDDEN, LEAD_IN_S, MOTION_S, ROBOT, ROOT

DURATION_S = MOTION_S - 0.5


@pytest.fixture(scope="module")
def tracked(twin_run):
    return track_source(str(twin_run.video), twin_run.camera, twin_run.floor, TrackSettings(duration_s=DURATION_S))


def test_position_and_heading_errors_within_limits(twin_run, tracked):
    acc = accuracy(tracked, twin_run.truth)
    assert acc.frames_compared >= len(twin_run.truth) - len(HIDDEN) - 5
    assert acc.median_error_mm <= MAX_MEDIAN_ERROR_MM
    assert acc.max_error_mm <= MAX_ERROR_MM
    assert acc.max_heading_error_deg <= MAX_HEADING_ERROR_DEG


def test_hidden_robot_is_a_marked_gap_not_a_jump(twin_run, tracked):
    acc = accuracy(tracked, twin_run.truth)
    assert acc.hidden_frames == len(HIDDEN)
    assert acc.hidden_frames_in_gaps == len(HIDDEN)
    assert len(tracked.gaps) == 1
    assert acc.max_step_mm < 10.0  # at 30 fps the core moves a few mm per frame
    hidden_times = [k / FPS for k in HIDDEN]
    gap = tracked.gaps[0]
    assert gap.after_s < min(hidden_times) and gap.before_s > max(hidden_times)
    marked = [s for s in tracked.samples if s.gap]
    assert marked, "5 Hz samples inside the hidden interval are marked"
    for s in marked:  # inside the gap: on the straight line between the poses either side
        assert tracked.t0_s + s.t_s == pytest.approx(np.clip(tracked.t0_s + s.t_s, gap.after_s, gap.before_s))


def test_run_starts_at_first_motion_in_the_robots_start_frame(twin_run, tracked):
    # the robot stands still for the lead-in, then the simulation starts
    assert tracked.t0_s == pytest.approx(LEAD_IN_S, abs=0.25)
    truth = {round(p.t_s * FPS): p for p, _ in twin_run.truth}
    start = truth[round(LEAD_IN_S * FPS)]
    assert math.hypot(tracked.start[0] - start.x_m, tracked.start[1] - start.y_m) < 0.01
    assert abs(math.remainder(tracked.start[2] - start.heading_rad, 2 * math.pi)) < math.radians(3)
    assert len(tracked.samples) == round(DURATION_S * 5) + 1
    first = tracked.samples[0]  # at t0 the robot is where it stood, the origin of its start frame
    assert math.hypot(first.x_m, first.y_m) < 0.005 and abs(first.heading_rad) < math.radians(3)
    # the start frame: +x along the start heading, +y to its left; compare with the truth moved there
    c, s = math.cos(tracked.start[2]), math.sin(tracked.start[2])
    errors = []
    for sample in tracked.samples:
        if sample.gap:
            continue
        p = truth[round((sample.t_s + tracked.t0_s) * FPS)]
        dx, dy = p.x_m - tracked.start[0], p.y_m - tracked.start[1]
        errors.append(math.hypot(sample.x_m - (c * dx + s * dy), sample.y_m - (-s * dx + c * dy)))
    assert np.median(errors) < 0.005


def test_tracked_fitness_is_the_scorer_on_the_true_path(twin_run, tracked):
    t0 = tracked.t0_s
    truth = {round(p.t_s * FPS): p for p, _ in twin_run.truth}
    start = truth[round(t0 * FPS)]
    c, s = math.cos(start.heading_rad), math.sin(start.heading_rad)
    true_path = []
    for k in range(round(DURATION_S * 5) + 1):
        p = truth[round((t0 + k / 5) * FPS)]
        dx, dy = p.x_m - start.x_m, p.y_m - start.y_m
        true_path.append((c * dx + s * dy, -s * dx + c * dy))
    expected = point_navigation_fitness(true_path, PHYSICAL_TARGETS)
    assert tracked.fitness == pytest.approx(expected.fitness, abs=0.03)
    assert tracked.path_length_m == pytest.approx(expected.path_length, rel=0.1)


def test_heading_follows_the_tag_in_every_direction(renderer):
    # the robot spins on the spot once (9 degrees a frame) while drifting across the floor
    poses = [Pose(k / FPS, -0.5 + 0.004 * k, 0.3 - 0.002 * k, k * 2 * math.pi / 40 - math.pi) for k in range(40)]
    frames = [(p.t_s, renderer.render(p)) for p in poses]
    from tracking.floor_calibration import fit_floor, observe_floor_tags

    arena = renderer.arena
    floor = fit_floor(
        arena.camera,
        arena.layout,
        observe_floor_tags([renderer.render(None)], arena.layout),
        image_size=arena.camera.image_size,
    )
    records, _, _ = track_frames(
        frames, arena.camera, floor, TrackSettings(start="now", tag_height_m=arena.robot_tag_height_m)
    )
    assert all(r.observation is not None for r in records)
    for r, p in zip(records, poses, strict=True):
        assert abs(math.remainder(r.observation.heading_rad - p.heading_rad, 2 * math.pi)) < math.radians(1)
        assert math.hypot(r.observation.x_m - p.x_m, r.observation.y_m - p.y_m) < 0.002
    run = score_run(records, TrackSettings(start="now", duration_s=1.0))
    assert run.t0_s == 0.0 and not run.rejected and not run.gaps


def _run_cli(twin_run, out, *extra, camera=None, floor=None, source=None, robot_tag=None, terrain="flat"):
    return track.main(
        [
            "--source", str(source or twin_run.video),
            "--camera", str(camera or twin_run.camera_path),
            "--floor", str(floor or twin_run.floor_path),
            "--out", str(out),
            "--duration", str(DURATION_S),
            "--robot", str(ROBOT),
            "--robot-tag", str(robot_tag or twin_run.robot_tag_path),
            "--terrain", terrain,
            *extra,
        ]
    )  # fmt: skip


def _robot_tag(tmp_path, name="robot.tag.json", **change):
    doc = {
        "format": "robot-tag",
        "version": 1,
        "robot_id": "snake",
        "tag_id": 0,
        "tag_yaw_rad": 0.0,
        "tag_height_m": 0.0603,
    }
    doc.update(change)
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


def test_cli_writes_trajectory_fitness_mcap_and_plot(twin_run, tmp_path, capsys):
    out = tmp_path / "runs" / "snake" / "flat" / "run01"
    assert _run_cli(twin_run, out) == 0
    assert "fitness" in capsys.readouterr().out
    doc = json.loads((out / "fitness.json").read_text())
    assert doc["format"] == "tracked-run" and doc["robot_id"] == "snake" and doc["terrain"] == "flat"
    assert doc["robot_sha256"] == robot_sha256(load_robot(ROBOT)) and doc["robot_file"] == str(ROBOT)
    assert doc["robot_tag"] == {
        "file": str(twin_run.robot_tag_path),
        "tag_id": 0,
        "tag_yaw_rad": 0.0,
        "tag_height_m": 0.0603,
    }
    with open(out / "trajectory.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == round(DURATION_S * 5) + 1
    assert [float(r["t_s"]) for r in rows[:3]] == [0.0, 0.2, 0.4]
    rescored = point_navigation_fitness([(float(r["x_m"]), float(r["y_m"])) for r in rows], doc["targets"])
    assert doc["fitness"] == pytest.approx(rescored.fitness, abs=1e-4)
    assert doc["gap_samples"] == sum(r["gap"] == "1" for r in rows) > 0
    assert len(doc["gaps"]) == 1
    schemas = read_schemas(out / "track.mcap")
    assert schemas["/tracking/floor_pose"] == "foxglove.PoseInFrame"
    assert schemas["/camera/overhead"] == "foxglove.CompressedImage"
    poses = [m for topic, _, m in read_messages(out / "track.mcap", topics=["/tracking/start_frame_pose"])]
    assert len(poses) == len(rows)
    assert (out / "path.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(out.glob("*.tmp")) and [p.name for p in out.glob(".*")] == [".lamarck-output.json"]


def _assert_one_line_and_nothing_written(capsys, out, *needles):
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err
    assert not out.exists() or not any(out.iterdir())


def test_unreadable_video_is_one_line_exit_2(twin_run, tmp_path):
    # a real process, so that what OpenCV and FFmpeg print on the native stderr counts too
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"this is not a video" * 100)
    out = tmp_path / "out"
    args = [
        "--source",
        str(bad),
        "--camera",
        str(twin_run.camera_path),
        "--floor",
        str(twin_run.floor_path),
        "--out",
        str(out),
        "--robot",
        str(ROBOT),
        "--robot-tag",
        str(twin_run.robot_tag_path),
        "--terrain",
        "flat",
    ]
    done = subprocess.run([sys.executable, "-m", "tracking.track", *args], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 2
    err = done.stderr.strip()
    assert len(err.splitlines()) == 1 and "broken.mp4" in err and "video" in err, err
    assert not out.exists()


def test_calibration_file_of_the_wrong_kind_is_one_line_exit_2(twin_run, tmp_path, capsys):
    out = tmp_path / "out"
    assert _run_cli(twin_run, out, camera=twin_run.floor_path) == 2
    _assert_one_line_and_nothing_written(capsys, out, "floor.json", "format", "camera-calibration", "--floor")


def test_tag_never_seen_is_one_line_exit_2(twin_run, tmp_path, capsys):
    out = tmp_path / "out"
    assert _run_cli(twin_run, out, robot_tag=_robot_tag(tmp_path, tag_id=42)) == 2
    _assert_one_line_and_nothing_written(capsys, out, "tag 42", "never seen")
    assert _run_cli(twin_run, out, robot_tag=_robot_tag(tmp_path, tag_id=3)) == 2  # a floor tag is not the robot
    _assert_one_line_and_nothing_written(capsys, out, "tag 3", "floor tags")


def test_bad_option_values_are_one_line_exit_2(twin_run, tmp_path, capsys):
    out = tmp_path / "out"
    assert _run_cli(twin_run, out, "--targets", "0.4;0") == 2
    _assert_one_line_and_nothing_written(capsys, out, "--targets")
    assert _run_cli(twin_run, out, "--start", "key") == 2
    _assert_one_line_and_nothing_written(capsys, out, "live camera")


def test_reality_gap_of_the_twin_is_close_to_zero(twin_run, tmp_path):
    """The twin's video is the simulation itself: tracked and simulated fitness must agree."""
    from sim.reality import gap

    from .conftest import ROBOT

    runs = tmp_path / "runs"
    assert _run_cli(twin_run, runs / "snake" / "flat" / "run01") == 0
    out = tmp_path / "gap"
    assert gap.main(["--robot", str(ROBOT), "--real", str(runs), "--out", str(out)]) == 0
    (entry,) = json.loads((out / "gap.json").read_text())["entries"]
    assert entry["runs"] == 1 and not entry["sim_unstable"]
    assert abs(entry["gap"]) < 0.03


def test_unknown_option_is_one_line_exit_2(twin_run, tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        _run_cli(twin_run, tmp_path / "out", "--colour", "red")
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--colour" in err


def test_one_clock_across_frames_csv_fitness_json_and_trajectory_csv(twin_run, tmp_path):
    out = tmp_path / "run"
    assert _run_cli(twin_run, out) == 0
    doc = json.loads((out / "fitness.json").read_text())
    with open(out / "frames.csv", newline="") as f:
        frames = list(csv.DictReader(f))
    t0 = doc["start"]["source_t_s"]
    assert t0 == pytest.approx(LEAD_IN_S, abs=0.15) and "seconds from the run's start" in doc["clock"]
    for row in frames:
        assert float(row["t_s"]) == pytest.approx(float(row["source_t_s"]) - t0, abs=2e-4)
        assert float(row["source_t_s"]) == pytest.approx(int(row["frame"]) / FPS, abs=1e-4)
    hidden = [float(r["t_s"]) for r in frames if r["detected"] == "0"]
    (gap,) = doc["gaps"]
    assert len(hidden) == len(HIDDEN) and all(gap["after_s"] < t < gap["before_s"] for t in hidden)
    still = [float(r["t_s"]) for r in frames if float(r["t_s"]) < 0]  # the lead-in, before the start
    assert still and max(still) < 0 <= min(float(r["t_s"]) for r in frames if float(r["t_s"]) >= 0) < 1 / FPS + 1e-9


def test_a_run_without_the_robots_setup_is_refused_with_the_command_that_makes_it(twin_run, tmp_path, capsys):
    out = tmp_path / "out"
    base = ["--source", str(twin_run.video), "--camera", str(twin_run.camera_path), "--floor", str(twin_run.floor_path)]
    base += ["--out", str(out)]
    assert _exit_code(track.main, [*base, "--robot", str(ROBOT), "--terrain", "flat"]) == 2
    _assert_one_line_and_nothing_written(
        capsys, out, "--robot-tag: expected the robot's tag mounting", "python -m calibration.robot_tag --robot"
    )
    assert _run_cli(twin_run, out, robot_tag=tmp_path / "missing.tag.json") == 2
    # the command in the hint is whole, however long the message before it
    _assert_one_line_and_nothing_written(capsys, out, "missing.tag.json: file:", "--out ROBOT.tag.json")
    assert _run_cli(twin_run, out, robot_tag=_robot_tag(tmp_path, robot_id="gecko")) == 2
    _assert_one_line_and_nothing_written(capsys, out, "robot_id: expected the mounting of robot 'snake'", "'gecko'")
    assert _exit_code(track.main, [*base, "--robot", str(ROBOT), "--robot-tag", str(twin_run.robot_tag_path)]) == 2
    _assert_one_line_and_nothing_written(capsys, out, "--terrain: expected the floor the run is on (flat or rugged)")


def _exit_code(main, argv) -> int:
    try:
        return main(argv)
    except SystemExit as stop:
        return stop.code


def test_the_help_shows_what_is_required_and_a_removed_option_names_its_replacement(capsys):
    with pytest.raises(SystemExit):
        track.main(["--help"])
    usage = " ".join(capsys.readouterr().out.split("\n\n")[0].split())
    for option in ("--robot ROBOT", "--robot-tag ROBOT_TAG", "--terrain {flat,rugged}", "--source SOURCE"):
        assert option in usage and f"[{option}" not in usage, usage
    for removed in ("--tag-id", "--tag-yaw", "--tag-height", "--robot-id"):
        args = ["--source", "0", "--camera", "c", "--floor", "f", "--out", "o", "--robot", "r", "--terrain", "flat"]
        assert _exit_code(track.main, [*args, "--robot-tag", "t", removed, "3"]) == 2
        err = capsys.readouterr().err
        assert f"{removed} was removed: replaced by --robot-tag FILE" in err and len(err.strip().splitlines()) == 1


def _track_telling(twin_run, duration_s):
    """Track the twin video; each warning comes with the number of frames read when it was given."""
    from tracking.source import FrameSource

    yielded, told = [0], []

    def counted(source):
        for item in source:
            yielded[0] += 1
            yield item

    with FrameSource(str(twin_run.video)) as source:
        records, _, _ = track_frames(
            counted(source), twin_run.camera, twin_run.floor, TrackSettings(duration_s=duration_s),
            last_frame_s=(source.frame_count - 1) / source.fps, warn=lambda line: told.append((yielded[0], line)),
        )  # fmt: skip
    return told, records


def test_a_lead_in_too_short_for_a_complete_run_is_told_when_the_run_starts(twin_run):
    """The 6 s video: a 5.5 s run starting on motion at about 1 s cannot be complete; the warning
    comes when the run starts, not at the end; a 7 s run is told at the first frame."""
    for duration, when_s, words in [
        (5.5, LEAD_IN_S + 0.3, "the run starts at 1."),
        (7.0, 1 / FPS, "less than a 7 s run"),
    ]:
        told, records = _track_telling(twin_run, duration)
        (at, line), *_ = told
        assert words in line and ("will be incomplete" in line or "cannot be complete" in line), line
        assert at / FPS <= when_s  # told at the start, with most of the video still to come
        assert at < len(records) - 100
        assert not score_run(records, TrackSettings(duration_s=duration)).complete
    told, records = _track_telling(twin_run, DURATION_S)
    assert told == []  # 1 s standing + 4.5 s fit in the 6 s video
    assert score_run(records, TrackSettings(duration_s=DURATION_S)).complete


def test_a_heading_that_disagrees_with_the_travel_for_the_whole_run_is_warned():
    from tracking.track import FrameRecord, heading_warnings
    from tracking.trajectory import Observation

    def run(heading):  # walking along +x at 5 cm/s, the tag saying `heading`
        records = [
            FrameRecord(k, k / 30, None, Observation(k, k / 30, 0.05 * k / 30, 0.0, heading), 1.0) for k in range(200)
        ]
        return score_run(records, TrackSettings(start="now", duration_s=6.0))

    (line,) = heading_warnings(run(math.radians(90)))
    assert "moved -90 degrees off its tracked heading for the whole run" in line
    assert "mounting yaw" in line and "python -m calibration.robot_tag" in line
    # the outside campaign's mis-aimed mounting: 23 degrees off, consistency 1.00: warned
    assert len(heading_warnings(run(math.radians(23.2)))) == 1
    assert heading_warnings(run(math.radians(10))) == []  # under the 15 degree threshold
    # fitness.json keeps the offset whether or not it warned
    from tracking.run_files import fitness_document

    doc = fitness_document(run(math.radians(23.2)), provenance={})["heading_travel"]
    assert doc["offset_deg"] == pytest.approx(-23.2, abs=0.1) and doc["consistency"] > 0.99 and doc["warned"]
    assert not fitness_document(run(math.radians(10)), provenance={})["heading_travel"]["warned"]


def test_a_camera_size_other_than_the_calibrations_is_refused_before_the_camera_opens(twin_run, tmp_path, capsys):
    out = tmp_path / "out"
    args = ["--source", "/dev/video97", "--camera", str(twin_run.camera_path), "--floor", str(twin_run.floor_path),
            "--out", str(out), "--robot", str(ROBOT), "--robot-tag", str(twin_run.robot_tag_path), "--terrain", "flat"]  # fmt: skip
    w, h = twin_run.camera.image_size
    assert track.main([*args, "--camera-size", "640x480"]) == 2
    err = capsys.readouterr().err
    assert (
        f"--camera-size: expected the size the camera calibration {twin_run.camera_path} was made at ({w}x{h})" in err
    )
    assert track.main([*args, "--camera-size", f"{w}x{h}"]) == 2  # the size is right: now the device is missing
    assert "/dev/video97: source: expected a camera device, there is no such device" in capsys.readouterr().err
    assert _exit_code(track.main, [*args, "--camera-size", "big"]) == 2
    assert "expected WIDTHxHEIGHT" in capsys.readouterr().err


def test_a_hidden_tag_is_searched_near_where_it_went_and_found_again_when_it_comes_back(twin_run):
    from tracking.bench import occlusion
    from tracking.source import FrameSource

    with FrameSource(str(twin_run.video)) as source:
        frames = [f for _, f in source][:120]
    before, now = occlusion(frames, TrackSettings().tag_id, start=40, length=24).values()
    assert before["frames_to_find_again"] == now["frames_to_find_again"] == 0
    # before: the whole frame on every hidden frame (and again at decimation 1 when that fails)
    assert before["whole_frame_searches"] >= 2 * 24
    # now: a window first; the whole frame on the first lost frame, then every 4th
    assert now["whole_frame_searches"] <= 2 * (1 + 24 // 4)


def test_a_source_that_cannot_be_read_is_refused_before_the_live_view_starts(twin_run, tmp_path, capsys):
    garbage = tmp_path / "garbage.mp4"
    garbage.write_bytes(bytes(range(256)) * 12)
    out = tmp_path / "out"
    assert _run_cli(twin_run, out, "--view", "--view-port", "0", source=garbage) == 2
    err = capsys.readouterr().err
    assert "live view on" not in err and "garbage.mp4" in err and len(err.strip().splitlines()) == 1


def test_the_floor_calibration_refuses_an_unreadable_source_before_its_live_view(twin_run, tmp_path, capsys):
    from tracking import floor_calibration

    garbage = tmp_path / "garbage.mp4"
    garbage.write_bytes(bytes(range(256)) * 12)
    args = ["--source", str(garbage), "--camera", str(twin_run.camera_path),
            "--layout", str(twin_run.folder / "floor_layout.json"), "--out", str(tmp_path / "floor.json")]  # fmt: skip
    assert floor_calibration.main([*args, "--view", "--view-port", "0"]) == 2
    err = capsys.readouterr().err
    assert "live view on" not in err and "garbage.mp4" in err and len(err.strip().splitlines()) == 1

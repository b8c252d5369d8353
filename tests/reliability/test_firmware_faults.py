"""The firmware under faults: the servos end neutral, then off, and the error is one line.

Interruption by SIGTERM / SIGINT is tested in ``tests/firmware_pi/test_run_cli.py`` (neutral,
then off, exit 128 + N, a readable log). Here: the log's disk fills up in the middle of a run
(a real 8 kB tmpfs), and log paths that cannot be written are refused before anything moves.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from firmware_pi.hardware import hardware_from_dict
from tests.firmware_pi.helpers import VECTORS, hardware_dict, hinge_ids, vector_robot
from tests.reliability.faults import ROOT, in_mount_namespace, one_line, python_command


@pytest.fixture
def files(tmp_path):
    robot, _ = vector_robot("spider")
    hw_path = tmp_path / "hardware.json"
    hw_path.write_text(json.dumps(hardware_dict(hinge_ids(robot))))
    return VECTORS / "spider.robot.json", hw_path


def test_a_full_disk_under_the_log_leaves_the_servos_neutral_then_off(files, tmp_path):
    robot_path, hw_path = files
    small, bus_log = tmp_path / "small", tmp_path / "bus.json"
    small.mkdir()
    run = python_command(
        ROOT / "firmware_pi" / "run.py", robot_path, "--hardware", hw_path, "--plant", "fake", "--duration", "3",
        "--image-hz", "0", "--neutral-hold", "0.1", "--log", small / "run.mcap", "--bus-log", bus_log, "-q",
    )  # fmt: skip
    done = in_mount_namespace(f"mount -t tmpfs -o size=8k tmpfs {small} && {run}")
    assert done.returncode == 1, done.stderr
    line = one_line(done.stderr)
    assert "--log" in line and "No space left on device" in line and "servos neutral, then off" in line
    hw = hardware_from_dict(json.loads(hw_path.read_text()))
    state = json.loads(bus_log.read_text())
    for servo in hw.servos:
        writes = [w for w in state["log"] if w["channel"] == servo.channel]
        assert writes[-2]["pulse_us"] == pytest.approx(servo.centre_us, abs=2.5)  # neutral ...
        assert writes[-1]["pulse_us"] is None  # ... then off
    assert state["pulses_us"] == [None] * 16


def test_log_paths_that_cannot_be_written_are_refused_before_anything_moves(files, tmp_path):
    robot_path, hw_path = files
    bus_log = tmp_path / "bus.json"
    earlier = tmp_path / "earlier.mcap"
    earlier.write_bytes(b"an earlier run")
    ro = tmp_path / "ro"
    ro.mkdir()
    for log, words in ((earlier, "never overwritten"), (ro / "run.mcap", "not writable")):
        run = python_command(
            ROOT / "firmware_pi" / "run.py", robot_path, "--hardware", hw_path, "--plant", "fake",
            "--duration", "1", "--log", log, "--bus-log", bus_log,
        )  # fmt: skip
        done = in_mount_namespace(f"mount -t tmpfs -o ro tmpfs {ro} && {run}")
        assert done.returncode == 2, done.stderr
        assert words in one_line(done.stderr) and done.stdout == ""
        assert not bus_log.exists()  # the fake HAT was never even opened
    assert earlier.read_bytes() == b"an earlier run"


@pytest.mark.parametrize("source", ["97", "not-a-video.avi", "garbage.mp4"])
def test_a_camera_that_cannot_be_opened_is_one_line_without_opencvs_own_messages(files, tmp_path, source):
    # garbage.mp4 goes through FFmpeg's mp4 demuxer, which logs "moov atom not found" on its own
    robot_path, hw_path = files
    if source.endswith(".avi"):
        (tmp_path / source).write_text("not a video")
        source = str(tmp_path / source)
    elif source.endswith(".mp4"):
        (tmp_path / source).write_bytes(bytes(range(256)) * 12)
        source = str(tmp_path / source)
    done = subprocess.run(
        [sys.executable, str(ROOT / "firmware_pi" / "run.py"), str(robot_path), "--hardware", str(hw_path),
         "--plant", "fake", "--duration", "0.5", "--camera", source],
        capture_output=True, text=True, timeout=120, cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)},
    )  # fmt: skip
    assert done.returncode == 2
    line = one_line(done.stderr)
    assert "--camera" in line and "WARN" not in done.stderr

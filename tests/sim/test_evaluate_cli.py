"""``python -m sim.evaluate``: summaries, JSON, bad input, video."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from shared_cpg import load_robot
from sim.physics.evaluator import Protocol, evaluate
from sim.physics.terrain import Terrain

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = sorted((ROOT / "examples").glob("*.robot.json"))


def run_cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sim.evaluate", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, **(env or {})},
    )


def test_examples_exist():
    assert len(EXAMPLES) >= 3


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_each_example_robot_evaluates_to_json_matching_the_library(path):
    done = run_cli(str(path), "--json", "--duration", "8", "--terrain", "rugged")
    assert done.returncode == 0, done.stderr
    document = json.loads(done.stdout)
    assert {"fitness", "targets_reached", "path_length", "trajectory", "unstable"} <= set(document)
    assert len(document["trajectory"]) == 41 and document["trajectory"][0][0] == 0.0
    expected = evaluate(load_robot(path), terrain=Terrain("rugged"), protocol=Protocol(8.0))
    assert document["fitness"] == expected.fitness  # JSON round-trips floats exactly
    assert [tuple(s) for s in document["trajectory"]] == list(expected.trajectory)


def test_readable_summary_of_a_full_run():
    done = run_cli(str(EXAMPLES[0]))
    assert done.returncode == 0, done.stderr
    assert "fitness" in done.stdout and "targets reached" in done.stdout and "301 samples" in done.stdout


def test_protocol_and_targets_options():
    done = run_cli(str(EXAMPLES[0]), "--protocol", "physical", "--json")
    document = json.loads(done.stdout)
    assert document["protocol"]["targets"] == [[0.4, 0.0], [0.0, -0.4]] and len(document["trajectory"]) == 121
    done = run_cli(str(EXAMPLES[0]), "--targets", "0.5,0.5", "1,1", "--duration", "2", "--json")
    assert json.loads(done.stdout)["protocol"]["targets"] == [[0.5, 0.5], [1.0, 1.0]]


@pytest.mark.parametrize(
    "content, field",
    [
        ("{not json", "line 1 column 2"),
        ('{"format": "robot.json", "version": 1, "id": "x", "body": {"modules": []}}', "brain"),
        (
            '{"format": "robot.json", "version": 1, "id": "x", "body": {"modules": [{"id": 0, "type": "core"}, '
            '{"id": 1, "type": "hinge", "parent": 0, "face": "top"}]}, "brain": {"type": "cpg", "hinges": []}}',
            "body.modules[1].face",
        ),
    ],
)
def test_malformed_robot_file_gives_one_line_and_exit_2(tmp_path, content, field):
    path = tmp_path / "bad.robot.json"
    path.write_text(content)
    done = run_cli(str(path), "--json")
    assert done.returncode == 2
    assert done.stdout == ""
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and field in lines[0]
    assert "Traceback" not in done.stderr


@pytest.mark.parametrize(
    "args, words",
    [
        (["missing.robot.json"], "missing.robot.json"),
        (["{example}", "--terrain", "lava"], "--terrain"),
        (["{example}", "--targets", "1;2"], "X,Y"),
        (["{example}", "--duration", "-3"], "expected a finite number > 0"),
        (["{example}", "--bogus"], "--bogus"),
        (["{example}", "--timestep", "0.003", "--duration", "1"], "physics steps per tick"),
        (["{example}", "--video", "/nonexistent/folder/run.mp4"], "existing folder"),
    ],
)
def test_bad_options_give_one_line_and_exit_2(args, words):
    done = run_cli(*[a.replace("{example}", str(EXAMPLES[0])) for a in args])
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], done.stderr
    assert "Traceback" not in done.stderr


def _gl_backend() -> str | None:
    from sim.physics.render import choose_gl_backend

    saved = os.environ.get("MUJOCO_GL")
    try:
        return choose_gl_backend()
    finally:
        if saved is None:
            os.environ.pop("MUJOCO_GL", None)


def test_video_of_a_short_run(tmp_path):
    backend = _gl_backend()
    video = tmp_path / "run.mp4"
    done = run_cli(str(EXAMPLES[0]), "--duration", "1.5", "--video", str(video), "--json")
    assert done.returncode == 0, done.stderr
    document = json.loads(done.stdout)
    if backend is None or "no offscreen GL backend" in done.stderr:
        print(f"no GL backend here ({done.stderr.strip()}); the evaluation ran without a video")
        assert "no offscreen GL backend" in done.stderr and not video.exists()
        return
    import cv2

    capture = cv2.VideoCapture(str(video))
    frames = 0
    while capture.read()[0]:
        frames += 1
    assert frames == 30  # one frame per control tick
    # Recording changes nothing: the video run is the evaluation.
    plain = evaluate(load_robot(EXAMPLES[0]), protocol=Protocol(1.5))
    assert document["fitness"] == plain.fitness
    assert not list(tmp_path.glob("*.part*"))


def test_video_without_gl_backend_says_so_and_still_evaluates(tmp_path):
    video = tmp_path / "run.mp4"
    done = run_cli(str(EXAMPLES[0]), "--duration", "1", "--video", str(video), env={"MUJOCO_GL": "disabled"})
    assert done.returncode == 0
    assert "no offscreen GL backend (set MUJOCO_GL=egl or install libosmesa6)" in done.stderr
    assert "fitness" in done.stdout and not video.exists()

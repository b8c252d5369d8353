"""Software in the loop: pulses through the real driver and the fake chip drive MuJoCo's servos;
the rendered on-board camera steers through the real detector; the run is scored."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from gpiozero.pins.mock import MockFactory, MockPWMPin

from firmware_pi.hardware import hardware_from_dict
from firmware_pi.run import run
from firmware_pi.servos import pwm_step_us
from mcap_log import read_messages, read_metadata
from shared_cpg import JOINT_RANGE_RAD, point_navigation_fitness
from tests.firmware_pi.helpers import VECTORS, hardware_dict, hinge_ids, vector_robot, write_json

ROOT = Path(__file__).resolve().parents[2]


def test_decoded_pulses_are_the_simulated_servo_targets():
    from firmware_pi.plant_sim import SimPlant

    robot, _ = vector_robot("plus")
    hw = hardware_from_dict(hardware_dict(hinge_ids(robot)))
    plant = SimPlant(robot, hw, duration_s=2.0, camera=False, compare=False)
    seen = []

    def on_tick(record):  # ctrl now holds what the previous tick's pulses decoded to
        seen.append((np.array(plant.sim.data.ctrl), np.array(record.commanded_rad)))

    try:
        result = run(
            robot,
            hw,
            bus=plant.bus,
            clock=plant.clock,
            duration_s=2.0,
            pin_factory=MockFactory(pin_class=MockPWMPin),
            plant=plant,
            on_tick=on_tick,
            neutral_hold_s=0.2,
        )
    finally:
        plant.close()
    assert result.stats.ticks == 40 and result.stats.missed_ticks == 0
    tolerance = max(pwm_step_us(plant.chip.frequency_hz) / s.us_per_rad for s in plant.servos)
    for (ctrl, _), (_, commanded_before) in zip(seen[1:], seen[:-1], strict=True):
        assert np.max(np.abs(ctrl - np.clip(commanded_before, -JOINT_RANGE_RAD, JOINT_RANGE_RAD))) <= tolerance
    assert np.max(np.abs(plant.sim.data.ctrl)) <= tolerance  # ended in the neutral pose (then PWM off)
    # 5 Hz samples over the run, scored with the shared scorer on the physical targets
    times = [s[0] for s in plant.samples]
    assert times == pytest.approx([0.2 * i for i in range(11)])
    summary = result.plant_summary
    assert summary["fitness"] == point_navigation_fitness(plant.samples, plant.targets).fitness
    x_end, y_end = plant.samples[-1][1:]
    assert math.hypot(x_end, y_end) > 0.005  # it moved


def test_physics_file_latency_delays_what_the_simulated_servos_get():
    from dataclasses import replace

    from firmware_pi.plant_sim import SimPlant
    from sim.physics.model import PhysicsSettings, ServoModel

    robot, _ = vector_robot("plus")
    hw = hardware_from_dict(hardware_dict(hinge_ids(robot)))
    physics = replace(PhysicsSettings(), latency_ticks=2, servo=ServoModel(effort_nm=0.5))
    plant = SimPlant(robot, hw, duration_s=2.0, camera=False, compare=False, physics=physics)
    assert plant.sim.model.actuator_forcerange[0][1] == 0.5
    seen = []

    def on_tick(record):
        seen.append((np.array(plant.sim.data.ctrl), np.array(record.commanded_rad)))

    try:
        run(robot, hw, bus=plant.bus, clock=plant.clock, duration_s=2.0, pin_factory=MockFactory(pin_class=MockPWMPin),
            plant=plant, on_tick=on_tick, neutral_hold_s=0.2)  # fmt: skip
    finally:
        plant.close()
    tolerance = max(pwm_step_us(plant.chip.frequency_hz) / s.us_per_rad for s in plant.servos)
    # ctrl at a tick is what was commanded three ticks before: one tick to reach the pulses, two of latency
    for (ctrl, _), (_, commanded_before) in zip(seen[3:], seen[:-3], strict=True):
        assert np.max(np.abs(ctrl - np.clip(commanded_before, -JOINT_RANGE_RAD, JOINT_RANGE_RAD))) <= tolerance
    assert any(np.max(np.abs(a[0] - b[1])) > 10 * tolerance for a, b in zip(seen[1:], seen[:-1], strict=True))


SCRIPT = """
import json, math, sys
from firmware_pi.plant_sim import SimPlant, CAMERA_POS_M
from firmware_pi.camera import RedTargetDetector
from firmware_pi.hardware import hardware_from_dict
from shared_cpg import load_robot
from sim.physics.model import TARGET_SIZE_M
robot = load_robot(sys.argv[1])
hw = hardware_from_dict(json.loads(sys.argv[2]))
out = {}
for name, target in (("right", (0.5, -0.15)), ("left", (0.5, 0.15)), ("ahead", (0.4, 0.0))):
    plant = SimPlant(robot, hw, duration_s=1.0, targets=[target], compare=False)
    if plant.renderer is None:
        print(json.dumps({"no_gl": plant.camera_note})); sys.exit(0)
    plant.renderer.update_scene(plant.sim.data, camera="pi_camera")
    frame = plant.renderer.render()[:, :, ::-1].copy()
    d = RedTargetDetector(hw.camera).detect(frame)
    x, y, _ = plant.sim.core_pose()
    # the camera sees the cube's near face most: its centre is half a cube closer than the cube's
    near_x = target[0] - TARGET_SIZE_M / 2
    out[name] = {"theta": d.theta_rad, "expected": math.atan2(-(target[1] - y), near_x - x - CAMERA_POS_M[0])}
    plant.close()
print(json.dumps(out))
"""


def _subprocess(args, **kw):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=ROOT, timeout=240, **kw)


def test_rendered_camera_gives_the_bearing_of_the_target():
    robot, _ = vector_robot("snake")  # no module in front of the camera
    hw = hardware_dict(hinge_ids(robot), camera={"width_px": 160, "height_px": 120, "hfov_deg": 62.2})
    proc = _subprocess(["-c", SCRIPT, str(VECTORS / "snake.robot.json"), json.dumps(hw)])
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    if "no_gl" in result:
        pytest.skip(f"no offscreen GL backend: {result['no_gl']}")
    for name, r in result.items():
        assert r["theta"] is not None, name
        assert r["theta"] == pytest.approx(r["expected"], abs=math.radians(1.0)), name
    assert result["right"]["theta"] > 0.2 and result["left"]["theta"] < -0.2 and abs(result["ahead"]["theta"]) < 0.03


def test_sil_cli_scores_and_compares(tmp_path: Path):
    robot, _ = vector_robot("spider")
    hw = write_json(tmp_path / "hw.json", hardware_dict(hinge_ids(robot)))
    log = tmp_path / "sil.mcap"
    proc = _subprocess(
        [
            str(ROOT / "firmware_pi" / "run.py"),
            str(VECTORS / "spider.robot.json"),
            "--hardware",
            str(hw),
            "--plant",
            "sim",
            "--duration",
            "3",
            "--log",
            str(log),
            "-q",
            "--neutral-hold",
            "0.1",
            "--plot",
            str(tmp_path / "sil.png"),
        ]
    )
    assert proc.returncode == 0, proc.stderr
    line = proc.stdout.strip().splitlines()[-1]
    assert line.startswith("robot spider: 60/60 ticks in 3.00 s (completed)")
    assert "software in the loop (flat, camera steering): fitness" in line
    assert "sim.evaluate (physical protocol, 3 s) (pose steering): fitness" in line
    assert (tmp_path / "sil.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f"plot {tmp_path / 'sil.png'}" in line
    plant = read_metadata(log)["plant"]
    sil, reference = float(plant["fitness"]), float(plant["reference_fitness"])
    assert abs(sil - reference) < 0.2  # the same robot in the same world: close, not equal (camera vs pose)
    poses = list(read_messages(log, topics=["/sim/core_pose"]))
    assert len(poses) == 16
    if plant["camera"] == "rendered":
        detections = [m for _, _, m in read_messages(log, topics=["/camera/detection"])]
        assert len(detections) >= 45 and detections[0]["seen"]  # the first target is straight ahead
        assert abs(detections[0]["theta_rad"]) < math.radians(3)
    else:
        assert "without camera steering" in line


def test_without_gl_the_sim_plant_runs_unsteered_and_says_so(tmp_path: Path):
    import os

    robot, _ = vector_robot("snake")
    hw = write_json(tmp_path / "hw.json", hardware_dict(hinge_ids(robot)))
    proc = _subprocess(
        [str(ROOT / "firmware_pi" / "run.py"), str(VECTORS / "snake.robot.json"), "--hardware", str(hw)]
        + ["--plant", "sim", "--duration", "1", "--no-compare", "-q", "--neutral-hold", "0"],
        env={**os.environ, "MUJOCO_GL": "glfw"},  # a headless machine: no offscreen backend
    )
    assert proc.returncode == 0, proc.stderr
    line = proc.stdout.strip().splitlines()[-1]
    assert line.startswith("robot snake: 20/20 ticks") and "target seen 0% of ticks" in line
    assert "no offscreen GL backend" in line and "runs without camera steering" in line


def test_a_broken_simulator_setup_is_one_line(tmp_path: Path):
    import os

    robot, _ = vector_robot("snake")
    hw = write_json(tmp_path / "hw.json", hardware_dict(hinge_ids(robot)))
    proc = _subprocess(
        [
            str(ROOT / "firmware_pi" / "run.py"),
            str(VECTORS / "snake.robot.json"),
            "--hardware",
            str(hw),
            "--plant",
            "sim",
        ],
        env={**os.environ, "MUJOCO_GL": "none-here"},
    )
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert "--plant sim: MuJoCo could not start (invalid value for environment variable MUJOCO_GL" in proc.stderr

"""firmware_pi/run.py: input errors before anything moves, dry run, start button and LED,
SIGTERM in the middle of a run, and the MCAP log it leaves."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from gpiozero.pins.mock import MockFactory, MockPWMPin

from firmware_pi import run as firmware_run
from firmware_pi.fake_bus import fake_servo_hat
from firmware_pi.hardware import hardware_from_dict
from firmware_pi.loop import SteppedClock
from mcap_log import read_messages, read_metadata, read_schemas
from tests.firmware_pi.helpers import VECTORS, hardware_dict, hinge_ids, vector_robot, write_json

ROOT = Path(__file__).resolve().parents[2]
RUN_PY = ROOT / "firmware_pi" / "run.py"


@pytest.fixture
def files(tmp_path: Path):
    robot, _ = vector_robot("spider")
    robot_path = tmp_path / "spider.robot.json"
    robot_path.write_text((VECTORS / "spider.robot.json").read_text())
    hw_path = write_json(tmp_path / "hardware.json", hardware_dict(hinge_ids(robot)))
    return robot_path, hw_path


class _Buses:
    """A bus factory that records the fake chips it handed out."""

    def __init__(self, address=0x40):
        self.address = address
        self.chips = []

    def __call__(self, hardware):
        bus, chip = fake_servo_hat(address=self.address)
        self.chips.append(chip)
        return bus


def _main(argv, capsys, *, buses=None):
    buses = buses or _Buses()
    rc = firmware_run.main([str(a) for a in argv], bus_factory=buses, pin_factory=MockFactory(pin_class=MockPWMPin))
    out, err = capsys.readouterr()
    return rc, out, err, buses


def _edit(path: Path, change) -> Path:
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize(
    ("target", "change", "words"),
    [
        ("robot", lambda d: d["body"]["modules"][1].update(face="top"), "body.modules[1].face: expected one of"),
        ("robot", lambda d: d.update(control_hz="fast"), "control_hz: expected a number"),
        (
            "hardware",
            lambda d: d["servos"][3].update(channel=d["servos"][0]["channel"]),
            "servos[3].channel: expected a unique channel",
        ),
        (
            "hardware",
            lambda d: d["servos"][2].update(max_pulse_us=2700),
            "servos[2].max_pulse_us: expected a number in [500.0, 2500.0]",
        ),
        (
            "hardware",
            lambda d: d["servos"][2].update(min_pulse_us=400),
            "servos[2].min_pulse_us: expected a number in [500.0, 2500.0]",
        ),
        ("hardware", lambda d: d["servos"].pop(), "servos: expected a servo for every hinge"),
        ("hardware", lambda d: d.update(pwm_hz="50"), "pwm_hz: expected a number"),
    ],
)
def test_bad_files_one_line_exit_2_nothing_written(files, capsys, target, change, words):
    robot_path, hw_path = files
    _edit(robot_path if target == "robot" else hw_path, change)
    rc, out, err, buses = _main([robot_path, "--hardware", hw_path, "--plant", "hardware", "--camera", "none"], capsys)
    assert rc == 2
    assert err.count("\n") == 1 and words in err
    assert str(robot_path if target == "robot" else hw_path) in err
    assert buses.chips == []  # validated before the bus was even opened


def test_malformed_json_and_missing_files(files, capsys, tmp_path):
    robot_path, hw_path = files
    robot_path.write_text('{"format": "robot.json", ')
    rc, _, err, _ = _main([robot_path, "--hardware", hw_path], capsys)
    assert rc == 2 and err.count("\n") == 1 and "expected valid JSON" in err
    rc, _, err, _ = _main([VECTORS / "spider.robot.json", "--hardware", tmp_path / "none.json"], capsys)
    assert rc == 2 and err.count("\n") == 1 and "none.json: file: expected an existing hardware file" in err


def test_missing_i2c_device_one_line_exit_2_no_servo_written(files, capsys):
    robot_path, hw_path = files
    buses = _Buses(address=0x41)  # the HAT answers at 0x41, the file says 0x40
    rc, out, err, _ = _main([robot_path, "--hardware", hw_path, "--camera", "none"], capsys, buses=buses)
    assert rc == 2
    assert err == f"error: {hw_path}: i2c.address: expected a PCA9685 at 0x40 on I2C bus 1, none answered\n"
    assert buses.chips[0].log == [] and buses.chips[0].asleep


def test_unknown_option_and_bad_duration(files, capsys):
    robot_path, hw_path = files
    with pytest.raises(SystemExit) as info:
        firmware_run.main([str(robot_path), "--speed", "11"])
    _, err = capsys.readouterr()
    assert info.value.code == 2 and err.count("\n") == 1 and "unrecognized arguments: --speed 11" in err
    # Issue 10: every number has a range, checked before anything moves.
    for option, value, expected in (
        ("--duration", "-3", "expected a finite number > 0"),
        ("--duration", "inf", "expected a finite number > 0"),
        ("--watchdog", "0", "expected a finite number from 0.05 to 10"),
        ("--neutral-hold", "-1", "expected a finite number from 0 to 10"),
        ("--image-hz", "nan", "expected a finite number from 0 to 30"),
        ("--seed", "-1", "expected an integer from 0"),
    ):
        with pytest.raises(SystemExit) as info:
            firmware_run.main([str(robot_path), "--hardware", str(hw_path), option, value])
        _, err = capsys.readouterr()
        assert info.value.code == 2 and err.count("\n") == 1 and option in err and expected in err, err
    # A watchdog shorter than one control period would trip at once: refused with the robot's rate.
    rc, out, err, buses = _main([robot_path, "--hardware", hw_path, "--watchdog", "0.05"], capsys)
    assert rc == 2 and "--watchdog: expected more than one control period" in err and not out


def test_unreadable_video_is_one_line(files, capsys, tmp_path):
    robot_path, hw_path = files
    bad = tmp_path / "broken.avi"
    bad.write_bytes(b"this is not a video")
    rc, _, err, buses = _main([robot_path, "--hardware", hw_path, "--camera", bad], capsys)
    assert rc == 2 and err.count("\n") == 1 and "broken.avi" in err and "camera.source" in err
    assert all(chip.log == [] for chip in buses.chips)


def test_off_the_pi_the_hardware_bus_is_one_line(files):
    robot_path, hw_path = files
    proc = subprocess.run(
        [sys.executable, str(RUN_PY), str(robot_path), "--hardware", str(hw_path), "--camera", "none"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "i2c.bus: expected I2C bus 1 of a Raspberry Pi" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_dry_run_prints_the_plan_and_touches_nothing(files, capsys):
    robot_path, hw_path = files
    rc, out, err, buses = _main([robot_path, "--hardware", hw_path, "--dry-run"], capsys)
    assert rc == 0 and err == "" and buses.chips == []
    assert "robot spider: 8 hinges, 20 Hz control, 24 s = 480 ticks" in out
    hw = hardware_from_dict(json.loads(hw_path.read_text()))
    for servo in hw.servos:
        assert any(line.split()[:2] == [str(servo.hinge), str(servo.channel)] for line in out.splitlines())


def test_fake_plant_run_with_log(files, capsys, tmp_path):
    robot_path, hw_path = files
    log = tmp_path / "run.mcap"
    bus_log = tmp_path / "bus.json"
    rc, out, err, _ = _main(
        [
            robot_path,
            "--hardware",
            hw_path,
            "--plant",
            "fake",
            "--duration",
            "0.5",
            "--log",
            log,
            "--bus-log",
            bus_log,
            "--neutral-hold",
            "0.1",
        ],
        capsys,
    )
    assert rc == 0, err
    summary = out.strip().splitlines()[-1]
    assert re.match(r"robot spider: \d+/10 ticks in 0\.\d\d s \(completed\)", summary), summary
    assert f"log {log}" in summary and "lateness mean" in summary
    schemas = read_schemas(log)
    assert schemas["/log"] == "foxglove.Log" and {"/joints", "/pulses", "/steering", "/loop"} <= set(schemas)
    meta = read_metadata(log)
    assert meta["run"]["robot_id"] == "spider" and meta["run"]["plant"] == "fake"
    assert json.loads(meta["run"]["hardware_json"])["format"] == "hardware.json"
    assert meta["run"]["git_version"] and meta["summary"]["ended_by"] == "completed"
    pulses = [m for t, _, m in read_messages(log, topics=["/pulses"])]
    ticks = int(meta["summary"]["ticks"])  # 10 unless a loaded machine skipped some
    assert len(pulses) == ticks and len(pulses[0]["pulse_us"]) == 8
    state = json.loads(bus_log.read_text())
    assert state["pulses_us"] == [None] * 16 and len(state["log"]) == 8 * (ticks + 2)


def test_wait_start_button_and_status_led(files, tmp_path):
    robot, _ = vector_robot("snake")
    hw = hardware_from_dict(hardware_dict(hinge_ids(robot)))
    factory = MockFactory(pin_class=MockPWMPin)
    bus, chip = fake_servo_hat()
    button, led = factory.pin(hw.gpio.start_button_pin), factory.pin(hw.gpio.status_led_pin)
    led_while_waiting = []

    def press() -> None:
        time.sleep(0.6)
        led_while_waiting.append(len({s.state for s in led.states}))
        assert chip.log == []  # nothing moves before the button
        button.drive_low()

    presser = threading.Thread(target=press)
    seen_led = []
    presser.start()
    result = firmware_run.run(
        robot,
        hw,
        bus=bus,
        clock=SteppedClock(),
        duration_s=0.5,
        wait_start=True,
        pin_factory=factory,
        on_tick=lambda record: seen_led.append(led.state),
    )
    presser.join()
    assert result.stats.ticks == 10
    assert led_while_waiting[0] == 2  # blinking: both on and off seen while waiting
    assert set(seen_led) == {1}  # steady on while running
    assert led.state == 0  # off at the end


def test_wait_start_needs_a_button_pin(files, capsys):
    robot_path, hw_path = files
    _edit(hw_path, lambda d: d["gpio"].update(start_button_pin=None))
    rc, _, err, buses = _main([robot_path, "--hardware", hw_path, "--wait-start", "--camera", "none"], capsys)
    assert rc == 2 and "gpio.start_button_pin: expected a pin number for --wait-start" in err
    assert all(chip.log == [] for chip in buses.chips)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_mid_run_leaves_neutral_then_off_and_a_readable_log(files, tmp_path, signum):
    robot_path, hw_path = files
    log = tmp_path / "run.mcap"
    bus_log = tmp_path / "bus.json"
    proc = subprocess.Popen(
        [
            sys.executable,
            str(RUN_PY),
            str(robot_path),
            "--hardware",
            str(hw_path),
            "--plant",
            "fake",
            "--duration",
            "20",
            "--log",
            str(log),
            "--bus-log",
            str(bus_log),
            "--neutral-hold",
            "0.2",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    lines = []
    for line in proc.stdout:  # wait until the loop has run a second ("t   1.0 s  tick ...")
        lines.append(line)
        if line.startswith("t ") and float(line.split()[1]) >= 1.0:
            break
    assert proc.poll() is None, "".join(lines)
    proc.send_signal(signum)  # systemctl stop / Ctrl-C
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 128 + signum, err
    assert "(stopped)" in out.splitlines()[-1]
    hw = hardware_from_dict(json.loads(hw_path.read_text()))
    state = json.loads(bus_log.read_text())
    for servo in hw.servos:
        writes = [w for w in state["log"] if w["channel"] == servo.channel]
        assert len(writes) >= 10 + 2  # a second of ticks (a loaded machine may skip some)
        assert writes[-2]["pulse_us"] == pytest.approx(servo.centre_us, abs=2.5)  # neutral ...
        assert writes[-1]["pulse_us"] is None  # ... then off
        assert all(w["pulse_us"] is not None for w in writes[:-1])
    assert state["pulses_us"] == [None] * 16
    summary = read_metadata(log)["summary"]
    assert summary["ended_by"] == "stopped" and 10 <= int(summary["ticks"]) < 400
    events = [m["message"] for _, _, m in read_messages(log, topics=["/log"])]
    assert events[-2:] == ["servos neutral", "servo PWM off"]
    assert not (tmp_path / "run.mcap.part").exists()


def test_hardware_plant_path_with_an_injected_bus(files, capsys):
    """The default plant, with the Pi's I2C bus replaced by the fake one at the lowest boundary."""
    robot_path, hw_path = files
    rc, out, err, buses = _main(
        [robot_path, "--hardware", hw_path, "--camera", "none", "--duration", "0.3", "--neutral-hold", "0", "-q"],
        capsys,
    )
    assert rc == 0, err
    assert out.count("\n") == 1 and out.startswith("robot spider: ")  # -q: the summary line only
    chip = buses.chips[0]
    hw = hardware_from_dict(json.loads(hw_path.read_text()))
    for servo in hw.servos:
        writes = chip.history(servo.channel)
        assert len(writes) >= 3 and writes[-1].pulse_us is None


def test_help_names_the_plants_and_exit_codes(capsys):
    with pytest.raises(SystemExit) as info:
        firmware_run.main(["--help"])
    out = capsys.readouterr().out
    assert info.value.code == 0
    assert "--plant {hardware,fake,sim}" in out and "exit codes" in out and "--dry-run" in out


def test_log_directory_gets_one_file_per_run(files, capsys, tmp_path):
    robot_path, hw_path = files
    runs = tmp_path / "runs"
    runs.mkdir()
    argv = [robot_path, "--hardware", hw_path, "--plant", "fake", "--duration", "0.2", "--neutral-hold", "0", "-q"]
    rc, out, err, _ = _main([*argv, "--log", runs], capsys)
    assert rc == 0, err
    (log,) = runs.iterdir()
    assert re.fullmatch(r"spider-\d{8}T\d{6}Z\.mcap", log.name) and f"log {log}" in out
    assert read_metadata(log)["summary"]["ended_by"] == "completed"
    rc, _, err, _ = _main([*argv, "--log", tmp_path / "missing" / "run.mcap"], capsys)
    assert rc == 2 and "--log: expected a path in an existing directory" in err


def test_readme_one_liner_works_once_the_hardware_file_exists(tmp_path, monkeypatch, capsys):
    """The README's ``sudo python -m firmware_pi.run robot.json`` in a working folder with only the
    robot: the missing hardware file names the command that creates it; that command creates it;
    then the one-liner runs as printed (the Pi's I2C bus, pins and camera faked at the lowest
    boundary)."""
    import shlex

    import cv2
    import numpy as np

    from calibration import servo as servo_cli

    monkeypatch.chdir(tmp_path)
    (tmp_path / "robot.json").write_text((VECTORS / "spider.robot.json").read_text())
    readme = (ROOT / "README.md").read_text()
    assert "| `sudo python -m firmware_pi.run robot.json` |" in readme  # the one-liner tested here
    proc = subprocess.run(
        [sys.executable, "-m", "firmware_pi.run", "robot.json"],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr.startswith("error: hardware.json: file: expected an existing hardware file (not found)")
    command = proc.stderr.split("servos: ")[1].split(" (docs/")[0]
    assert command == "sudo python -m calibration.servo --robot robot.json --hardware hardware.json"

    words = shlex.split(command)
    assert words[:4] == ["sudo", "python", "-m", "calibration.servo"]
    assert servo_cli.main([*words[4:], "--fake-bus"], read_line=lambda _prompt: "w") == 0
    assert (tmp_path / "hardware.json").is_file()
    capsys.readouterr()

    # the Pi's camera: a short video of an empty scene in its place
    hardware = json.loads((tmp_path / "hardware.json").read_text())
    cam = hardware["camera"]
    video = tmp_path / "camera.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 15.0, (cam["width_px"], cam["height_px"]))
    for _ in range(30):
        writer.write(np.full((cam["height_px"], cam["width_px"], 3), 90, np.uint8))
    writer.release()
    cam["source"] = str(video)
    (tmp_path / "hardware.json").write_text(json.dumps(hardware))

    handlers = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    timer = threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGINT))  # Ctrl-C after a second
    buses = _Buses()
    try:
        timer.start()
        rc = firmware_run.main(["robot.json"], bus_factory=buses, pin_factory=MockFactory(pin_class=MockPWMPin))
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, handlers[0])
        signal.signal(signal.SIGTERM, handlers[1])
    out, err = capsys.readouterr()
    assert rc == 128 + signal.SIGINT, err
    assert "robot spider: " in out
    written = [servo["channel"] for servo in hardware["servos"] if len(buses.chips[0].history(servo["channel"])) >= 3]
    assert len(written) == len(hardware["servos"])

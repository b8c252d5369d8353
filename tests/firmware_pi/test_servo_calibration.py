"""calibration.servo driven through stdin, on the real Adafruit driver over the fake I2C bus."""

from __future__ import annotations

import io
import math
from pathlib import Path

import pytest

from firmware_pi import servo_calibration as servo_cli
from firmware_pi.fake_bus import fake_servo_hat
from firmware_pi.hardware import load_hardware
from firmware_pi.servos import pwm_step_us
from shared_cpg import load_robot

ROOT = Path(__file__).resolve().parents[2]
ROBOT = ROOT / "tests" / "vectors" / "spider.robot.json"


def _drive(monkeypatch, commands: str, argv: list[str], *, bus=None):
    monkeypatch.setattr("sys.stdin", io.StringIO(commands))
    return servo_cli.main(argv, bus=bus)


def test_steps_through_channels_and_writes_the_hardware_file(tmp_path, monkeypatch, capsys):
    bus, chip = fake_servo_hat()
    path = tmp_path / "hardware.json"
    hinges = [h.id for h in load_robot(ROBOT).body.hinges]
    commands = "\n".join(
        [
            "+20",  # centre 1520
            "> 300",  # test pulse 1820
            "max",
            "< 600",  # 1220
            "min",
            "d",
            "a 20",  # through the new calibration: 1520 - 636.6 * 0.349 us
            "n",
            "- 30",  # second servo's centre 1470
            "a 90",  # clamped to the default upper limit
            "w",
        ]
    )
    assert _drive(monkeypatch, commands + "\n", ["--hardware", str(path), "--robot", str(ROBOT)], bus=bus) == 0
    out = capsys.readouterr().out
    assert f"wrote {path}" in out
    hardware = load_hardware(path)
    first, second = hardware.servos[0], hardware.servos[1]
    assert [s.hinge for s in hardware.servos] == hinges
    assert (first.centre_us, first.max_pulse_us, first.min_pulse_us, first.direction) == (
        pytest.approx(1520, abs=pwm_step_us(50)),
        pytest.approx(1820, abs=2 * pwm_step_us(50)),
        pytest.approx(1220, abs=2 * pwm_step_us(50)),
        -1,
    )
    assert second.centre_us == 1470 and second.direction == 1
    # what the chip was told, read back from its registers through the write log
    pulses0 = [w.pulse_us for w in chip.history(first.channel) if w.pulse_us]
    expected = 1520 - first.us_per_rad * math.radians(20)
    assert any(abs(p - expected) <= pwm_step_us(50) for p in pulses0)
    pulses1 = [w.pulse_us for w in chip.history(second.channel) if w.pulse_us]
    assert any(abs(p - second.max_pulse_us) <= pwm_step_us(50) for p in pulses1)
    # at the end: every servo to its centre, then off
    assert all(chip.pulse_us(s.channel) is None for s in hardware.servos)
    assert abs(pulses0[-1] - first.centre_us) <= pwm_step_us(50)


def test_invalid_limits_are_refused_and_quit_writes_nothing(tmp_path, monkeypatch, capsys):
    bus, chip = fake_servo_hat()
    path = tmp_path / "hardware.json"
    commands = "< 1000\nmax\nbogus\na x\nq\n"  # a max below the centre
    assert _drive(monkeypatch, commands, ["--hardware", str(path), "--robot", str(ROBOT)], bus=bus) == 0
    out = capsys.readouterr().out
    assert "must lie within the limits" in out or "min < max" in out
    assert "unknown command 'bogus'" in out and "expected a number" in out
    assert not path.exists()


def test_missing_device_and_bad_file_are_one_line_exit_2(tmp_path, monkeypatch, capsys):
    path = tmp_path / "hardware.json"
    bus, _ = fake_servo_hat(address=0x41)  # nothing at the file's 0x40
    assert _drive(monkeypatch, "w\n", ["--hardware", str(path), "--robot", str(ROBOT)], bus=bus) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "0x40" in err
    path.write_text('{"format": "hardware.json", "version": 1, "servos": [{"hinge": 1}]}')
    assert _drive(monkeypatch, "w\n", ["--hardware", str(path), "--fake-bus"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "servos[0]" in err

"""hardware.json: strict reading with one-line errors, canonical writing, robot mapping."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from firmware_pi.hardware import (
    HardwareFileError,
    check_robot_mapping,
    default_hardware,
    dumps_hardware,
    hardware_from_dict,
    load_hardware,
    loads_hardware,
    save_hardware,
)
from shared_cpg import load_robot
from tests.firmware_pi.helpers import VECTORS, hardware_dict


def test_reads_every_field():
    hw = hardware_from_dict(hardware_dict([1, 4]), source="hw.json")
    assert hw.i2c.address == 0x40 and hw.i2c.bus == 1 and hw.pwm_hz == 50.0
    assert [(s.hinge, s.channel, s.direction) for s in hw.servos] == [(1, 15, 1), (4, 14, -1)]
    assert hw.servos[1].us_per_rad == 615.0 and hw.servos[1].centre_us == 1470.0
    assert hw.camera.width_px == 160 and hw.camera.hfov_deg == 62.2
    assert hw.camera.hsv_ranges[0][0] == (0, 120, 70)  # default red ranges
    assert hw.gpio.start_button_pin == 17 and hw.gpio.status_led_pin == 27


def test_round_trip_is_canonical(tmp_path: Path):
    hw = hardware_from_dict(hardware_dict([1, 4, 2]))
    path = tmp_path / "hw.json"
    save_hardware(hw, path)
    again = load_hardware(path)
    assert again == hw
    assert dumps_hardware(again) == path.read_text()
    assert list(tmp_path.iterdir()) == [path]  # no temp file left behind


def _error(data, source="hw.json") -> str:
    with pytest.raises(HardwareFileError) as info:
        hardware_from_dict(data, source=source)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{source}: ")
    return message


def _with_servo(**changes) -> dict:
    data = hardware_dict([1, 4, 2])
    data["servos"][1].update(changes)
    return data


@pytest.mark.parametrize(
    ("data", "field", "words"),
    [
        (_with_servo(channel=15), "servos[1].channel", "already used by servos[0]"),
        (_with_servo(channel=16), "servos[1].channel", "[0, 15]"),
        (_with_servo(hinge=1), "servos[1].hinge", "hinge 1 is already mapped"),
        (_with_servo(min_pulse_us=450.0), "servos[1].min_pulse_us", "[500.0, 2500.0]"),
        (_with_servo(max_pulse_us=2600.0), "servos[1].max_pulse_us", "[500.0, 2500.0]"),
        (_with_servo(min_pulse_us=1600.0), "servos[1].centre_us", "within [1600.0, 2200.0]"),
        (
            _with_servo(min_pulse_us=2200.0, max_pulse_us=2000.0),
            "servos[1].max_pulse_us",
            "max_pulse_us > min_pulse_us",
        ),
        (_with_servo(direction=0), "servos[1].direction", "expected 1 or -1"),
        (_with_servo(direction=1.0), "servos[1].direction", "expected 1 or -1"),
        (_with_servo(us_per_rad=0), "servos[1].us_per_rad", "(0.0, 5000.0]"),
        (_with_servo(centre_us="1500"), "servos[1].centre_us", "expected a number, got string"),
        (_with_servo(colour="red"), "servos[1].colour", "unknown field"),
        (hardware_dict([1], pwm_hz=20.0), "pwm_hz", "[24.0, 1526.0]"),
        (hardware_dict([1], pwm_hz=500.0), "servos[0].max_pulse_us", "shorter than the PWM period"),
        (hardware_dict([1], i2c={"address": "0xZZ"}), "i2c.address", "I2C address"),
        (hardware_dict([1], i2c={"address": 200}), "i2c.address", "[3, 119]"),
        (hardware_dict([1], format="robot.json"), "format", "expected 'hardware.json'"),
        (hardware_dict([1], version=2), "version", "expected one of (1,)"),
        (hardware_dict([1], servos={}), "servos", "expected an array"),
        (hardware_dict([1], camera={"hfov_deg": 0}), "camera.hfov_deg", "[1.0, 179.0]"),
        (
            hardware_dict([1], camera={"hsv_ranges": [[[0, 0, 0], [200, 255, 255]]]}),
            "camera.hsv_ranges[0][1][0]",
            "[0, 179]",
        ),
        (
            hardware_dict([1], camera={"hsv_ranges": [[[10, 0, 0], [5, 255, 255]]]}),
            "camera.hsv_ranges[0]",
            "low <= high",
        ),
        (hardware_dict([1], gpio={"start_button_pin": 5, "status_led_pin": 5}), "gpio.status_led_pin", "other than"),
        ([], "document", "expected an object"),
    ],
)
def test_bad_fields_give_one_line_naming_the_field(data, field, words):
    message = _error(data)
    assert f": {field}: " in message
    assert words in message


def test_missing_required_servo_field_is_named():
    data = hardware_dict([1, 4])
    del data["servos"][0]["us_per_rad"]
    assert "servos[0].us_per_rad: missing required field" in _error(data)


def test_file_errors(tmp_path: Path):
    with pytest.raises(HardwareFileError, match=r"nope\.json: file: expected an existing hardware file"):
        load_hardware(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "hardware.json",\n "version": 1,, }')
    with pytest.raises(HardwareFileError, match=r"bad\.json: line 2 column \d+: expected valid JSON"):
        load_hardware(bad)
    with pytest.raises(HardwareFileError, match="appears twice"):
        loads_hardware('{"format": "hardware.json", "format": "hardware.json"}')
    with pytest.raises(HardwareFileError, match="pwm_hz: expected a finite number"):
        loads_hardware('{"format": "hardware.json", "version": 1, "pwm_hz": NaN, "servos": []}')


def test_robot_mapping_in_hinge_order():
    robot = load_robot(VECTORS / "snake.robot.json")
    hinge_ids = [h.id for h in robot.body.hinges]
    shuffled = list(reversed(hinge_ids))
    hw = hardware_from_dict(hardware_dict(shuffled))
    servos = check_robot_mapping(hw, hinge_ids)
    assert [s.hinge for s in servos] == hinge_ids


def test_robot_mapping_errors():
    hw = hardware_from_dict(hardware_dict([1, 4]), source="hw.json")
    with pytest.raises(HardwareFileError, match=r"hw\.json: servos: .*hinge 2 has none"):
        check_robot_mapping(hw, [1, 4, 2])
    with pytest.raises(
        HardwareFileError,
        match=r"hw\.json: servos\[1\]\.hinge: expected one of the robot's hinge module ids \[1\], got 4",
    ):
        check_robot_mapping(hw, [1])


def test_default_hardware_is_valid():
    hw = default_hardware([3, 5, 7])
    again = hardware_from_dict(json.loads(dumps_hardware(hw)))
    assert again == hw and [s.channel for s in hw.servos] == [0, 1, 2]


def test_errors_do_not_depend_on_input_identity():
    data = hardware_dict([1, 4])
    before = copy.deepcopy(data)
    hardware_from_dict(data)
    assert data == before  # reading never modifies the document


def test_the_example_hardware_file_fits_the_spider():
    robot = load_robot(VECTORS / "spider.robot.json")
    hw = load_hardware(Path(__file__).resolve().parents[2] / "firmware_pi" / "hardware.example.json")
    assert [s.hinge for s in check_robot_mapping(hw, [h.id for h in robot.body.hinges])] == [1, 2, 3, 4, 5, 6, 7, 8]

"""Helpers for the firmware tests: hardware documents for the test-vector robots."""

from __future__ import annotations

import json
from pathlib import Path

VECTORS = Path(__file__).resolve().parents[1] / "vectors"
ROBOT_NAMES = ("snake", "plus", "spider", "stacked")


def hardware_dict(hinge_ids: list[int], **overrides) -> dict:
    """A valid hardware document: hinge k on channel 15 - k with varied calibrations."""
    servos = []
    for k, hinge in enumerate(hinge_ids):
        servos.append(
            {
                "hinge": hinge,
                "channel": 15 - k,
                "centre_us": 1450.0 + 20.0 * k,
                "direction": 1 if k % 2 == 0 else -1,
                "us_per_rad": 600.0 + 15.0 * k,
                "min_pulse_us": 800.0,
                "max_pulse_us": 2200.0,
            }
        )
    data = {
        "format": "hardware.json",
        "version": 1,
        "i2c": {"bus": 1, "address": "0x40"},
        "pwm_hz": 50.0,
        "slew_rate_rad_s": 6.0,
        "servos": servos,
        "camera": {"source": "auto", "width_px": 160, "height_px": 120, "fps": 15.0, "hfov_deg": 62.2},
        "gpio": {"start_button_pin": 17, "status_led_pin": 27},
    }
    data.update(overrides)
    return data


def load_targets(name: str) -> dict:
    return json.loads((VECTORS / f"{name}.targets.json").read_text())


def write_json(path: Path, data: dict) -> Path:
    path.write_text(json.dumps(data, indent=2))
    return path


def vector_robot(name: str):
    """The test-vector robot NAME and its recorded joint targets."""
    from shared_cpg import load_robot

    return load_robot(VECTORS / f"{name}.robot.json"), load_targets(name)


def hinge_ids(robot) -> list[int]:
    return [h.id for h in robot.body.hinges]

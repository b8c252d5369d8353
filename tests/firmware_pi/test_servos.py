"""Servo outputs through the real Adafruit PCA9685 driver on the register-level fake bus."""

from __future__ import annotations

import threading
import time

import adafruit_pca9685
import pytest
from adafruit_motor.servo import Servo

from firmware_pi.fake_bus import FakeI2CBus, FakePCA9685, fake_servo_hat
from firmware_pi.hardware import ServoCalibration, hardware_from_dict
from firmware_pi.servos import (
    ServoBusError,
    SlewLimiter,
    Watchdog,
    angle_for_pulse,
    open_servo_bank,
    pulse_for_angle,
    pwm_step_us,
)
from tests.firmware_pi.helpers import hardware_dict


def test_fake_chip_power_on_state_and_driver_setup():
    bus, chip = fake_servo_hat()
    assert chip.asleep and chip.pulses_us() == [None] * 16 and chip.prescale == 0x1E
    pca = adafruit_pca9685.PCA9685(bus)
    pca.frequency = 50
    assert not chip.asleep
    assert chip.prescale == round(25e6 / (4096 * 50)) - 1 == 121
    assert pca.frequency == pytest.approx(chip.frequency_hz) == pytest.approx(50.03, abs=0.01)
    pca.channels[3].duty_cycle = 0x7FFF
    assert chip.pulse_us(3) == pytest.approx(0.5 * 1e6 / chip.frequency_hz, abs=pwm_step_us(chip.frequency_hz))
    assert pca.channels[3].duty_cycle == 0x7FF0  # read back through the register file
    pca.channels[3].duty_cycle = 0xFFFF
    assert chip.pulse_us(3) == pytest.approx(1e6 / chip.frequency_hz)  # full on
    pca.channels[3].duty_cycle = 0
    assert chip.pulse_us(3) is None


def test_adafruit_motor_servo_works_on_the_fake_chip():
    bus, chip = fake_servo_hat()
    pca = adafruit_pca9685.PCA9685(bus)
    pca.frequency = 50
    servo = Servo(pca.channels[0], min_pulse=1000, max_pulse=2000)
    servo.angle = 90
    assert chip.pulse_us(0) == pytest.approx(1500, abs=pwm_step_us(50))
    servo.angle = None
    assert chip.pulse_us(0) is None


def test_chip_ignores_prescale_while_awake_and_needs_auto_increment():
    chip = FakePCA9685()
    bus = FakeI2CBus({0x40: chip})
    bus.writeto(0x40, bytes([0x00, 0x00]))  # wake, AI off
    bus.writeto(0x40, bytes([0xFE, 50]))
    assert chip.prescale == 0x1E  # blocked while awake, as on the chip
    bus.writeto(0x40, bytes([0x06 + 4 * 2, 0x00, 0x00, 0x2C, 0x01]))  # AI off: every byte hits LED2_ON_L
    assert chip.registers[0x06 + 8] == 0x01 and chip.registers[0x06 + 10] == 0x00
    bus.writeto(0x40, bytes([0x00, 0x20]))  # AI on
    bus.writeto(0x40, bytes([0x06 + 4 * 2, 0x00, 0x00, 0x2C, 0x01]))
    assert chip.pulse_us(2) == pytest.approx(300 * 1e6 / chip.frequency_hz / 4096)


def test_all_led_registers_reach_every_channel():
    bus, chip = fake_servo_hat()
    pca = adafruit_pca9685.PCA9685(bus)
    pca.frequency = 50
    pca.channels[5].duty_cycle = 0x1000
    bus.writeto(0x40, bytes([0xFA, 0x00, 0x00, 0x00, 0x10]))  # ALL_LED full off
    assert chip.pulses_us() == [None] * 16


def test_absent_chip_is_a_one_line_error_and_nothing_is_written():
    hw = hardware_from_dict(hardware_dict([1, 2], i2c={"address": 0x41}), source="hw.json")
    bus, chip = fake_servo_hat(address=0x40)
    with pytest.raises(ServoBusError) as info:
        open_servo_bank(bus, hw, hw.servos)
    assert str(info.value) == "hw.json: i2c.address: expected a PCA9685 at 0x41 on I2C bus 1, none answered"
    assert chip.log == [] and chip.asleep


@pytest.mark.parametrize("direction", [1, -1])
def test_pulse_mapping_direction_and_clamp(direction):
    servo = ServoCalibration(
        hinge=1, channel=0, centre_us=1500, direction=direction, us_per_rad=600, min_pulse_us=1000, max_pulse_us=1900
    )
    assert pulse_for_angle(servo, 0.0) == 1500
    assert pulse_for_angle(servo, 0.5) == pytest.approx(1500 + direction * 300)
    assert angle_for_pulse(servo, pulse_for_angle(servo, 0.5)) == pytest.approx(0.5)
    # the robot file may ask for anything; the calibrated limits win
    assert pulse_for_angle(servo, 10.0) == (1900 if direction == 1 else 1000)
    assert pulse_for_angle(servo, -10.0) == (1000 if direction == 1 else 1900)


def test_bank_writes_calibrated_pulses_within_one_pwm_step():
    hw = hardware_from_dict(hardware_dict([1, 4, 2]))
    bus, chip = fake_servo_hat()
    bank = open_servo_bank(bus, hw, hw.servos)
    angles = [0.7, -0.3, 1.047]
    pulses = bank.command_angles(angles)
    for servo, angle, pulse in zip(hw.servos, angles, pulses, strict=True):
        expected = min(max(servo.centre_us + servo.direction * servo.us_per_rad * angle, 800.0), 2200.0)
        assert pulse == pytest.approx(expected)
        assert abs(chip.pulse_us(servo.channel) - expected) <= bank.pwm_step_us / 2 + 1e-9
    untouched = set(range(16)) - {s.channel for s in hw.servos}
    assert all(chip.pulse_us(ch) is None for ch in untouched)


def test_neutral_then_off():
    hw = hardware_from_dict(hardware_dict([1, 4]))
    bus, chip = fake_servo_hat()
    bank = open_servo_bank(bus, hw, hw.servos)
    bank.command_angles([0.5, 0.5])
    bank.neutral()
    assert [chip.pulse_us(s.channel) for s in hw.servos] == pytest.approx([s.centre_us for s in hw.servos], abs=2.5)
    bank.off()
    assert all(chip.pulse_us(s.channel) is None for s in hw.servos)


def test_slew_limiter():
    slew = SlewLimiter(6.0, dt_s=0.05, n=2)
    assert slew.step([1.0, -0.1]) == pytest.approx([0.3, -0.1])
    assert slew.step([1.0, -0.1]) == pytest.approx([0.6, -0.1])
    assert slew.step([-1.0, 0.2]) == pytest.approx([0.3, 0.2])


def test_watchdog_turns_outputs_off_when_the_loop_stalls():
    hw = hardware_from_dict(hardware_dict([1, 4]))
    bus, chip = fake_servo_hat()
    bank = open_servo_bank(bus, hw, hw.servos)
    tripped = threading.Event()
    messages = []
    dog = Watchdog(bank, timeout_s=0.5, poll_s=0.01, on_trip=lambda m: (messages.append(m), tripped.set()))
    dog.start()
    for _ in range(10):  # a healthy loop: fed every 50 ms, never trips
        bank.command_angles([0.2, 0.2])
        dog.feed()
        time.sleep(0.02)
    assert not dog.tripped
    assert tripped.wait(5.0)  # now the loop "stalls"
    assert dog.tripped_after_s > 0.5 and "stalled" in messages[0]
    assert all(chip.pulse_us(s.channel) is None for s in hw.servos)
    assert bank.write_pulses([1500, 1500]) is False  # a late tick cannot re-energise
    assert all(chip.pulse_us(s.channel) is None for s in hw.servos)
    dog.stop()
